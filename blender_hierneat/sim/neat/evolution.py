"""One NEAT population (one module) with an isolated RNG and exact JSON save/resume.

Usage::

    config = make_neat_config(n_in, n_out, settings)
    evo = Evolution.create(config, seed=1234)
    while ...:
        for key, genome in evo.genomes():      # evaluate (any order, any process)
            genome.fitness = ...
        stats = evo.advance()                  # reproduce + speciate, generation += 1
        text = evo.to_json()                   # checkpoint (plain JSON, never pickle)
    evo = Evolution.from_json(text, make_neat_config(n_in, n_out, settings))

neat-python draws from the global `random` module; Evolution swaps its own state in
only while it creates/reproduces, so whatever the evaluator does with `random`
(neat's ParallelEvaluator reseeds it per genome) cannot change the evolution.  The
node-id counter is kept the same way, so pickling the config for worker processes
cannot shift node ids either.
"""
from __future__ import annotations

import copy
import math
import random
from contextlib import contextmanager
from itertools import count

import neat
from neat.reporting import ReporterSet
from neat.species import Species

from .genome import ControllerError, HierReproduction, NeatSettings
from ..util.jsonio import dumps_strict, finite, is_int, strict_json_loads
from .serial import genome_from_dict, genome_to_dict

__all__ = ["Evolution", "STATE_FORMAT", "validate_seed"]

STATE_FORMAT = "hierneat-neat-state/1"


def validate_seed(seed) -> int:
    """The seed as an int in [0, 2**63); anything else raises ValueError.

    (neat/random accept None and silently run unseeded; we refuse.)
    """
    if not is_int(seed) or not 0 <= seed < 2 ** 63:
        raise ValueError(f"seed must be an int in [0, 2**63), got {seed!r}")
    return seed


def _peek(counter):
    if counter is None:
        return None
    nxt = next(counter)
    return nxt, count(nxt)


def _opt_finite(v, where):
    return finite(v, where, ControllerError, allow_none=True)


