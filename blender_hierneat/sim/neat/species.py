"""Speciation with the genome distances of a whole population at once, exactly as neat's.

`FastSpeciesSet` is neat 2.0.0's DefaultSpeciesSet with the same algorithm (representatives
closest to the old ones, then each genome in key order to the closest representative under
the threshold, else a new species; the same distance cache with its reuse of a pair's value
for the reversed pair) and the same results bit for bit. What changes is how the distances
are computed: neat calls ``genome.distance`` once per pair, a Python loop over every gene of
the representative (about 2 distances a genome a generation, ~250 genes each, 0.6 ms a genome
at population 1000: a third of the serial part). Here one representative's distances to all
candidates are a few numpy operations on the population's genes laid out as flat arrays (one
entry a gene: memory grows with the genes, not with genomes x distinct keys).

Exactness: FastGenome.distance adds, over the representative's genes in its dict order, one
term per gene the other genome also has, starting from 0.0. The same terms (the same float
operations, element by element) are laid out in that order with 0.0 where the other genome
lacks the gene, and summed by ``np.cumsum`` (sequential: x + 0.0 == x), then the disjoint
count and the division are the same float operations. tests/test_neat.py compares
every distance and every species with neat's own on evolved populations.
"""
from __future__ import annotations

from operator import attrgetter

import neat
import numpy as np
from neat.math_util import mean, stdev
from neat.species import Species

from .genome import FastGenome, paused_gc

__all__ = ["FastSpeciesSet", "population_distances"]


class _Index(dict):
    """key -> 0, 1, 2, ... in the order keys are first asked for."""

    def __missing__(self, key):
        value = self[key] = len(self)
        return value


_WEIGHT, _ENABLED = attrgetter("weight"), attrgetter("enabled")
_FLOATS = (attrgetter("bias"), attrgetter("response"), attrgetter("time_constant"))
_ACTIVATION, _AGGREGATION = attrgetter("activation"), attrgetter("aggregation")


