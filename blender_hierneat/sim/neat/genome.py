"""NEAT settings, config, genome and reproduction classes on top of neat-python 2.0.0.

No bpy. Plain Python + neat. See DESIGN.md section 5.

- `make_neat_config` builds a `neat.Config` from a `NeatSettings` dataclass (no file).
- `HierGenomeConfig` fixes neat 2.0.0's pickling quirk: its `__getstate__` consumed a
  node id, so pickling/deepcopying a config (ParallelEvaluator, checkpoints) changed
  the ids of later nodes.  Ours peeks and restores the counter.
- `FastGenome` / `FastConnectionGene`: drop-in DefaultGenome / DefaultConnectionGene
  giving identical results (same genes, values and random draws) ~18x faster on
  full 60x37 genomes: no quadratic cycle check in crossover, inlined mutation and
  distance.
- `HierGenome` also pins the output nodes (shared by all modules, immutable by
  evolution) to bias 0, response 1, identity, sum after every creation, crossover
  and mutation; random draws are unchanged, only the stored values are reset.
  The network compiler (neat.network) additionally ignores output-node attributes: a
  network output is always the raw sum of its incoming weighted values.
- `HierReproduction` (JSON-able state, GC paused, each parent's innovation view built once
  for all its children) and `HierStagnation` (too many species retire the least fit
  instead of neat's "Configuration conflict" crash).
- Speciation: species.FastSpeciesSet (the default species set of make_neat_config).
"""
from __future__ import annotations

import dataclasses
import gc
import warnings
from contextlib import contextmanager
from dataclasses import dataclass
from itertools import count
from random import choice, gauss, random

import neat
from neat.activations import ActivationFunctionSet
from neat.genes import DefaultConnectionGene, DefaultNodeGene
from neat.genome import DefaultGenome, DefaultGenomeConfig

from ..util.jsonio import HierneatError, is_finite, is_int

__all__ = [
    "ControllerError", "NeatSettings", "HierNeatConfig", "make_neat_config",
    "HierGenomeConfig", "FastConnectionGene", "FastGenome", "HierGenome", "HierReproduction",
    "HierStagnation",
    "OUTPUT_NODE_ATTRIBUTES", "pin_output_nodes", "is_acyclic",
]

#: Fixed attributes of every output node (shared, immutable by evolution).
OUTPUT_NODE_ATTRIBUTES = {"bias": 0.0, "response": 1.0,
                          "activation": "identity", "aggregation": "sum"}

_KNOWN_ACTIVATIONS = frozenset(ActivationFunctionSet().functions)


class ControllerError(HierneatError):
    """Invalid genome / controller / evolution-state data (names the offending item)."""


# --------------------------------------------------------------------------- settings

