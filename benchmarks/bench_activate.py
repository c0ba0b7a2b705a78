"""Benchmark: BatchedNet.activate for a population of merged module hierarchies.

B individuals (default 150) x 83 inputs x 31 outputs, each individual = two frozen
modules + one evolving module, sparse genomes ("partial_direct 0.05") with a few
hidden nodes.  Prints compile time, activate time per call, and neat-python's
FeedForwardNetwork.activate over the same single-module genomes for reference.

    /work/venv/bin/python benchmarks/bench_activate.py
"""
from __future__ import annotations

import argparse
import os
import random
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import neat  # noqa: E402

from blender_hierneat.sim.neat import (  # noqa: E402
    Evolution, NeatSettings, compile_networks, make_neat_config)


def evolved_genomes(n_in, n_out, pop, generations, seed):
    s = NeatSettings(pop_size=pop, node_add_prob=0.3, conn_add_prob=0.5)
    cfg = make_neat_config(n_in, n_out, s)
    evo = Evolution.create(cfg, seed)
    for _ in range(generations):
        for _, g in evo.genomes():
            g.fitness = random.Random(g.key).random() + len(g.nodes)
        evo.advance()
    return cfg, [g for _, g in evo.genomes()]


def best_of(fn, repeat):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times), float(np.median(times))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=150)
    ap.add_argument("--inputs", type=int, default=83)
    ap.add_argument("--outputs", type=int, default=31)
    ap.add_argument("--generations", type=int, default=8)
    a = ap.parse_args(argv)
    n_in, n_out, B = a.inputs, a.outputs, a.batch
    _, frozen0 = evolved_genomes(n_in, n_out, 20, a.generations, 1)
    _, frozen1 = evolved_genomes(n_in, n_out, 20, a.generations, 2)
    cfg, evolving = evolved_genomes(n_in, n_out, B, a.generations, 3)
    frozen = [max(frozen0, key=lambda g: len(g.nodes)), max(frozen1, key=lambda g: len(g.nodes))]
    inds = [frozen + [g] for g in evolving]

    t_compile, _ = best_of(lambda: compile_networks(inds, n_in, n_out), 5)
    net = compile_networks(inds, n_in, n_out)
    x = np.random.default_rng(0).normal(size=(B, n_in))
    t_act, t_med = best_of(lambda: net.activate(x), 300)

    ffs = [neat.nn.FeedForwardNetwork.create(g, cfg) for g in evolving]
    rows = [list(r) for r in x]
    t_neat, _ = best_of(lambda: [f.activate(r) for f, r in zip(ffs, rows)], 20)
    net1 = compile_networks([[g] for g in evolving], n_in, n_out)
    t_act1, _ = best_of(lambda: net1.activate(x), 300)

    print(f"B={B}, {n_in} inputs, {n_out} outputs, 3 modules per individual; "
          f"hidden nodes per individual {min(net.n_hidden)}..{max(net.n_hidden)}, "
          f"connections {min(net.n_connections)}..{max(net.n_connections)}, "
          f"{net.n_layers} hidden layers")
    print(f"compile_networks:        {t_compile * 1e3:8.2f} ms")
    print(f"BatchedNet.activate:     {t_act * 1e6:8.1f} us/call best, {t_med * 1e6:.1f} us median "
          f"(x250 calls/generation = {250 * t_med * 1e3:.1f} ms)")
    print(f"  evolving module only:  {t_act1 * 1e6:8.1f} us/call")
    print(f"neat FeedForwardNetwork: {t_neat * 1e6:8.1f} us for the {B} evolving modules "
          f"(ratio neat/ours-single-module {t_neat / t_act1:.0f}x)")


if __name__ == "__main__":
    main()
