"""Tests of blender_hierneat.sim.neat (NEAT config, reproduction, JSON, compiled nets)."""
import copy
import json
import math
import os
import pickle
import random
import re
import subprocess
import sys

import neat
import numpy as np
import pytest
from neat.reporting import ReporterSet

from blender_hierneat.sim.neat import (
    ACTIVATIONS, OUTPUT_NODE_ATTRIBUTES, ControllerError, Evolution, FastGenome, HierGenome,
    HierReproduction, NeatSettings, compile_networks, genome_from_dict,
    genome_to_dict, make_neat_config, pin_output_nodes, validate_seed)
from blender_hierneat.sim.neat.species import FastSpeciesSet, population_distances
from blender_hierneat.sim.util.jsonio import dumps_strict, strict_json_loads

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# Settings that exercise every mutation branch (structural, replace, enabled, response,
# activation), so equality tests between implementations mean something.
RICH = dict(node_add_prob=0.5, node_delete_prob=0.2, conn_add_prob=0.6, conn_delete_prob=0.3,
            weight_replace_rate=0.2, bias_replace_rate=0.2, enabled_mutate_rate=0.2,
            response_mutate_rate=0.3, response_mutate_power=0.3, response_replace_rate=0.05,
            activations=tuple(sorted(ACTIVATIONS)), activation_default="random",
            activation_mutate_rate=0.2, compatibility_threshold=2.8, max_stagnation=3)


def evolve_raw(genome_type, reproduction_type, settings, n_in, n_out, generations, seed,
               pickle_config_each_generation=False, species_set_type=None):
    """Run neat's own reproduce/speciate loop on random fitness; snapshot each generation.

    species_set_type: neat's DefaultSpeciesSet for a stock genome type, else ours (FastSpeciesSet)."""
    if species_set_type is None and genome_type is neat.DefaultGenome:
        species_set_type = neat.DefaultSpeciesSet
    config = make_neat_config(n_in, n_out, settings, genome_type=genome_type,
                              reproduction_type=reproduction_type, species_set_type=species_set_type)
    random.seed(seed)
    reporters = ReporterSet()
    stagnation = config.stagnation_type(config.stagnation_config, reporters)
    repro = config.reproduction_type(config.reproduction_config, reporters, stagnation)
    pop = repro.create_new(config.genome_type, config.genome_config, settings.pop_size)
    species = config.species_set_type(config.species_set_config, reporters)
    species.speciate(config, pop, 0)
    snaps = []
    for gen in range(generations):
        for key, g in pop.items():
            g.fitness = random.Random(f"{seed}/{gen}/{key}").random()
        if pickle_config_each_generation:        # what ParallelEvaluator does
            pickle.dumps(config)
        pop = repro.reproduce(config, species, settings.pop_size, gen)
        species.speciate(config, pop, gen)
        snaps.append(([genome_to_dict(g) for g in pop.values()],
                      sorted(species.genome_to_species.items())))
    return snaps


# --------------------------------------------------------------------------- settings/config

def test_settings_validation_and_round_trip():
    s = NeatSettings(pop_size=40, activations=["tanh", "relu"])
    assert NeatSettings.from_dict(json.loads(json.dumps(s.to_dict()))) == s
    for bad in (dict(species_elitism=0), dict(activations=("nope",)), dict(pop_size=1),
                dict(initial_connection="partial_direct"), dict(initial_connection="dense"),
                dict(conn_add_prob=1.5), dict(weight_min_value=5.0, weight_max_value=1.0),
                dict(bias_mutate_rate=float("nan")), dict(elitism=1.0)):
        with pytest.raises(ValueError):
            NeatSettings(**bad)
    with pytest.raises(ValueError, match="unknown field"):
        NeatSettings.from_dict({"pop_sise": 3})