@dataclass
class NeatSettings:
    """NEAT hyper-parameters for one module's population (all plain JSON types).

    Probabilities are per genome per generation (structural) or per gene
    (attribute mutate/replace rates); powers are Gaussian standard deviations.
    Aggregation is always "sum" and networks are always feed-forward.
    """
    pop_size: int = 150
    # speciation
    compatibility_threshold: float = 3.0
    compatibility_disjoint_coefficient: float = 1.0
    compatibility_weight_coefficient: float = 0.5
    # structure
    initial_connection: str = "partial_direct 0.05"
    num_hidden: int = 0
    conn_add_prob: float = 0.3
    conn_delete_prob: float = 0.1
    node_add_prob: float = 0.1
    node_delete_prob: float = 0.05
    single_structural_mutation: bool = False
    structural_mutation_surer: str = "default"
    # hidden-node activation
    activations: tuple = ("tanh",)
    activation_default: str = "tanh"          # one of `activations`, or "random"
    activation_mutate_rate: float = 0.0
    # bias
    bias_init_mean: float = 0.0
    bias_init_stdev: float = 1.0
    bias_min_value: float = -30.0
    bias_max_value: float = 30.0
    bias_mutate_rate: float = 0.7
    bias_mutate_power: float = 0.5
    bias_replace_rate: float = 0.1
    # response (hidden nodes; fixed at 1 by default)
    response_init_mean: float = 1.0
    response_init_stdev: float = 0.0
    response_min_value: float = -30.0
    response_max_value: float = 30.0
    response_mutate_rate: float = 0.0
    response_mutate_power: float = 0.0
    response_replace_rate: float = 0.0
    # connection weight
    weight_init_mean: float = 0.0
    weight_init_stdev: float = 1.0
    weight_min_value: float = -30.0
    weight_max_value: float = 30.0
    weight_mutate_rate: float = 0.8
    weight_mutate_power: float = 0.5
    weight_replace_rate: float = 0.1
    # connection enabled flag
    enabled_default: bool = True
    enabled_mutate_rate: float = 0.01
    # reproduction
    elitism: int = 2
    survival_threshold: float = 0.2
    min_species_size: int = 2
    # stagnation
    species_fitness_func: str = "max"
    max_stagnation: int = 20
    species_elitism: int = 2
    # fitness used instead of NaN/inf (see Evolution.advance)
    nonfinite_fitness: float = 0.0

    def __post_init__(self):
        self.activations = tuple(self.activations)
        self.validate()

    def validate(self) -> None:
        """Raise ValueError naming the first bad field."""
        def bad(name, why):
            raise ValueError(f"NeatSettings.{name}: {why} (got {getattr(self, name)!r})")

        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.type in ("float",) and not is_finite(v):
                bad(f.name, "must be a finite number")
            if f.type in ("int",) and not is_int(v):
                bad(f.name, "must be an int")
            if f.type in ("bool",) and not isinstance(v, bool):
                bad(f.name, "must be a bool")
            if f.name.endswith(("_prob", "_rate")) or f.name == "survival_threshold":
                if not 0.0 <= v <= 1.0:
                    bad(f.name, "must be in [0, 1]")
        if self.pop_size < 2:
            bad("pop_size", "must be >= 2")
        if self.compatibility_threshold <= 0:
            bad("compatibility_threshold", "must be > 0")
        if self.num_hidden < 0:
            bad("num_hidden", "must be >= 0")
        if self.elitism < 0:
            bad("elitism", "must be >= 0")
        if self.min_species_size < 1:
            bad("min_species_size", "must be >= 1")
        if self.species_elitism < 1:
            bad("species_elitism", "must be >= 1 (otherwise all species can stagnate "
                                   "away and the population goes extinct)")
        if self.species_elitism * max(self.min_species_size, self.elitism) > self.pop_size:
            bad("species_elitism", "species_elitism * max(min_species_size, elitism) must be "
                                   "<= pop_size")
        if self.max_stagnation < 1:
            bad("max_stagnation", "must be >= 1")
        if self.species_fitness_func not in ("max", "min", "mean", "median", "median2"):
            bad("species_fitness_func", "must be max, min, mean, median or median2")
        if not self.activations or not all(isinstance(a, str) for a in self.activations):
            bad("activations", "must be a non-empty list of names")
        unknown = [a for a in self.activations if a not in _KNOWN_ACTIVATIONS]
        if unknown:
            bad("activations", f"unknown activation(s) {unknown}; known: {sorted(_KNOWN_ACTIVATIONS)}")
        if self.activation_default != "random" and self.activation_default not in self.activations:
            bad("activation_default", "must be one of `activations` or 'random'")
        for a in ("bias", "response", "weight"):
            if getattr(self, f"{a}_min_value") > getattr(self, f"{a}_max_value"):
                bad(f"{a}_min_value", f"must be <= {a}_max_value")
            if getattr(self, f"{a}_init_stdev") < 0 or getattr(self, f"{a}_mutate_power") < 0:
                bad(f"{a}_init_stdev", "stdev and mutate_power must be >= 0")
        conn = self.initial_connection.split()
        if not conn or conn[0] not in DefaultGenomeConfig.allowed_connectivity:
            bad("initial_connection", f"must be one of {DefaultGenomeConfig.allowed_connectivity}")
        if conn[0].startswith("partial"):
            try:
                frac = float(conn[1]) if len(conn) == 2 else float("nan")
            except ValueError:
                frac = float("nan")
            if not 0.0 <= frac <= 1.0:
                bad("initial_connection", "partial_* needs a fraction in [0, 1], e.g. 'partial_direct 0.05'")
        elif len(conn) != 1:
            bad("initial_connection", "only partial_* takes a fraction")
        if self.structural_mutation_surer not in ("default", "true", "false"):
            bad("structural_mutation_surer", "must be 'default', 'true' or 'false'")

    def to_dict(self) -> dict:
        """Plain-JSON dict (activations as a list)."""
        d = dataclasses.asdict(self)
        d["activations"] = list(self.activations)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "NeatSettings":
        """Inverse of to_dict; unknown keys raise ValueError."""
        if not isinstance(d, dict):
            raise ValueError("NeatSettings: expected a JSON object")
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ValueError(f"NeatSettings: unknown field(s) {unknown}")
        return cls(**d)