class _Layout:
    """The genes of a list of genomes as flat arrays: one entry a gene, with its genome's row and
    its key's column (keys numbered in the order first seen). Memory grows with the genes, not
    with genomes x distinct keys.

    (One pass over every gene of the population: map/attrgetter, no Python loop a gene.)
    """

    def __init__(self, genomes: list):
        self.ckey, self.nkey, self.code = _Index(), _Index(), _Index()
        ck, nk, code = self.ckey.__getitem__, self.nkey.__getitem__, self.code.__getitem__
        c_cols, c_w, c_e, c_count = [], [], [], []
        n_cols, n_vals, n_act, n_agg, n_count = [], ([], [], []), [], [], []
        for g in genomes:
            conns, nodes = g.connections, g.nodes
            c_cols.extend(map(ck, conns))
            c_w.extend(map(_WEIGHT, conns.values()))
            c_e.extend(map(_ENABLED, conns.values()))
            c_count.append(len(conns))
            n_cols.extend(map(nk, nodes))
            for values, get in zip(n_vals, _FLOATS):
                values.extend(map(get, nodes.values()))
            n_act.extend(map(code, map(_ACTIVATION, nodes.values())))
            n_agg.extend(map(code, map(_AGGREGATION, nodes.values())))
            n_count.append(len(nodes))
        self.n_genomes = len(genomes)
        self.c_count, self.n_count = np.asarray(c_count, np.intp), np.asarray(n_count, np.intp)
        self.c_start = np.concatenate([[0], np.cumsum(self.c_count)])
        self.n_start = np.concatenate([[0], np.cumsum(self.n_count)])
        self.c_list = (np.asarray(c_cols, np.intp), np.asarray(c_w, float), np.asarray(c_e, bool))
        self.n_list = (np.asarray(n_cols, np.intp), np.array(n_vals, float).T.copy(),
                       np.stack([np.asarray(n_act, np.intp), np.asarray(n_agg, np.intp)], axis=1))
        self.c_rows = np.repeat(np.arange(self.n_genomes), self.c_count)
        self.n_rows = np.repeat(np.arange(self.n_genomes), self.n_count)

    def own(self, i: int):
        """(connection columns, weights, enabled, node columns, values, codes) of row i, in dict order."""
        a, b, c, d = self.c_start[i], self.c_start[i + 1], self.n_start[i], self.n_start[i + 1]
        return (self.c_list[0][a:b], self.c_list[1][a:b], self.c_list[2][a:b],
                self.n_list[0][c:d], self.n_list[1][c:d], self.n_list[2][c:d])

    def outside(self, g):
        """The same for a genome that is not a row (columns -1 for keys no row has)."""
        ck, nk = self.ckey, self.nkey
        nodes = g.nodes.values()
        return (np.asarray([ck.get(k, -1) for k in g.connections], np.intp),
                np.asarray([c.weight for c in g.connections.values()], float),
                np.asarray([c.enabled for c in g.connections.values()], bool),
                np.asarray([nk.get(k, -1) for k in g.nodes], np.intp),
                np.asarray([(n.bias, n.response, n.time_constant) for n in nodes], float).reshape(-1, 3),
                np.asarray([(self.code.get(n.activation, -2), self.code.get(n.aggregation, -2))
                            for n in nodes], np.intp).reshape(-1, 2))

    def _shared(self, rep_cols, out_row, gene_rows, gene_cols, n_keys):
        """(gene index, output row, position in the rep's genes) of every gene of an asked-for row
        whose key the rep has too."""
        at = np.full(n_keys, -1, np.intp)
        known = rep_cols >= 0
        at[rep_cols[known]] = np.flatnonzero(known)
        pos, row = at[gene_cols], out_row[gene_rows]
        genes = np.flatnonzero((pos >= 0) & (row >= 0))
        return genes, row[genes], pos[genes]

    def distances(self, form, rows: np.ndarray, gconf) -> np.ndarray:
        """FastGenome.distance(rep, genome of each row) for the rep whose `form` is given.

        Each term is laid out at (asked-for row, position of the gene in the rep's dict order),
        0.0 where the row lacks the gene, and summed left to right."""
        ccols, cw, ce, ncols, nv, nc = form
        disjoint_coef = gconf.compatibility_disjoint_coefficient
        wcoef = gconf.compatibility_weight_coefficient
        m = len(rows)
        out_row = np.full(self.n_genomes, -1, np.intp)
        out_row[rows] = np.arange(m)
        # nodes: d = |db| + |dr|; d += |dt|; d += activation differs; d += aggregation differs; sum of d * w
        g, r, p = self._shared(ncols, out_row, self.n_rows, self.n_list[0], max(len(self.nkey), 1))
        other, codes = self.n_list[1][g], self.n_list[2][g]
        mine, my_codes = nv[p], nc[p]
        d = np.abs(mine[:, 0] - other[:, 0]) + np.abs(mine[:, 1] - other[:, 1])
        d = d + np.abs(mine[:, 2] - other[:, 2])
        d = d + (my_codes[:, 0] != codes[:, 0])
        d = d + (my_codes[:, 1] != codes[:, 1])
        node = _finish(_ordered_sum(m, len(ncols), r, p, d * wcoef), r, m, len(ncols),
                       self.n_count[rows], disjoint_coef)
        g, r, p = self._shared(ccols, out_row, self.c_rows, self.c_list[0], max(len(self.ckey), 1))
        d = np.abs(cw[p] - self.c_list[1][g]) + (ce[p] != self.c_list[2][g])
        conn = _finish(_ordered_sum(m, len(ccols), r, p, d * wcoef), r, m, len(ccols),
                       self.c_count[rows], disjoint_coef)
        return node + conn


def _ordered_sum(m: int, width: int, rows: np.ndarray, pos: np.ndarray, terms: np.ndarray) -> np.ndarray:
    """Per row, the terms added left to right in position order, as a Python loop from 0.0 would:
    laid out (m, width) with 0.0 where a row has no term (x + 0.0 == x), summed by cumsum, which
    is sequential (numpy's sum is pairwise)."""
    if width == 0:
        return np.zeros(m)
    grid = np.zeros((m, width))
    grid[rows, pos] = terms
    return np.cumsum(grid, axis=1)[:, -1]