def test_make_neat_config_fields():
    cfg = make_neat_config(83, 31, NeatSettings(pop_size=12, elitism=1))
    gc = cfg.genome_config
    assert (gc.num_inputs, gc.num_outputs) == (83, 31)
    assert gc.feed_forward is True and gc.aggregation_options == ["sum"]
    assert gc.initial_connection == "partial_direct" and gc.connection_fraction == 0.05
    assert cfg.fitness_criterion == "max" and cfg.pop_size == 12
    assert cfg.stagnation_config.species_elitism >= 1
    assert cfg.reproduction_config.elitism == 1
    assert cfg.genome_type is HierGenome and cfg.reproduction_type is HierReproduction
    with pytest.raises(ValueError):
        make_neat_config(0, 3, NeatSettings())


def test_pickling_or_copying_config_keeps_node_ids():
    cfg = make_neat_config(4, 3, NeatSettings())
    gc = cfg.genome_config
    assert gc.get_new_node_key({0: None, 1: None, 2: None}) == 3
    pickle.dumps(cfg)
    copy.deepcopy(cfg)
    clone = pickle.loads(pickle.dumps(gc))
    assert clone.peek_next_node_key() == 4
    assert gc.get_new_node_key({}) == 4
    if neat.__version__ == "2.0.0":           # the quirk we fix, still present in stock
        stock = make_neat_config(4, 3, NeatSettings(), genome_type=neat.DefaultGenome).genome_config
        stock.get_new_node_key({0: None, 1: None, 2: None})
        pickle.dumps(stock)
        assert stock.get_new_node_key({}) == 5


def test_pickled_config_run_equals_plain_run():
    s = NeatSettings(pop_size=20, **RICH)
    plain = evolve_raw(FastGenome, HierReproduction, s, 5, 2, 6, seed=3)
    pickled = evolve_raw(FastGenome, HierReproduction, s, 5, 2, 6, seed=3,
                         pickle_config_each_generation=True)
    assert plain == pickled
    if neat.__version__ == "2.0.0":           # stock genome config diverges
        stock = evolve_raw(neat.DefaultGenome, HierReproduction, s, 5, 2, 6, seed=3)
        stock_pickled = evolve_raw(neat.DefaultGenome, HierReproduction, s, 5, 2, 6, seed=3,
                                   pickle_config_each_generation=True)
        assert stock != stock_pickled


# --------------------------------------------------------------------------- reproduction

@pytest.mark.parametrize("extra,n_in,n_out", [
    (dict(), 6, 3),
    (dict(single_structural_mutation=True), 6, 3),
    (dict(initial_connection="full_direct", num_hidden=2), 7, 4),
])
def test_fast_reproduction_identical_to_stock(extra, n_in, n_out):
    s = NeatSettings(pop_size=30, **{**RICH, **extra})
    stock = evolve_raw(neat.DefaultGenome, neat.DefaultReproduction, s, n_in, n_out, 8, seed=11)
    ours = evolve_raw(FastGenome, HierReproduction, s, n_in, n_out, 8, seed=11)
    assert ours == stock
    assert max(len(set(dict(sp).values())) for _, sp in stock) >= 3, "one species: test too weak"
    last = stock[-1][0]
    assert any(len(g["nodes"]) > n_out for g in last), "no hidden nodes: test too weak"
    assert any(not c["enabled"] for g in last for c in g["connections"])


@pytest.mark.parametrize("threshold", [0.6, 1.5, 2.8, 50.0])
def test_fast_speciation_identical_to_stock(threshold):
    """FastSpeciesSet (a representative's distances to all genomes at once) = neat's speciate."""
    s = NeatSettings(pop_size=40, **{**RICH, "compatibility_threshold": threshold, "max_stagnation": 30})
    stock = evolve_raw(FastGenome, HierReproduction, s, 6, 3, 8, seed=5, species_set_type=neat.DefaultSpeciesSet)
    ours = evolve_raw(FastGenome, HierReproduction, s, 6, 3, 8, seed=5, species_set_type=FastSpeciesSet)
    assert ours == stock
    counts = [len(set(dict(sp).values())) for _, sp in stock]
    assert (max(counts) >= 3) if threshold < 10 else (max(counts) == 1), counts