# --------------------------------------------------------------------------- config

class HierGenomeConfig(DefaultGenomeConfig):
    """DefaultGenomeConfig whose pickling/copying never consumes a node id."""

    def peek_next_node_key(self):
        """Next hidden-node id the genomes will get (int), or None if not started yet."""
        if self.node_indexer is None:
            return None
        nxt = next(self.node_indexer)
        self.node_indexer = count(nxt)
        return nxt

    def __getstate__(self):
        nxt = self.peek_next_node_key()        # restores the live counter
        state = self.__dict__.copy()
        state["node_indexer"] = None
        state.pop("parent_views", None)
        state["_node_indexer_next_value"] = nxt
        return state
    # __setstate__ of the base class rebuilds count(_node_indexer_next_value).


class HierNeatConfig(neat.Config):
    """neat.Config built from dicts of option strings instead of an INI file."""

    def __init__(self, genome_type, reproduction_type, species_set_type, stagnation_type,
                 sections: dict, settings: NeatSettings | None = None):
        # neat.Config.__init__ insists on a file; we set the same attributes directly.
        self.genome_type = genome_type
        self.reproduction_type = reproduction_type
        self.species_set_type = species_set_type
        self.stagnation_type = stagnation_type
        self.config_information = None
        top = sections["NEAT"]
        self.pop_size = int(top["pop_size"])
        self.fitness_criterion = top["fitness_criterion"]
        self.fitness_threshold = float(top["fitness_threshold"])
        self.reset_on_extinction = top["reset_on_extinction"] == "True"
        self.no_fitness_termination = top["no_fitness_termination"] == "True"
        self.seed = None  # seeding is done (and validated) by Evolution.create
        self.genome_config = genome_type.parse_config(dict(sections["genome"]))
        self.species_set_config = species_set_type.parse_config(dict(sections["species_set"]))
        self.stagnation_config = stagnation_type.parse_config(dict(sections["stagnation"]))
        self.reproduction_config = reproduction_type.parse_config(dict(sections["reproduction"]))
        self.settings = settings


def _neat_sections(n_inputs: int, n_outputs: int, s: NeatSettings) -> dict:
    g = {
        "num_inputs": n_inputs, "num_outputs": n_outputs, "num_hidden": s.num_hidden,
        "feed_forward": True,
        "compatibility_disjoint_coefficient": s.compatibility_disjoint_coefficient,
        "compatibility_weight_coefficient": s.compatibility_weight_coefficient,
        "conn_add_prob": s.conn_add_prob, "conn_delete_prob": s.conn_delete_prob,
        "node_add_prob": s.node_add_prob, "node_delete_prob": s.node_delete_prob,
        "single_structural_mutation": s.single_structural_mutation,
        "structural_mutation_surer": s.structural_mutation_surer,
        "initial_connection": s.initial_connection,
        "activation_default": s.activation_default,
        "activation_options": " ".join(s.activations),
        "activation_mutate_rate": s.activation_mutate_rate,
        "aggregation_default": "sum", "aggregation_options": "sum",
        "aggregation_mutate_rate": 0.0,
        "enabled_default": s.enabled_default, "enabled_mutate_rate": s.enabled_mutate_rate,
        "enabled_rate_to_true_add": 0.0, "enabled_rate_to_false_add": 0.0,
    }
    for a in ("bias", "response", "weight"):
        for item in ("init_mean", "init_stdev", "min_value", "max_value",
                     "mutate_rate", "mutate_power", "replace_rate"):
            g[f"{a}_{item}"] = getattr(s, f"{a}_{item}")
        g[f"{a}_init_type"] = "gaussian"
    as_str = lambda d: {k: (repr(v) if isinstance(v, float) else str(v)) for k, v in d.items()}
    return {
        "NEAT": as_str({"pop_size": s.pop_size, "fitness_criterion": "max",
                        "fitness_threshold": float("inf"), "reset_on_extinction": False,
                        "no_fitness_termination": True}),
        "genome": as_str(g),
        "species_set": as_str({"compatibility_threshold": s.compatibility_threshold}),
        "stagnation": as_str({"species_fitness_func": s.species_fitness_func,
                              "max_stagnation": s.max_stagnation,
                              "species_elitism": s.species_elitism}),
        "reproduction": as_str({"elitism": s.elitism, "survival_threshold": s.survival_threshold,
                                "min_species_size": s.min_species_size}),
    }