class Evolution:
    """One population: genomes, species, stagnation memory, counters and RNG state.

    Build with `create` or `from_json`/`from_dict`.  Attributes: config, population
    (dict key -> genome, evaluated in this order), species (species.FastSpeciesSet: neat's DefaultSpeciesSet, faster),
    reproduction (HierReproduction), generation (int), best_genome (copy of the best
    genome seen, with its fitness), reporters (neat ReporterSet).
    """

    def __init__(self, config, rng_state, next_node_key=None):
        if not issubclass(config.reproduction_type, HierReproduction):
            raise TypeError("Evolution needs config.reproduction_type = HierReproduction")
        self.config = config
        self.reporters = ReporterSet()
        stagnation = config.stagnation_type(config.stagnation_config, self.reporters)
        self.reproduction = config.reproduction_type(config.reproduction_config,
                                                     self.reporters, stagnation)
        self.species = config.species_set_type(config.species_set_config, self.reporters)
        self.population = {}
        self.generation = 0
        self.best_genome = None
        self._rng_state = rng_state
        self._next_node_key = next_node_key
        self._started = False

    # ------------------------------------------------------------------ running
    @classmethod
    def create(cls, config, seed: int) -> "Evolution":
        """Fresh population of config.pop_size genomes, speciated, from an int seed."""
        saved = random.getstate()
        random.seed(validate_seed(seed))
        evo = cls(config, random.getstate())
        random.setstate(saved)
        with evo._own_state():
            evo.population = evo.reproduction.create_new(config.genome_type, config.genome_config,
                                                         config.pop_size)
            evo.species.speciate(config, evo.population, evo.generation)
        return evo

    @contextmanager
    def _own_state(self):
        """Swap this population's RNG state and node-id counter into the globals."""
        gconf = self.config.genome_config
        outer_rng, outer_indexer = random.getstate(), gconf.node_indexer
        random.setstate(self._rng_state)
        gconf.node_indexer = None if self._next_node_key is None else count(self._next_node_key)
        try:
            yield
        finally:
            self._rng_state = random.getstate()
            peeked = _peek(gconf.node_indexer)
            self._next_node_key = None if peeked is None else peeked[0]
            gconf.node_indexer = outer_indexer
            random.setstate(outer_rng)

    def add_reporter(self, reporter) -> None:
        """Attach a neat reporter (e.g. neat.StdOutReporter(False))."""
        self.reporters.add(reporter)

    def genomes(self) -> list:
        """[(key, genome)] of the current generation, in population order."""
        return list(self.population.items())

    def run_generation(self, evaluate) -> dict:
        """evaluate(list of (key, genome), config) sets genome.fitness; then advance()."""
        self._start()
        evaluate(self.genomes(), self.config)
        return self.advance()

    def _start(self):
        if not self._started:
            self.reporters.start_generation(self.generation)
            self._started = True

    def advance(self) -> dict:
        """Reproduce and speciate the evaluated population; generation += 1.

        Every genome needs a numeric fitness; NaN/inf become settings.nonfinite_fitness
        (0.0 if the config has no settings).  Returns stats of the evaluated
        generation: generation, best_fitness, mean_fitness, best_key, species (count),
        best_ever_fitness.
        """
        self._start()
        floor = getattr(getattr(self.config, "settings", None), "nonfinite_fitness", 0.0)
        best = None
        total = 0.0
        for g in self.population.values():
            f = g.fitness
            if isinstance(f, bool) or not isinstance(f, (int, float)):
                raise RuntimeError(f"genome {g.key}: fitness must be a number, got {f!r}")
            g.fitness = float(f) if math.isfinite(f) else float(floor)
            total += g.fitness
            if best is None or g.fitness > best.fitness:
                best = g
        self.reporters.post_evaluate(self.config, self.population, self.species, best)
        if self.best_genome is None or best.fitness > self.best_genome.fitness:
            self.best_genome = copy.deepcopy(best)
        stats = {"generation": self.generation, "best_fitness": best.fitness,
                 "mean_fitness": total / len(self.population), "best_key": best.key,
                 "species": len(self.species.species),
                 "best_ever_fitness": self.best_genome.fitness}
        with self._own_state():
            population = self.reproduction.reproduce(self.config, self.species,
                                                     self.config.pop_size, self.generation)
            if not self.species.species:
                self.reporters.complete_extinction()
                raise neat.CompleteExtinctionException()
            self.species.speciate(self.config, population, self.generation)
        self.population = population
        self.reporters.end_generation(self.config, population, self.species)
        self.generation += 1
        self._started = False
        return stats

    # ------------------------------------------------------------------ state
    def to_dict(self) -> dict:
        """Complete state as plain JSON types (see from_dict)."""
        cfg = self.config
        version, internal, gauss_next = self._rng_state
        settings = getattr(cfg, "settings", None)
        sset = self.species
        peeked = _peek(sset.indexer)
        sset.indexer = peeked[1]
        return {
            "format": STATE_FORMAT,
            "num_inputs": cfg.genome_config.num_inputs,
            "num_outputs": cfg.genome_config.num_outputs,
            "settings": None if settings is None else settings.to_dict(),
            "generation": self.generation,
            "rng": {"version": version, "state": list(internal), "gauss_next": gauss_next},
            "next_node_key": self._next_node_key,
            "reproduction": self.reproduction.get_state(keep_ancestors=self.population),
            "species_set": {
                "next_species_key": peeked[0],
                "species": [{
                    "key": s.key, "created": s.created, "last_improved": s.last_improved,
                    "representative": s.representative.key,
                    "members": list(s.members),
                    "fitness": s.fitness, "adjusted_fitness": s.adjusted_fitness,
                    "fitness_history": list(s.fitness_history),
                } for s in sset.species.values()],
                "genome_to_species": [[g, s] for g, s in sset.genome_to_species.items()],
            },
            "population": [genome_to_dict(g, cfg) for g in self.population.values()],
            "best_genome": None if self.best_genome is None else genome_to_dict(self.best_genome, cfg),
        }

    def to_json(self, **kw) -> str:
        """JSON text of to_dict() (NaN/Infinity refused)."""
        return dumps_strict(self.to_dict(), **kw)

    @classmethod
    def from_json(cls, text: str, config) -> "Evolution":
        """Restore from to_json text (strict JSON, validated)."""
        return cls.from_dict(strict_json_loads(text, "evolution state", ControllerError), config)

    @classmethod
    def from_dict(cls, d: dict, config) -> "Evolution":
        """Restore from to_dict output; config must be built from the same settings.

        Raises ControllerError on any inconsistency (format, layout, settings, genomes,
        species references, counters that would reuse keys, RNG state).
        """
        _check_state_header(d, config)
        state = _rng_state(d["rng"])
        population = _population(d["population"], config)
        nnk = d["next_node_key"]
        max_node = max((k for g in population.values() for k in g.nodes), default=-1)
        if nnk is not None and (not is_int(nnk) or nnk <= max_node):
            raise ControllerError(f"evolution state: next_node_key {nnk!r} must be an int "
                                  f"> every node key ({max_node})")
        evo = cls(config, state, nnk)
        evo.generation = d["generation"]
        evo.population = population

        _restore_reproduction(evo, d["reproduction"], population)
        _restore_species(evo.species, d["species_set"], population)
        if d["best_genome"] is not None:
            evo.best_genome = genome_from_dict(d["best_genome"], config)
            if evo.best_genome.fitness is None:
                raise ControllerError("evolution state: best_genome has no fitness")
        return evo