@pytest.mark.parametrize("n_in,n_out,initial", [(6, 3, "unconnected"), (24, 10, "full_direct")])
def test_population_distances_equal_genome_distance(n_in, n_out, initial):
    """Every row equals FastGenome.distance bit for bit, for members, a genome from outside the
    population (an old representative) and genomes without connections; with genomes of 240+
    genes the sum's order shows (numpy's pairwise sum differs here)."""
    s = NeatSettings(pop_size=30, **{**RICH, "initial_connection": initial})
    config = make_neat_config(n_in, n_out, s)
    evo = Evolution.create(config, 9)
    old = copy.deepcopy(next(iter(evo.population.values())))
    for gen in range(6):
        _fitness(evo.genomes(), config)
        evo.advance()
    pop = dict(evo.population)
    bare = copy.deepcopy(next(iter(pop.values())))
    bare.key, bare.connections = 10 ** 6, {}
    pop[bare.key] = bare
    gconf = config.genome_config
    genomes = list(pop.values())
    seen = set()
    for rep in genomes[:8] + [old, bare]:
        got = population_distances(pop, gconf).row(rep, genomes)
        assert got == [rep.distance(g, gconf) for g in genomes]
        seen.update(got)
    assert len(seen) > 20, "distances all alike: test too weak"


def test_too_many_species_culls_instead_of_crashing():
    s = NeatSettings(pop_size=30, **{**RICH, "compatibility_threshold": 1.0})
    with pytest.raises(RuntimeError, match="Configuration conflict"):
        evolve_raw(neat.DefaultGenome, neat.DefaultReproduction, s, 6, 3, 4, seed=11)
    snaps = evolve_raw(FastGenome, HierReproduction, s, 6, 3, 4, seed=11)
    assert all(len(pop) == 30 for pop, _ in snaps)
    assert max(len(set(dict(sp).values())) for _, sp in snaps) > 10


def _genome_with_cycle(config, key, conns):
    g = config.genome_type(key)
    gc = config.genome_config
    for k in (0, 1, 5, 6, 7):
        g.nodes[k] = g.create_node(gc, k)
    for inn, (a, b, w) in enumerate(conns, 1):
        cg = gc.connection_gene_type((a, b), innovation=inn)
        cg.weight, cg.enabled = w, True
        g.connections[(a, b)] = cg
    return g


def test_fast_crossover_keeps_stock_cycle_semantics():
    """A cyclic fitter parent (never produced by evolution) still gets stock's checks."""
    conns = [(-1, 5, 0.1), (5, 6, 0.2), (6, 7, 0.3), (7, 5, 0.4), (7, 0, 0.5), (6, 1, 0.6),
             (-2, 6, 0.7), (7, 7, 0.8)]
    children = []
    for gtype in (neat.DefaultGenome, FastGenome):
        cfg = make_neat_config(2, 2, NeatSettings(), genome_type=gtype)
        random.seed(5)
        p1 = _genome_with_cycle(cfg, 1, conns)
        p2 = _genome_with_cycle(cfg, 2, conns[:5])
        p1.fitness, p2.fitness = 2.0, 1.0
        child = cfg.genome_type(3)
        child.configure_crossover(p1, p2, cfg.genome_config)
        children.append(genome_to_dict(child))
    assert children[0] == children[1]
    assert len(children[1]["connections"]) < len(conns)     # some genes were refused


def test_hier_genome_pins_outputs_and_matches_stock_crossover():
    class SlowHierGenome(HierGenome):
        def configure_crossover(self, genome1, genome2, config):
            neat.DefaultGenome.configure_crossover(self, genome1, genome2, config)
            pin_output_nodes(self, config)

    s = NeatSettings(pop_size=25, bias_mutate_rate=0.9, **{k: v for k, v in RICH.items()
                                                          if k != "bias_mutate_rate"})
    fast = evolve_raw(HierGenome, HierReproduction, s, 5, 3, 6, seed=2)
    slow = evolve_raw(SlowHierGenome, HierReproduction, s, 5, 3, 6, seed=2)
    assert fast == slow
    for g in fast[-1][0]:
        for nd in g["nodes"]:
            if nd["key"] < 3:
                assert {k: nd[k] for k in OUTPUT_NODE_ATTRIBUTES} == OUTPUT_NODE_ATTRIBUTES
    hidden = [nd for g in fast[-1][0] for nd in g["nodes"] if nd["key"] >= 3]
    assert len({nd["activation"] for nd in hidden}) > 1 and any(nd["bias"] != 0 for nd in hidden)