def make_neat_config(n_inputs: int, n_outputs: int, settings: NeatSettings | None = None, *,
                     genome_type=None, reproduction_type=None, species_set_type=None) -> HierNeatConfig:
    """Build a neat.Config (fitness criterion max, feed-forward, sum aggregation).

    n_inputs / n_outputs: network pins (inputs get keys -1..-n_inputs, outputs 0..n_outputs-1).
    genome_type defaults to HierGenome, reproduction_type to HierReproduction, species_set_type
    to species.FastSpeciesSet (neat's DefaultSpeciesSet, the same results, faster).
    Use one config per population: it carries the node-id counter and innovation tracker.
    """
    from .species import FastSpeciesSet      # (it imports this module)
    settings = NeatSettings() if settings is None else settings
    settings.validate()
    for name, v in (("n_inputs", n_inputs), ("n_outputs", n_outputs)):
        if not is_int(v) or v < 1:
            raise ValueError(f"make_neat_config: {name} must be an int >= 1 (got {v!r})")
    return HierNeatConfig(genome_type or HierGenome, reproduction_type or HierReproduction,
                          species_set_type or FastSpeciesSet, HierStagnation,
                          _neat_sections(n_inputs, n_outputs, settings), settings)


# --------------------------------------------------------------------------- graphs

def is_acyclic(edges) -> bool:
    """True if the directed graph given by (src, dst) pairs has no cycle (self-loops count)."""
    edges = list(edges)
    # A cycle only passes through nodes that are both a source and a target.
    mids = {a for a, _ in edges}.intersection(b for _, b in edges)
    if not mids:
        return True
    succ, indeg = {}, {}
    for a, b in edges:
        if a not in mids or b not in mids:
            continue
        succ.setdefault(a, []).append(b)
        indeg[b] = indeg.get(b, 0) + 1
        indeg.setdefault(a, 0)
    ready = [n for n, d in indeg.items() if d == 0]
    seen = 0
    while ready:
        n = ready.pop()
        seen += 1
        for m in succ.get(n, ()):
            indeg[m] -= 1
            if indeg[m] == 0:
                ready.append(m)
    return seen == len(indeg)


def _reaches(succ: dict, start, goal) -> bool:
    """True if goal == start or goal is reachable from start via succ (DFS)."""
    if start == goal:
        return True
    stack, seen = [start], {start}
    while stack:
        for m in succ.get(stack.pop(), ()):
            if m == goal:
                return True
            if m not in seen:
                seen.add(m)
                stack.append(m)
    return False


# --------------------------------------------------------------------------- genes

class FastConnectionGene(DefaultConnectionGene):
    """DefaultConnectionGene with the same mutate results, less overhead (copy and crossover are
    neat's own; FastGenome.configure_crossover does both itself, with the same draws and values).

    Same attributes (weight: float, enabled: bool), same calls to random() and
    gauss() in the same order as neat 2.0.0's generic attribute code.
    """
    _weight_attribute = DefaultConnectionGene._gene_attributes[0]

    def mutate(self, config):
        r = random()
        rate = config.weight_mutate_rate
        if r < rate:
            w = self.weight + gauss(0.0, config.weight_mutate_power)
            self.weight = max(min(w, config.weight_max_value), config.weight_min_value)
        elif r < config.weight_replace_rate + rate:
            self.weight = self._weight_attribute.init_value(config)
        rate = config.enabled_mutate_rate + (config.enabled_rate_to_false_add if self.enabled
                                             else config.enabled_rate_to_true_add)
        if rate > 0 and random() < rate:
            self.enabled = random() < 0.5