def _finish(total, rows, m: int, n_mine: int, n_theirs: np.ndarray, disjoint_coef: float) -> np.ndarray:
    """(sum + disjoint_coef * disjoint) / max(len(mine), len(theirs)); 0.0 if both have no genes
    (rows: the output row of each shared gene, so their count per row is the matched genes)."""
    matched = np.bincount(rows, minlength=m)
    disjoint = (n_theirs - matched) + (n_mine - matched)
    larger = np.maximum(n_theirs, n_mine)
    return np.where(larger > 0, (total + disjoint_coef * disjoint) / np.maximum(larger, 1), 0.0)


class _Cache:
    """neat's GenomeDistanceCache over a population, filled a representative's row at a time."""

    def __init__(self, genomes: list, gconf):
        self.genomes, self.gconf = genomes, gconf
        self.layout = _Layout(genomes)
        self.row_of = {g.key: i for i, g in enumerate(genomes)}
        self.distances = {}

    def row(self, rep, genomes: list) -> list:
        """[distances(rep, g) for g in genomes], as neat's cache would give them one by one."""
        got = self.distances
        k0 = rep.key
        out = [got.get((k0, g.key)) for g in genomes]
        todo = [i for i, d in enumerate(out) if d is None]
        if todo:
            i = self.row_of.get(k0)
            form = self.layout.own(i) if i is not None and self.genomes[i] is rep else self.layout.outside(rep)
            rows = np.asarray([self.row_of[genomes[j].key] for j in todo], np.intp)
            for j, d in zip(todo, self.layout.distances(form, rows, self.gconf).tolist()):
                out[j] = d
                k1 = genomes[j].key
                got[k0, k1] = d
                got[k1, k0] = d
        return out


class FastSpeciesSet(neat.DefaultSpeciesSet):
    """DefaultSpeciesSet with every distance computed a representative's row at a time (same results).

    Genomes other than FastGenome (whose distance this reproduces) go to neat's own speciate.
    """

    def speciate(self, config, population, generation):
        if getattr(config.genome_type, "distance", None) is not FastGenome.distance:
            return super().speciate(config, population, generation)
        assert isinstance(population, dict)
        with paused_gc():
            self._speciate(config, population, generation)

    def _speciate(self, config, population, generation):
        threshold = self.species_set_config.compatibility_threshold
        unspeciated = sorted(population)
        distances = population_distances(population, config.genome_config)
        new_representatives, new_members = {}, {}
        for sid in sorted(self.species):
            s = self.species[sid]
            ds = distances.row(s.representative, [population[g] for g in unspeciated])
            new_rid = unspeciated[min(range(len(ds)), key=ds.__getitem__)]   # the first closest, as neat's min
            new_representatives[sid] = new_rid
            new_members[sid] = [new_rid]
            unspeciated.remove(new_rid)
        rows = {}            # sid -> {gid: distance} for the genomes after its representative
        while unspeciated:
            gid = unspeciated.pop(0)
            candidates = []
            for sid, rid in new_representatives.items():
                row = rows.get(sid)
                if row is None:
                    rest = [gid] + unspeciated
                    row = rows[sid] = dict(zip(rest, distances.row(population[rid],
                                                                   [population[g] for g in rest])))
                d = row[gid]
                if d < threshold:
                    candidates.append((d, sid))
            if candidates:
                _, sid = min(candidates, key=lambda x: x[0])
                new_members[sid].append(gid)
            else:
                sid = next(self.indexer)
                new_representatives[sid] = gid
                new_members[sid] = [gid]
        self.genome_to_species = {}
        for sid in sorted(new_representatives):
            rid = new_representatives[sid]
            s = self.species.get(sid)
            if s is None:
                s = Species(sid, generation)
                self.species[sid] = s
            members = new_members[sid]
            for gid in members:
                self.genome_to_species[gid] = sid
            s.update(population[rid], {gid: population[gid] for gid in members})
        if len(population) > 1:
            values = distances.distances.values()
            self.reporters.info(f"Mean genetic distance {mean(values):.3f}, standard deviation {stdev(values):.3f}")


def population_distances(population: dict, genome_config) -> _Cache:
    """A distance cache over `population` (key -> FastGenome): .row(rep, genomes) -> distances."""
    return _Cache(list(population.values()), genome_config)