def _check_state_header(d, config) -> None:
    """Format, fields, layout, settings and generation of an evolution state."""
    if not isinstance(d, dict) or d.get("format") != STATE_FORMAT:
        raise ControllerError(f"evolution state: format must be {STATE_FORMAT!r}")
    expected = {"format", "num_inputs", "num_outputs", "settings", "generation", "rng",
                "next_node_key", "reproduction", "species_set", "population", "best_genome"}
    if set(d) != expected:
        raise ControllerError(f"evolution state: fields must be {sorted(expected)}, "
                              f"got {sorted(d)}")
    gconf = config.genome_config
    if (d["num_inputs"], d["num_outputs"]) != (gconf.num_inputs, gconf.num_outputs):
        raise ControllerError(
            f"evolution state: layout {d['num_inputs']}x{d['num_outputs']} differs from "
            f"the config's {gconf.num_inputs}x{gconf.num_outputs}")
    settings = getattr(config, "settings", None)
    if d["settings"] is not None and settings is not None:
        try:
            saved = NeatSettings.from_dict(d["settings"])
        except (TypeError, ValueError) as e:
            raise ControllerError(f"evolution state: settings: {e}") from None
        if saved != settings:
            diff = sorted(k for k, v in saved.to_dict().items() if settings.to_dict()[k] != v)
            raise ControllerError(f"evolution state: settings differ from the config's: {diff}")
    if not is_int(d["generation"]) or d["generation"] < 0:
        raise ControllerError("evolution state: generation must be an int >= 0")


def _rng_state(rng):
    """The random.Random state saved in ``rng``, checked by restoring it into a probe."""
    try:
        state = (rng["version"], tuple(rng["state"]), _opt_finite(rng["gauss_next"], "rng"))
        if not all(is_int(v) for v in state[1]):
            raise ValueError("non-int in state")
        probe = random.Random()
        probe.setstate(state)
    except (TypeError, ValueError, KeyError, OverflowError) as e:
        raise ControllerError(f"evolution state: invalid rng state ({e})") from None
    return state


def _population(genomes, config) -> dict:
    """key -> genome of the saved population (in its order), each validated."""
    if not isinstance(genomes, list):
        raise ControllerError("evolution state: population must be a list of genomes")
    population = {}
    for gd in genomes:
        g = genome_from_dict(gd, config)
        if g.key in population:
            raise ControllerError(f"evolution state: duplicate genome {g.key}")
        population[g.key] = g
    if not population:
        raise ControllerError("evolution state: empty population")
    return population


def _restore_reproduction(evo, rs, population) -> None:
    """The reproduction counters and ancestry, checked against the population's keys."""
    try:
        if not (is_int(rs["next_genome_key"]) and rs["next_genome_key"] > max(population)):
            raise ValueError(f"next_genome_key {rs['next_genome_key']!r} must exceed every "
                             f"genome key ({max(population)})")
        max_inn = max((c.innovation for g in population.values()
                       for c in g.connections.values()), default=0)
        if not (is_int(rs["innovation_counter"]) and rs["innovation_counter"] >= max_inn):
            raise ValueError(f"innovation_counter {rs['innovation_counter']!r} is below "
                             f"an innovation in use ({max_inn})")
        for k, parents in rs["ancestors"]:
            if not is_int(k) or not all(is_int(p) for p in parents):
                raise ValueError(f"bad ancestors entry {k!r}")
        for a, b, t, n in rs["generation_innovations"]:
            if not (is_int(a) and is_int(b) and isinstance(t, str) and is_int(n)):
                raise ValueError(f"bad generation_innovations entry {[a, b, t, n]!r}")
        evo.reproduction.set_state(rs)
    except (TypeError, ValueError, KeyError) as e:
        raise ControllerError(f"evolution state: reproduction: {e}") from None


def _restore_species(sset, ss, population) -> None:
    """The species set: members, representatives, fitness memory and the species key counter."""
    try:
        seen = {}
        for sd in ss["species"]:
            sid = sd["key"]
            if not is_int(sid) or sid in sset.species:
                raise ValueError(f"bad or duplicate species key {sid!r}")
            s = Species(sid, sd["created"])
            if not (is_int(sd["created"]) and is_int(sd["last_improved"])):
                raise ValueError(f"species {sid}: created/last_improved must be ints")
            s.last_improved = sd["last_improved"]
            members = {}
            for gid in sd["members"]:
                if gid not in population or gid in seen:
                    raise ValueError(f"species {sid}: member {gid!r} is not a population "
                                     f"genome or is in two species")
                members[gid] = population[gid]
                seen[gid] = sid
            rep = sd["representative"]
            if rep not in members:
                raise ValueError(f"species {sid}: representative {rep!r} is not a member")
            s.update(population[rep], members)
            s.fitness = _opt_finite(sd["fitness"], f"species {sid} fitness")
            s.adjusted_fitness = _opt_finite(sd["adjusted_fitness"], f"species {sid} adjusted_fitness")
            s.fitness_history = [_opt_finite(v, f"species {sid} history") for v in sd["fitness_history"]]
            if None in s.fitness_history:
                raise ValueError(f"species {sid}: null in fitness_history")
            sset.species[sid] = s
        if set(seen) != set(population):
            raise ValueError("every population genome must be in exactly one species")
        g2s = {g: s for g, s in ss["genome_to_species"]}
        if g2s != seen:
            raise ValueError("genome_to_species disagrees with the species members")
        sset.genome_to_species = {g: s for g, s in ss["genome_to_species"]}
        nsk = ss["next_species_key"]
        if not is_int(nsk) or nsk <= max(sset.species, default=0):
            raise ValueError(f"next_species_key {nsk!r} must exceed every species key")
        sset.indexer = count(nsk)
    except (TypeError, ValueError, KeyError) as e:
        raise ControllerError(f"evolution state: species: {e}") from None