def mutate_nodes(nodes, config) -> None:
    """Mutate each node gene in turn: bias, response, activation, aggregation, time constant.

    The same draws (random(), gauss(), choice()) in the same order and the same arithmetic as neat
    2.0.0's generic attribute code (FloatAttribute/StringAttribute.mutate_value), the config's
    values read once for all the nodes (FastNodeGene.mutate is this for one node)."""
    attr = FastNodeGene._attr
    b_rate, b_replace, b_power = config.bias_mutate_rate, config.bias_replace_rate, config.bias_mutate_power
    b_max, b_min, b_init = config.bias_max_value, config.bias_min_value, attr["bias"].init_value
    r_rate, r_replace, r_power = (config.response_mutate_rate, config.response_replace_rate,
                                  config.response_mutate_power)
    r_max, r_min, r_init = config.response_max_value, config.response_min_value, attr["response"].init_value
    a_rate, a_options = config.activation_mutate_rate, config.activation_options
    g_rate, g_options = config.aggregation_mutate_rate, config.aggregation_options
    t_rate, t_replace, t_power = (config.time_constant_mutate_rate, config.time_constant_replace_rate,
                                  config.time_constant_mutate_power)
    t_max, t_min = config.time_constant_max_value, config.time_constant_min_value
    t_init = attr["time_constant"].init_value
    for ng in nodes:
        r = random()
        if r < b_rate:
            ng.bias = max(min(ng.bias + gauss(0.0, b_power), b_max), b_min)
        elif r < b_replace + b_rate:
            ng.bias = b_init(config)
        r = random()
        if r < r_rate:
            ng.response = max(min(ng.response + gauss(0.0, r_power), r_max), r_min)
        elif r < r_replace + r_rate:
            ng.response = r_init(config)
        if a_rate > 0 and random() < a_rate:
            ng.activation = choice(a_options)
        if g_rate > 0 and random() < g_rate:
            ng.aggregation = choice(g_options)
        r = random()
        if r < t_rate:
            ng.time_constant = max(min(ng.time_constant + gauss(0.0, t_power), t_max), t_min)
        elif r < t_replace + t_rate:
            ng.time_constant = t_init(config)


class FastNodeGene(DefaultNodeGene):
    """DefaultNodeGene with the same mutate/distance results, less overhead (copy and crossover are
    neat's own; FastGenome.configure_crossover does both itself, with the same draws and values).

    Same attributes (bias, response: float; activation, aggregation: str; time_constant:
    float), same calls to random(), gauss() and choice() in the same order as neat 2.0.0's
    generic attribute code (FloatAttribute/StringAttribute.mutate_value, BaseGene.crossover).
    The output nodes of every genome mutate too (then are pinned), so this runs for 31+ nodes
    a genome: the stock loop over attribute objects was a large part of reproduction.
    """
    _attr = {a.name: a for a in DefaultNodeGene._gene_attributes}
    if ([a.name for a in DefaultNodeGene._gene_attributes] != ["bias", "response", "activation", "aggregation",
                                                               "time_constant"] or set(OUTPUT_NODE_ATTRIBUTES)
            != {"bias", "response", "activation", "aggregation"}):
        raise ImportError("neat's DefaultNodeGene attributes changed: FastNodeGene needs updating")

    def mutate(self, config):
        mutate_nodes((self,), config)

    def distance(self, other, config):
        d = abs(self.bias - other.bias) + abs(self.response - other.response)
        d += abs(self.time_constant - other.time_constant)
        if self.activation != other.activation:
            d += 1.0
        if self.aggregation != other.aggregation:
            d += 1.0
        return d * config.compatibility_weight_coefficient


# --------------------------------------------------------------------------- genomes

