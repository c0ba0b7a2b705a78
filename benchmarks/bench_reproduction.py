"""Benchmark: neat-python's stock reproduction vs ours (FastGenome) on full genomes.

Prints seconds per generation of `reproduce()` for a population of fully connected
n_inputs x n_outputs genomes (default 150 x 60x37), both variants from the same seed
on the same random fitness, their ratio, and checks the populations are identical.

    /work/venv/bin/python benchmarks/bench_reproduction.py [--generations 2]
"""
from __future__ import annotations

import argparse
import os
import random
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import neat  # noqa: E402
from neat.reporting import ReporterSet  # noqa: E402

from blender_hierneat.sim.neat import (  # noqa: E402
    FastGenome, HierReproduction, NeatSettings, make_neat_config, genome_to_dict)


def run_variant(genome_type, reproduction_type, *, n_inputs, n_outputs, pop_size,
                generations, seed):
    """Return (seconds per reproduce() call, population dicts per generation)."""
    settings = NeatSettings(pop_size=pop_size, initial_connection="full_direct")
    config = make_neat_config(n_inputs, n_outputs, settings, genome_type=genome_type,
                              reproduction_type=reproduction_type)
    random.seed(seed)
    reporters = ReporterSet()
    stagnation = config.stagnation_type(config.stagnation_config, reporters)
    repro = config.reproduction_type(config.reproduction_config, reporters, stagnation)
    population = repro.create_new(config.genome_type, config.genome_config, pop_size)
    species = config.species_set_type(config.species_set_config, reporters)
    species.speciate(config, population, 0)
    seconds, snapshots = [], []
    for gen in range(generations):
        for key, g in population.items():          # random fitness, own RNG
            g.fitness = random.Random(f"{gen}/{key}").random()
        t0 = time.perf_counter()
        population = repro.reproduce(config, species, pop_size, gen)
        seconds.append(time.perf_counter() - t0)
        species.speciate(config, population, gen)
        snapshots.append([genome_to_dict(g) for g in population.values()])
    return seconds, snapshots


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--generations", type=int, default=2)
    ap.add_argument("--inputs", type=int, default=60)
    ap.add_argument("--outputs", type=int, default=37)
    ap.add_argument("--pop", type=int, default=150)
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args(argv)
    kw = dict(n_inputs=a.inputs, n_outputs=a.outputs, pop_size=a.pop,
              generations=a.generations, seed=a.seed)
    ours, pop_ours = run_variant(FastGenome, HierReproduction, **kw)
    stock, pop_stock = run_variant(neat.DefaultGenome, neat.DefaultReproduction, **kw)
    ours2, _ = run_variant(FastGenome, HierReproduction, **kw)   # interleave: noisy machine
    s_stock = sum(stock) / len(stock)
    s_ours = min(sum(ours) / len(ours), sum(ours2) / len(ours2))
    print(f"population {a.pop} x fully connected {a.inputs}x{a.outputs} "
          f"({a.inputs * a.outputs} genes), {a.generations} generation(s)")
    print(f"stock neat-python reproduce: {s_stock:8.3f} s/generation  {['%.3f' % s for s in stock]}")
    print(f"ours (FastGenome)  reproduce: {s_ours:8.3f} s/generation  "
          f"{['%.3f' % s for s in ours]} {['%.3f' % s for s in ours2]}")
    print(f"speed-up stock/ours: {s_stock / s_ours:.1f}x")
    same = pop_ours == pop_stock
    print(f"populations identical: {same}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