# --------------------------------------------------------------------------- genome JSON

@pytest.fixture(scope="module")
def evolved():
    """(config, genomes) after a few generations of rich mutation, 6 inputs x 3 outputs."""
    cfg = make_neat_config(6, 3, NeatSettings(pop_size=30, **RICH))
    evo = Evolution.create(cfg, 7)
    for _ in range(10):
        for _, g in evo.genomes():
            g.fitness = len(g.nodes) + random.Random(g.key).random()
        evo.advance()
    return cfg, [g for _, g in evo.genomes()]


def test_genome_json_round_trip(evolved):
    cfg, genomes = evolved
    for g in genomes:
        d = genome_to_dict(g, cfg)
        text = dumps_strict(d)
        back = genome_from_dict(strict_json_loads(text, "genome", ControllerError), cfg)
        assert genome_to_dict(back, cfg) == d
        assert list(back.connections) == list(g.connections)   # gene order kept
        assert type(back) is type(g)


def _base_dict():
    return {"key": 1, "fitness": None, "num_inputs": 2, "num_outputs": 1,
            "nodes": [{"key": 0, "bias": 0.0, "response": 1.0, "activation": "identity",
                       "aggregation": "sum", "time_constant": 1.0},
                      {"key": 4, "bias": 0.5, "response": 1.0, "activation": "tanh",
                       "aggregation": "sum", "time_constant": 1.0},
                      {"key": 5, "bias": 0.5, "response": 1.0, "activation": "tanh",
                       "aggregation": "sum", "time_constant": 1.0}],
            "connections": [{"in": -1, "out": 4, "weight": 0.5, "enabled": True, "innovation": 1},
                            {"in": 4, "out": 5, "weight": 0.5, "enabled": True, "innovation": 2},
                            {"in": 5, "out": 0, "weight": 0.5, "enabled": True, "innovation": 3}]}


def _mut(path, value):
    def f(d):
        obj = d
        for p in path[:-1]:
            obj = obj[p]
        obj[path[-1]] = value
        return d
    return f


def _add_conn(a, b, enabled=True):
    def f(d):
        d["connections"].append({"in": a, "out": b, "weight": 1.0, "enabled": enabled,
                                 "innovation": 9})
        return d
    return f


@pytest.mark.parametrize("edit,message", [
    (_mut(("connections", 0, "weight"), float("nan")), "connection -1->4 weight"),
    (_mut(("connections", 0, "weight"), float("inf")), "must be finite"),
    (_mut(("connections", 0, "weight"), "0.5"), "must be a number"),
    (_mut(("connections", 0, "weight"), True), "must be a number"),
    (_mut(("nodes", 1, "bias"), None), "node 4 bias"),
    (_mut(("nodes", 1, "activation"), "swish"), "node 4: unknown activation"),
    (_mut(("nodes", 1, "aggregation"), "avg"), "unknown aggregation"),
    (_mut(("nodes", 1, "aggregation"), "product"), "unsupported aggregation"),
    (_mut(("nodes", 0, "bias"), 0.3), "node 0: output node bias"),
    (_mut(("nodes", 0, "key"), 7), "output node(s) [0] missing"),
    (_mut(("nodes", 2, "key"), 4), "node 4: duplicate"),
    (_mut(("nodes", 1, "key"), -3), "input pins"),
    (_mut(("num_inputs",), 3), "num_inputs is 3"),
    (_mut(("num_outputs",), 2), "num_outputs is 2"),
    (_mut(("connections", 0, "enabled"), 1), "enabled must be"),
    (_mut(("connections", 0, "innovation"), -1), "innovation"),
    (_mut(("extra",), 1), "unknown field"),
    (_add_conn(4, -2), "connection 4->-2: connection into input pin"),
    (_add_conn(-3, 0), "connection -3->0: dangling, input pin"),
    (_add_conn(9, 0), "connection 9->0: dangling, source"),
    (_add_conn(4, 9), "connection 4->9: dangling, target"),
    (_add_conn(0, 4), "out of output node"),
    (_add_conn(5, 4), "cycle"),
    (_add_conn(5, 4, enabled=False), "cycle"),
    (_add_conn(5, 5), "cycle"),
    (_add_conn(-1, 4), "duplicate connection"),
])
def test_genome_from_dict_rejects(edit, message):
    cfg = make_neat_config(2, 1, NeatSettings())
    genome_from_dict(_base_dict(), cfg)                       # the base is valid
    with pytest.raises(ControllerError) as e:
        genome_from_dict(edit(_base_dict()), cfg)
    assert message in str(e.value)