class FastGenome(DefaultGenome):
    """DefaultGenome with exact, fast crossover/distance and an indexer-safe config.

    Crossover yields exactly what neat 2.0.0's does (same genes, attribute values and
    random draws).  Stock checks `creates_cycle(list(child.connections), gene)` for
    every inherited gene: O(E^2) per child.  The child inherits only genes of the
    fitter parent, so its gene graph is always a subgraph of that parent's; if the
    parent's gene graph is acyclic no check can fail and we skip them.  Otherwise an
    incremental DFS reachability check gives the stock answer.  Connection genes are
    FastConnectionGene; `mutate` and `distance` are stock arithmetic and random draws
    in stock order, inlined.
    """

    @classmethod
    def parse_config(cls, param_dict):
        param_dict["node_gene_type"] = FastNodeGene
        param_dict["connection_gene_type"] = FastConnectionGene
        return HierGenomeConfig(param_dict, cls.__name__)

    def mutate(self, config):
        # Structural step: same draws and thresholds as DefaultGenome.mutate.
        p_add_node, p_del_node = config.node_add_prob, config.node_delete_prob
        p_add_conn, p_del_conn = config.conn_add_prob, config.conn_delete_prob
        if config.single_structural_mutation:
            div = max(1, (p_add_node + p_del_node + p_add_conn + p_del_conn))
            r = random()
            if r < (p_add_node / div):
                self.mutate_add_node(config)
            elif r < ((p_add_node + p_del_node) / div):
                self.mutate_delete_node(config)
            elif r < ((p_add_node + p_del_node + p_add_conn) / div):
                self.mutate_add_connection(config)
            elif r < ((p_add_node + p_del_node + p_add_conn + p_del_conn) / div):
                self.mutate_delete_connection()
        else:
            if random() < p_add_node:
                self.mutate_add_node(config)
            if random() < p_del_node:
                self.mutate_delete_node(config)
            if random() < p_add_conn:
                self.mutate_add_connection(config)
            if random() < p_del_conn:
                self.mutate_delete_connection()
        # Attribute step: FastConnectionGene.mutate inlined (one gene after another).
        w_rate, w_power = config.weight_mutate_rate, config.weight_mutate_power
        w_replace = config.weight_replace_rate + w_rate
        w_max, w_min = config.weight_max_value, config.weight_min_value
        init_weight = FastConnectionGene._weight_attribute.init_value
        e_rate_on = config.enabled_mutate_rate + config.enabled_rate_to_false_add
        e_rate_off = config.enabled_mutate_rate + config.enabled_rate_to_true_add
        for cg in self.connections.values():
            r = random()
            if r < w_rate:
                cg.weight = max(min(cg.weight + gauss(0.0, w_power), w_max), w_min)
            elif r < w_replace:
                cg.weight = init_weight(config)
            e_rate = e_rate_on if cg.enabled else e_rate_off
            if e_rate > 0 and random() < e_rate:
                cg.enabled = random() < 0.5
        mutate_nodes(self.nodes.values(), config)

    def distance(self, other, config):
        node_distance = 0.0
        disjoint_coef = config.compatibility_disjoint_coefficient
        if self.nodes or other.nodes:
            mine, theirs = self.nodes, other.nodes
            disjoint = sum(1 for k in theirs if k not in mine)
            wcoef = config.compatibility_weight_coefficient
            for k, n1 in mine.items():
                n2 = theirs.get(k)
                if n2 is None:
                    disjoint += 1
                else:   # FastNodeGene.distance (stock arithmetic), inlined
                    d = abs(n1.bias - n2.bias) + abs(n1.response - n2.response)
                    d += abs(n1.time_constant - n2.time_constant)
                    if n1.activation != n2.activation:
                        d += 1.0
                    if n1.aggregation != n2.aggregation:
                        d += 1.0
                    node_distance += d * wcoef
            node_distance = ((node_distance + disjoint_coef * disjoint)
                             / max(len(mine), len(theirs)))
        connection_distance = 0.0
        if self.connections or other.connections:
            mine, theirs = self.connections, other.connections
            coef = config.compatibility_weight_coefficient
            disjoint = sum(1 for k in theirs if k not in mine)
            for k, c1 in mine.items():
                c2 = theirs.get(k)
                if c2 is None:
                    disjoint += 1
                else:
                    d = abs(c1.weight - c2.weight)
                    if c1.enabled != c2.enabled:
                        d += 1.0
                    connection_distance += d * coef
            connection_distance = ((connection_distance + disjoint_coef * disjoint)
                                   / max(len(mine), len(theirs)))
        return node_distance + connection_distance

    def configure_crossover(self, genome1, genome2, config):
        if genome1.fitness > genome2.fitness:
            fit, other = genome1, genome2
        else:
            fit, other = genome2, genome1
        fit_by_inn, fit_inns, fit_acyclic = _parent_view(fit, config)
        other_by_inn, other_inns, _ = _parent_view(other, config)
        if other_inns is fit_inns:   # (s | s is ordered otherwise than s | an equal set: stock has two sets)
            other_inns = set(other_by_inn.keys())
        check = config.feed_forward and not fit_acyclic
        succ = {}
        child = self.connections
        fit_get, other_get, rnd, new = fit_by_inn.get, other_by_inn.get, random, object.__new__
        # The same set expression as stock (sets built the same way from the same keys), so the
        # (hash-defined) iteration order and hence the sequence of random draws is identical.
        # neat's BaseGene.copy / .crossover of each gene, written out (the same draws and values).
        for inn in fit_inns | other_inns:
            cg1 = fit_get(inn)
            if cg1 is None:
                continue  # genes of the less fit parent only are never inherited
            cg2 = other_get(inn)
            key = cg1.key
            gene = new(type(cg1))
            gene.key = key
            gene.innovation = cg1.innovation
            if cg2 is None:
                gene.weight, gene.enabled = cg1.weight, cg1.enabled
            elif cg2.key != key:
                warnings.warn(
                    f"Innovation number collision: innovation {inn} assigned to both "
                    f"{key} and {cg2.key}. Treating as disjoint genes.", RuntimeWarning)
                gene.weight, gene.enabled = cg1.weight, cg1.enabled
            else:
                gene.weight = cg1.weight if rnd() > 0.5 else cg2.weight
                e1, e2 = cg1.enabled, cg2.enabled
                gene.enabled = e1 if rnd() > 0.5 else e2
                if not (e1 and e2) and rnd() < 0.75:
                    gene.enabled = False
            if check:
                i, o = key
                if _reaches(succ, o, i):
                    continue
                succ.setdefault(i, []).append(o)
            child[key] = gene

        # the same for the node genes
        nodes, theirs = self.nodes, other.nodes
        for key, ng1 in fit.nodes.items():
            ng2 = theirs.get(key)
            ng = new(type(ng1))
            ng.key = key
            if ng2 is None:
                ng.bias, ng.response = ng1.bias, ng1.response
                ng.activation, ng.aggregation = ng1.activation, ng1.aggregation
                ng.time_constant = ng1.time_constant
            else:
                ng.bias = ng1.bias if rnd() > 0.5 else ng2.bias
                ng.response = ng1.response if rnd() > 0.5 else ng2.response
                ng.activation = ng1.activation if rnd() > 0.5 else ng2.activation
                ng.aggregation = ng1.aggregation if rnd() > 0.5 else ng2.aggregation
                ng.time_constant = ng1.time_constant if rnd() > 0.5 else ng2.time_constant
            nodes[key] = ng


def _parent_view(genome, config):
    """(innovation -> connection gene, set of innovations, gene graph acyclic) of a parent.

    Inside HierReproduction.reproduce a parent's view is kept for all its children
    (config.parent_views, by genome id; parents are not changed while they reproduce).
    """
    views = getattr(config, "parent_views", None)
    view = None if views is None else views.get(id(genome))
    if view is None or view[0] is not genome:
        by_inn = {cg.innovation: cg for cg in genome.connections.values()}
        view = (genome, by_inn, set(by_inn.keys()), is_acyclic(genome.connections))
        if views is not None:
            views[id(genome)] = view
    return view[1:]


def pin_output_nodes(genome, genome_config) -> None:
    """Reset every output node of genome to OUTPUT_NODE_ATTRIBUTES (in place)."""
    a = OUTPUT_NODE_ATTRIBUTES
    bias, response, activation, aggregation = a["bias"], a["response"], a["activation"], a["aggregation"]
    nodes = genome.nodes
    for k in genome_config.output_keys:
        ng = nodes.get(k)
        if ng is not None:   # (two calls a child: written out, not a loop over attribute names)
            ng.bias, ng.response, ng.activation, ng.aggregation = bias, response, activation, aggregation


class HierGenome(FastGenome):
    """FastGenome whose output nodes stay bias 0, response 1, identity, sum.

    Pinning happens after configure_new, configure_crossover and mutate; it draws no
    random numbers, so the random stream equals stock neat's.
    """

    def configure_new(self, config):
        super().configure_new(config)
        pin_output_nodes(self, config)

    def configure_crossover(self, genome1, genome2, config):
        super().configure_crossover(genome1, genome2, config)
        pin_output_nodes(self, config)

    def mutate(self, config):
        super().mutate(config)
        pin_output_nodes(self, config)