def test_genome_from_dict_size_limit_and_strict_json():
    cfg = make_neat_config(2, 1, NeatSettings())
    with pytest.raises(ControllerError, match="exceed the limit"):
        genome_from_dict(_base_dict(), cfg, max_genes=5)
    text = json.dumps(_base_dict()).replace('"weight": 0.5', '"weight": NaN', 1)
    with pytest.raises(ControllerError, match="NaN"):
        strict_json_loads(text, "genome", ControllerError)
    with pytest.raises(ControllerError, match="Infinity"):
        strict_json_loads('{"a": -Infinity}', "genome", ControllerError)
    with pytest.raises(ValueError):
        dumps_strict({"a": float("nan")})


# --------------------------------------------------------------------------- evolution state

def _fitness(genomes, config):
    """Deterministic fitness from the compiled network's outputs."""
    n_in = config.genome_config.num_inputs
    x = np.tile(np.linspace(-1.0, 1.0, n_in), (len(genomes), 1))
    y = compile_networks([[g] for _, g in genomes], n_in,
                         config.genome_config.num_outputs).activate(x)
    for (_, g), row in zip(genomes, y):
        g.fitness = -float(np.sum((row - 0.5) ** 2))


STATE_SETTINGS = dict(pop_size=30, node_add_prob=0.4, conn_add_prob=0.5,
                      compatibility_threshold=1.5, max_stagnation=2,
                      initial_connection="partial_direct 0.3")


def test_evolution_resume_is_exact():
    n, k = 8, 3
    straight = Evolution.create(make_neat_config(8, 3, NeatSettings(**STATE_SETTINGS)), 42)
    stats = [straight.run_generation(_fitness) for _ in range(n)]
    resumed = Evolution.create(make_neat_config(8, 3, NeatSettings(**STATE_SETTINGS)), 42)
    for _ in range(k):
        resumed.run_generation(_fitness)
    text = resumed.to_json()
    del resumed
    random.seed(12345)                                  # unrelated global random use
    fresh = Evolution.from_json(text, make_neat_config(8, 3, NeatSettings(**STATE_SETTINGS)))
    assert fresh.to_json() == text
    for _ in range(n - k):
        fresh.run_generation(_fitness)
    assert genome_to_dict(fresh.best_genome) == genome_to_dict(straight.best_genome)
    assert fresh.to_json() == straight.to_json()
    assert fresh.generation == n
    # the resumed state was not trivial: several species, and evolution had improved on generation 0
    assert max(s["species"] for s in stats[:k]) > 1
    assert stats[-1]["best_ever_fitness"] > stats[0]["best_fitness"]


RESUME_SCRIPT = """
import sys
sys.path.insert(0, sys.argv[1])
from tests.test_neat import _fitness, STATE_SETTINGS
from blender_hierneat.sim.neat import Evolution, NeatSettings, make_neat_config
evo = Evolution.from_json(sys.stdin.read(), make_neat_config(8, 3, NeatSettings(**STATE_SETTINGS)))
for _ in range(3):
    evo.run_generation(_fitness)
sys.stdout.write(evo.to_json())
"""