# --------------------------------------------------------------------------- reproduction

@contextmanager
def paused_gc():
    """The cyclic garbage collector off inside (reproduction and speciation make ~E*pop objects,
    and gen-2 sweeps over them cost ~40 % of the time); back as it was after."""
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()


class HierStagnation(neat.DefaultStagnation):
    """DefaultStagnation that also retires the least fit species beyond max_species.

    neat 2.0.0 raises "Configuration conflict: population size ... is less than
    num_species * min_species_size" mid-run when speciation makes more species than
    pop_size // max(min_species_size, elitism).  HierReproduction sets max_species to
    that bound before each reproduce; the excess, least fit (by species fitness)
    non-stagnant species are marked stagnant (removed).  Below the bound, or with
    max_species None, this is exactly DefaultStagnation.
    """
    max_species = None

    def update(self, species_set, generation):
        result = super().update(species_set, generation)   # ascending species fitness
        if self.max_species is None:
            return result
        alive = [i for i, (_, _, stagnant) in enumerate(result) if not stagnant]
        excess = len(alive) - self.max_species
        if excess <= 0:
            return result
        result = list(result)
        for i in alive[:excess]:
            sid, s, _ = result[i]
            result[i] = (sid, s, True)
        self.reporters.info(f"{excess} least fit species removed: more species than "
                            f"pop_size // max(min_species_size, elitism) = {self.max_species}")
        return result


class HierReproduction(neat.DefaultReproduction):
    """DefaultReproduction with JSON-able state (genome indexer, ancestors, innovations).

    Reproduction is stock except that (1) the cyclic garbage collector is paused during
    `reproduce` (it creates ~E*pop gene objects, and gen-2 sweeps over them cost ~40%
    of the time), (2) it tells a HierStagnation how many species fit, so that too
    many species cull the least fit ones instead of crashing (see HierStagnation), and
    (3) each parent's innovation map, innovation set and acyclicity are computed once for
    all its children (genome_config.parent_views, see _parent_view). Speed comes mostly
    from FastGenome.
    """

    def reproduce(self, config, species, pop_size, generation):
        if isinstance(self.stagnation, HierStagnation):
            rc = self.reproduction_config
            self.stagnation.max_species = pop_size // max(rc.min_species_size, rc.elitism, 1)
        config.genome_config.parent_views = {}
        try:
            with paused_gc():
                return super().reproduce(config, species, pop_size, generation)
        finally:
            config.genome_config.parent_views = None

    def peek_next_genome_key(self) -> int:
        """Key the next child genome will get."""
        nxt = next(self.genome_indexer)
        self.genome_indexer = count(nxt)
        return nxt

    def get_state(self, keep_ancestors=None) -> dict:
        """Plain-JSON state; ancestors only for keys in keep_ancestors (all if None)."""
        anc = self.ancestors if keep_ancestors is None else {
            k: self.ancestors[k] for k in keep_ancestors if k in self.ancestors}
        tr = self.innovation_tracker
        return {
            "next_genome_key": self.peek_next_genome_key(),
            "ancestors": [[k, list(v)] for k, v in anc.items()],
            "innovation_counter": tr.global_counter,
            "generation_innovations": [[a, b, t, n] for (a, b, t), n
                                       in tr.generation_innovations.items()],
        }

    def set_state(self, state: dict) -> None:
        """Inverse of get_state (input already validated)."""
        self.genome_indexer = count(int(state["next_genome_key"]))
        self.ancestors = {int(k): tuple(int(p) for p in v) for k, v in state["ancestors"]}
        self.innovation_tracker.global_counter = int(state["innovation_counter"])
        self.innovation_tracker.generation_innovations = {
            (int(a), int(b), str(t)): int(n) for a, b, t, n in state["generation_innovations"]}