def test_evolution_resume_in_fresh_process():
    evo = Evolution.create(make_neat_config(8, 3, NeatSettings(**STATE_SETTINGS)), 9)
    evo.run_generation(_fitness)
    text = evo.to_json()
    for _ in range(3):
        evo.run_generation(_fitness)
    out = subprocess.run([sys.executable, "-c", RESUME_SCRIPT, ROOT], input=text,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout == evo.to_json()


def test_evolution_isolated_from_global_random():
    def noisy(genomes, config):
        random.seed(0)                       # like neat's ParallelEvaluator does per genome
        random.random()
        pickle.dumps(config)
        _fitness(genomes, config)

    runs = []
    for f in (_fitness, noisy):
        evo = Evolution.create(make_neat_config(8, 3, NeatSettings(**STATE_SETTINGS)), 5)
        for _ in range(4):
            evo.run_generation(f)
        runs.append(evo.to_json())
    assert runs[0] == runs[1]


def test_evolution_clamps_nonfinite_fitness_and_validates_seed():
    evo = Evolution.create(make_neat_config(3, 2, NeatSettings(pop_size=10, nonfinite_fitness=-5.0)), 1)
    for i, (_, g) in enumerate(evo.genomes()):
        g.fitness = [float("nan"), float("inf"), -float("inf")][i % 3] if i < 6 else 1.0
    stats = evo.advance()
    assert stats["best_fitness"] == 1.0 and math.isfinite(stats["mean_fitness"])
    evo.to_json()
    for bad in (None, "1", 1.5, True, -1, 2 ** 63):
        with pytest.raises(ValueError):
            validate_seed(bad)
        with pytest.raises(ValueError):
            Evolution.create(make_neat_config(3, 2, NeatSettings(pop_size=10)), bad)


def test_evolution_state_rejects_bad_data():
    cfg = lambda **kw: make_neat_config(4, 2, NeatSettings(  # noqa: E731
        pop_size=10, initial_connection="full_direct", **kw))
    evo = Evolution.create(cfg(), 3)
    evo.run_generation(_fitness)
    good = evo.to_dict()
    Evolution.from_dict(json.loads(json.dumps(good)), cfg())

    def bad(edit, message, config=None):
        d = json.loads(json.dumps(good))
        edit(d)
        with pytest.raises(ControllerError, match=message):
            Evolution.from_dict(d, config or cfg())

    bad(lambda d: d.update(format="x"), "format")
    bad(lambda d: None, "settings differ.*elitism", cfg(elitism=1))
    bad(lambda d: None, "layout", make_neat_config(5, 2, NeatSettings(
        pop_size=10, initial_connection="full_direct")))
    bad(lambda d: d["reproduction"].update(next_genome_key=1), "next_genome_key")
    bad(lambda d: d["reproduction"].update(innovation_counter=0), "innovation_counter")
    bad(lambda d: d["rng"].update(state=[1, 2]), "rng")
    bad(lambda d: d["species_set"]["species"][0].update(representative=99999), "representative")
    bad(lambda d: d["species_set"]["species"][0]["members"].pop(), "exactly one species")
    bad(lambda d: d["population"][0]["connections"][0].update(weight=float("nan")), "weight")
    bad(lambda d: d.update(next_node_key=0), "next_node_key")
    text = evo.to_json()
    assert '"weight": ' in text
    with pytest.raises(ControllerError, match="NaN"):
        Evolution.from_json(re.sub(r'"weight": [^,}]+', '"weight": NaN', text, count=1), cfg())


# --------------------------------------------------------------------------- compiled networks

def test_activations_are_position_independent():
    """Each ufunc result depends only on its element (premise of bitwise batching)."""
    rng = np.random.default_rng(1)
    z = np.concatenate([rng.normal(scale=3.0, size=997), [0.0, -0.0, 1e-9, -1e-9, 40.0, -40.0]])
    for name, f in ACTIVATIONS.items():
        full = f(z.copy())
        for n in (1, 2, 3, 7, 8, 9, 17, 64, 150):
            for start in (0, 1, 5):
                part = f(z[start:start + n].copy())
                assert part.tobytes() == full[start:start + n].tobytes(), (name, n, start)


def test_matches_neat_feed_forward(evolved):
    cfg, genomes = evolved
    rng = np.random.default_rng(3)
    x = rng.normal(scale=2.0, size=(len(genomes), 6))
    y = compile_networks([[g] for g in genomes], 6, 3).activate(x)
    used_acts = set()
    for b, g in enumerate(genomes):
        ff = neat.nn.FeedForwardNetwork.create(g, cfg)
        for row in (x[b], rng.normal(size=6)):
            ours = compile_networks([[g]], 6, 3).activate(row[None, :])[0]
            assert np.max(np.abs(np.array(ff.activate(list(row))) - ours)) <= 1e-12
        assert np.max(np.abs(np.array(ff.activate(list(x[b]))) - y[b])) <= 1e-12
        used_acts |= {n.activation for k, n in g.nodes.items() if k >= 3}
    assert len(used_acts) >= 4 and sum(len(g.nodes) > 3 for g in genomes) >= 10


@pytest.fixture(scope="module")
def hierarchy():
    """150 individuals of three modules (two frozen, one evolving), 83 inputs x 31 outputs."""
    s = dict(node_add_prob=0.5, conn_add_prob=0.5, activations=("tanh", "sigmoid", "relu"),
             activation_default="random", activation_mutate_rate=0.1,
             response_mutate_rate=0.2, response_mutate_power=0.2)
    frozen = []
    for seed in (1, 2):
        evo = Evolution.create(make_neat_config(83, 31, NeatSettings(pop_size=20, **s)), seed)
        for _ in range(4):
            for _, g in evo.genomes():
                g.fitness = len(g.connections) + random.Random(g.key).random()
            evo.advance()
        frozen.append(max((g for _, g in evo.genomes()), key=lambda g: len(g.nodes)))
    evo = Evolution.create(make_neat_config(83, 31, NeatSettings(pop_size=150, **s)), 3)
    for _ in range(3):
        for _, g in evo.genomes():
            g.fitness = random.Random(g.key).random()
        evo.advance()
    return frozen, [g for _, g in evo.genomes()]


def _empty_module(n_in, n_out):
    cfg = make_neat_config(n_in, n_out, NeatSettings())
    return genome_from_dict({"key": 1, "connections": [], "nodes": [
        dict(key=k, time_constant=1.0, **OUTPUT_NODE_ATTRIBUTES) for k in range(n_out)]}, cfg)


def test_batch_is_bitwise_equal_to_single(hierarchy):
    frozen, evolving = hierarchy
    dense = Evolution.create(make_neat_config(83, 31, NeatSettings(
        pop_size=4, initial_connection="full_direct", num_hidden=2)), 4).genomes()[0][1]
    empty = _empty_module(83, 31)
    e = evolving
    inds = ([frozen + [g] for g in e[:100]]                       # training batch shape
            + [[e[b], e[b + 1], e[b + 2]] for b in range(100, 145)]  # other frozen parts
            + [[dense, frozen[0], e[145]], [empty, empty, e[146]], [e[147], dense, empty],
               [empty, empty, empty], [dense, dense, e[148]]])
    x = np.random.default_rng(5).normal(size=(len(inds), 83))
    net = compile_networks(inds, 83, 31)
    y = net.activate(x)
    assert len(inds) == 150 and len(set(net.n_hidden)) > 3 and net.n_layers >= 2
    assert max(net.n_connections) > 10 * min(c for c in net.n_connections if c)
    for b in range(len(inds)):
        alone = compile_networks([inds[b]], 83, 31).activate(x[b:b + 1])
        assert np.array_equal(alone, y[b:b + 1]) and alone.tobytes() == y[b:b + 1].tobytes(), b
    rev = compile_networks(inds[::-1], 83, 31).activate(x[::-1])
    assert rev[::-1].tobytes() == y.tobytes()
    assert np.all(np.isfinite(y)) and np.std(y) > 0 and not np.any(y[-2])


def test_empty_new_module_and_disabled_module(hierarchy):
    frozen, evolving = hierarchy
    empty = _empty_module(83, 31)
    x = np.random.default_rng(6).normal(size=(1, 83))
    alone = compile_networks([frozen], 83, 31).activate(x)
    assert compile_networks([frozen + [empty]], 83, 31).activate(x).tobytes() == alone.tobytes()
    g = evolving[0]
    switched = compile_networks([frozen + [g]], 83, 31, module_enabled=[True, True, False]).activate(x)
    assert switched.tobytes() == alone.tobytes()
    merged = compile_networks([frozen + [g]], 83, 31).activate(x)
    parts = sum(compile_networks([[m]], 83, 31).activate(x) for m in frozen + [g])
    assert np.allclose(merged, parts, rtol=0, atol=1e-12) and not np.array_equal(merged, alone)
    only_first = compile_networks([frozen + [g]], 83, 31, module_enabled=[True, False, False])
    assert only_first.activate(x).tobytes() == compile_networks([frozen[:1]], 83, 31).activate(x).tobytes()


def test_shared_prefix_and_joint_planning_agree(hierarchy):
    """The cached frozen-prefix path equals planning all modules jointly, bitwise."""
    frozen, evolving = hierarchy
    inds = [frozen + [g] for g in evolving[:40]]
    x = np.random.default_rng(8).normal(size=(len(inds), 83))
    some_hidden = next(k for k in frozen[0].nodes if k >= 31)
    split = compile_networks(inds, 83, 31).activate(x)
    joint = compile_networks(inds, 83, 31, exposed=[[], [], [(0, some_hidden)]]).activate(x)
    assert split.tobytes() == joint.tobytes()


def _tiny_genome(cfg, key, nodes, conns):
    d = {"key": key, "nodes": [dict(key=k, time_constant=1.0, **OUTPUT_NODE_ATTRIBUTES) for k in range(2)]
         + [dict(key=k, bias=b, response=1.0, activation="tanh", aggregation="sum", time_constant=1.0)
            for k, b in nodes],
         "connections": [dict(zip(("in", "out", "weight"), c), enabled=True, innovation=i)
                         for i, c in enumerate(conns)]}
    return genome_from_dict(d, cfg)


def test_exposed_hidden_nodes():
    base = make_neat_config(3, 2, NeatSettings())
    wide = make_neat_config(4, 2, NeatSettings())          # 3 inputs + 1 exposed
    # module 0: input -1 -> 5 -> output 0; node 6 (fed by -2) reaches no output
    m0 = _tiny_genome(base, 1, [(5, 0.1), (6, -0.2)], [(-1, 5, 0.7), (5, 0, 1.3), (-2, 6, 0.4)])
    m1 = _tiny_genome(wide, 2, [], [(-4, 1, 2.0), (-3, 1, 0.5)])
    x = np.array([[0.3, -0.6, 0.9]])
    h5 = math.tanh(2.5 * (0.1 + 0.7 * 0.3))
    h6 = math.tanh(2.5 * (-0.2 + 0.4 * -0.6))
    for key, h in ((5, h5), (6, h6)):
        net = compile_networks([[m0, m1]], 3, 2, exposed=[[], [(0, key)]])
        y = net.activate(x)[0]
        assert y[0] == pytest.approx(1.3 * h5, abs=1e-14)
        assert y[1] == pytest.approx(0.5 * 0.9 + 2.0 * h, abs=1e-14)
    off = compile_networks([[m0, m1]], 3, 2, module_enabled=[False, True], exposed=[[], [(0, 6)]])
    assert off.activate(x)[0].tolist() == [0.0, 0.5 * 0.9]
    assert compile_networks([[m0]], 3, 2).n_hidden == [1]             # node 6 pruned
    with pytest.raises(ControllerError, match="does not exist"):
        compile_networks([[m0, m1]], 3, 2, exposed=[[], [(0, 99)]]).activate(x)
    with pytest.raises(ControllerError, match="dangling"):
        compile_networks([[m0, m1]], 3, 2)                  # m1 uses an input that is not there


def test_compile_rejects_cycles():
    cfg = make_neat_config(2, 2, NeatSettings())
    g = _tiny_genome(cfg, 1, [(5, 0.0), (6, 0.0)], [(-1, 5, 1.0), (5, 6, 1.0), (6, 0, 1.0)])
    cg = cfg.genome_config.connection_gene_type((6, 5), innovation=99)
    cg.weight, cg.enabled = 1.0, True
    g.connections[(6, 5)] = cg
    with pytest.raises(ControllerError, match="cycle"):
        compile_networks([[g]], 2, 2)
    cg.enabled = False                                      # disabled: not part of the net
    assert compile_networks([[g]], 2, 2).n_hidden == [2]
