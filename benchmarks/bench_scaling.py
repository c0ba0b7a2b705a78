"""Scaling study: seconds per generation against population, rig size, threads and backend.

Regenerates docs/scaling.md (the measured tables, then the extrapolation to N
machines computed from them):

    /work/venv/bin/python benchmarks/bench_scaling.py [--repeats 3] [--seconds 2]
        [--populations 50,100,200,500,1000] [--out docs/scaling.md] [--no-ray]

What one "generation" is here: the standing task (random pushes at the pelvis)
with the posing module frozen underneath, one episode per genome, of
``--seconds`` simulated seconds (short, so the study fits this machine; the
default training episode is longer and evaluation time grows with it), on
generation-0 genomes of a real training run (the Trainer's own initial
population). Evaluation = ``local_fitness`` (lock-stepped Batch, early
termination as in training). Serial part = everything else in
``Trainer.run``'s generation loop (reproduction, speciation, bookkeeping),
measured over a few generations with a zero-cost evaluator. Ray = the same
genomes through ``RayEvaluator`` on a private cluster on this machine (one
single-threaded actor per CPU), compared with the local evaluator on the same
number of threads in the same run. Every timing is the median of
``--repeats``; runs alternate local and Ray so that the machine's noise hits
both alike.
"""
from __future__ import annotations

import argparse
import copy
import json
import math
import os
import platform
import statistics
import sys
import time

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
sys.path.insert(0, ROOT)

import numpy as np  # noqa: E402

from blender_hierneat.sim.control.controller import build_network, task_inputs  # noqa: E402
from blender_hierneat.sim.physics.episodes import EpisodeRunner  # noqa: E402
from blender_hierneat.sim.training.events import EventLog  # noqa: E402
from blender_hierneat.sim.neat.serial import genome_to_dict  # noqa: E402
from blender_hierneat.sim.training.ray_backend import network_form  # noqa: E402  (imports no Ray)
from blender_hierneat.sim.rig.spec import RigSpec  # noqa: E402
from blender_hierneat.sim.physics.tasks import default_task, make_schedule  # noqa: E402
from blender_hierneat.sim.training.trainer import Trainer, TrainSettings, local_fitness  # noqa: E402
from blender_hierneat.sim.util.jsonio import atomic_write_text  # noqa: E402

RIGS = {"humanoid16": os.path.join(ROOT, "blender_hierneat", "rigs", "humanoid16.json"),
        "humanoid_large": os.path.join(ROOT, "blender_hierneat", "rigs", "humanoid_large.json")}


class _Captured(Exception):
    pass


def settings(n: int, seconds: float, generations: int = 1) -> TrainSettings:
    posing = {**default_task("posing").to_dict(), "seconds": 0.2}
    standing = {**default_task("standing").to_dict(), "seconds": seconds}
    return TrainSettings(modules=["posing", "standing"], population=n,
                         generations={"posing": 1, "standing": generations}, final_candidates=2,
                         final_episodes=1, tasks={"posing": posing, "standing": standing},
                         stop_at_targets=False)    # a target check is not part of a generation


def capture(spec: RigSpec, n: int, seconds: float):
    """(trainer, frozen modules, genomes, task, seeds) of the first standing generation of a real run."""
    got = {}

    class Capture:
        def evaluate(self, frozen, genomes, task, seeds):
            if task.name == "standing":
                got.update(frozen=list(frozen), genomes=copy.deepcopy(genomes), task=task, seeds=list(seeds))
                raise _Captured()
            return local_fitness(t.runner, frozen, genomes, task, seeds)

    t = Trainer(spec, settings(n, seconds), workers=2, evaluator=Capture())
    try:
        t.run()
    except _Captured:
        pass
    return t, got["frozen"], got["genomes"], got["task"], got["seeds"]


def median_time(fn, repeats: int) -> tuple[float, list]:
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts), ts


def serial_part(spec: RigSpec, n: int, seconds: float, generations: int = 6) -> dict:
    """Seconds per generation outside evaluation (reproduction, speciation, bookkeeping), and genome sizes."""
    eval_s, eval_cpu = [], []
    sizes, nsizes = {}, {}

    class Free:
        def evaluate(self, frozen, genomes, task, seeds):
            t0, c0 = time.perf_counter(), time.process_time()
            rng = np.random.default_rng([g.key for g in genomes[:1]] + [len(genomes)])
            f = rng.uniform(0.0, 100.0, len(genomes))
            if task.name == "standing":
                gen = t.evolution.generation if t.evolution is not None else -1
                sizes[gen] = statistics.mean(len(json.dumps(genome_to_dict(g), separators=(",", ":")))
                                             for g in genomes)
                nsizes[gen] = statistics.mean(len(json.dumps(network_form(g, t.layout.n_outputs),
                                                             separators=(",", ":"))) for g in genomes)
                eval_s.append(time.perf_counter() - t0)      # all of this is outside the serial part
                eval_cpu.append(time.process_time() - c0)
            return f

    gens, gen_cpu = [], []

    class Log(EventLog):
        def emit(self, type_, **f):
            if type_ == "generation" and f.get("module") == "standing":
                gens.append(f["seconds"])
                gen_cpu.append(time.process_time())
            return super().emit(type_, **f)

    # time reproduction and speciation inside the generation (wrapping the classes for this run only)
    from blender_hierneat.sim.neat.genome import HierReproduction
    from blender_hierneat.sim.neat.species import FastSpeciesSet

    parts = {"reproduce": [], "speciate": []}
    originals = {"reproduce": (HierReproduction, HierReproduction.reproduce),
                 "speciate": (FastSpeciesSet, FastSpeciesSet.speciate)}

    def timed(name, fn):
        def wrapper(*a, **k):
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                parts[name].append(time.perf_counter() - t0)
        return wrapper

    for name, (cls, fn) in originals.items():
        setattr(cls, name, timed(name, fn))
    try:
        t = Trainer(spec, settings(n, seconds, generations), workers=1, evaluator=Free(),
                    events=Log(progress=False))
        t.run()
    finally:
        for name, (cls, fn) in originals.items():
            setattr(cls, name, fn)
    per_gen = [g - e for g, e in zip(gens, eval_s)]
    # CPU time of this process between one generation's event and the next, minus the evaluator's:
    # what the serial part costs whatever else the machine runs
    per_gen_cpu = [b - a - e for a, b, e in zip(gen_cpu, gen_cpu[1:], eval_cpu[1:])]
    # the standing stage's calls are the last `generations` ones (speciate: one more, at creation)
    rep = parts["reproduce"][-generations:]
    spe = parts["speciate"][-generations:]
    return {"serial_s": statistics.median(per_gen[1:] or per_gen), "serial_all_s": per_gen,
            "serial_cpu_s": statistics.median(per_gen_cpu) if per_gen_cpu else None,
            "reproduce_s": statistics.median(rep[1:] or rep), "speciate_s": statistics.median(spe[1:] or spe),
            "genome_json_bytes": {str(k): round(v) for k, v in sorted(sizes.items())},
            "network_json_bytes": {str(k): round(v) for k, v in sorted(nsizes.items())}}


def measure(args) -> dict:
    pops = [int(p) for p in args.populations.split(",")]
    out = {"machine": {"cpus": os.cpu_count(), "cpu": _cpu_model(), "python": platform.python_version()},
           "seconds": args.seconds, "repeats": args.repeats, "populations": pops, "rigs": {}}
    import mujoco

    out["machine"]["mujoco"] = mujoco.__version__
    out["default_seconds"] = {name: default_task(name).seconds for name in ("posing", "standing", "reaching")}
    for rig, path in RIGS.items():
        if args.rigs and rig not in args.rigs.split(","):
            continue
        spec = RigSpec.load(path)
        r = out["rigs"][rig] = {"bodies": len(spec.bodies), "dofs": len(spec.dofs), "rows": []}
        trainer, frozen, genomes_all, task, seeds = capture(spec, max(pops), args.seconds)
        r["inputs"], r["outputs"] = trainer.layout.n_inputs, trainer.layout.n_outputs
        ev = None
        if not args.no_ray:
            from blender_hierneat.sim.training.ray_backend import RayEvaluator

            t0 = time.perf_counter()
            ev = RayEvaluator(spec, trainer.sim, trainer.layout, num_cpus=os.cpu_count())
            r["ray_start_s"] = time.perf_counter() - t0
            r["ray_workers"] = ev.num_workers
        runners = {k: EpisodeRunner(trainer.cm, trainer.layout, nthread=k) for k in (1, 2)}
        try:
            tiny_task = copy.deepcopy(task)          # for warming up caches (Batch of n, actors) cheaply
            tiny_task.seconds = 0.02
            tiny_task.pushes = None
            for n in pops:
                genomes = genomes_all[:n]
                row = {"n": n, "load_before": os.getloadavg()[0]}
                # which variants: every n gets local 1 and 2 threads and Ray (one chunk per actor);
                # the largest n also Ray with 4 chunks per actor and Ray with full genome dicts
                variants = [("local_t1", 1, None, None), ("local_t2", 2, None, None)]
                if ev is not None:
                    variants.append(("ray", None, None, "network"))
                    if n == max(pops):
                        variants += [("ray_small_chunks", None, max(2, math.ceil(n / (4 * ev.num_workers))), "network"),
                                     ("ray_genome_wire", None, None, "genome")]
                for label, k, chunk, wire in variants:            # warm caches
                    if k:
                        trainer.runner = runners[k]
                        local_fitness(trainer.runner, frozen, genomes, tiny_task, seeds)
                    else:
                        ev.chunk_size, ev.wire = chunk, wire
                        ev.evaluate(frozen, genomes, tiny_task, seeds)
                times = {label: [] for label, *_ in variants}
                stats, results = {}, {}
                for _ in range(args.repeats):        # interleaved: the machine's noise hits every variant alike
                    for label, k, chunk, wire in variants:
                        if k:
                            trainer.runner = runners[k]
                            t0 = time.perf_counter()
                            results[label] = local_fitness(trainer.runner, frozen, genomes, task, seeds)
                        else:
                            ev.chunk_size, ev.wire = chunk, wire
                            t0 = time.perf_counter()
                            results[label] = ev.evaluate(frozen, genomes, task, seeds)
                            stats[label] = ev.last_stats
                        times[label].append(time.perf_counter() - t0)
                if ev is not None:
                    ev.chunk_size, ev.wire = None, "network"
                for label in results:
                    assert results[label].tobytes() == results["local_t1"].tobytes(), f"{label} differs from local"
                for label, ts in times.items():
                    row[f"{label}_s"] = statistics.median(ts)
                    row[f"{label}_all"] = ts
                    if label.startswith("ray"):
                        st = stats[label]
                        row[f"{label}_overhead_s"] = statistics.median(
                            [a - b for a, b in zip(ts, times["local_t2"])])
                        row[f"{label}_chunks"] = st["chunks"]
                        row[f"{label}_bytes_out"] = st["bytes_out"]
                        row[f"{label}_serialize_s"] = st["serialize_s"]
                        row[f"{label}_worker_decode_s"] = st["decode_s"]
                        row[f"{label}_worker_eval_max_s"] = max(st["eval_s"])
                trainer.runner = runners[2]
                m = min(n, 100)
                net = build_network(trainer.layout, frozen, candidates=genomes[:m],
                                    candidate_inputs=task_inputs(trainer.layout, task))
                survived = runners[2].run(net, m, task, make_schedule(task, trainer.sim.control_hz, seeds[0])).survived
                row["full_episode_fraction"] = float(np.mean(survived) / round(task.seconds * trainer.sim.control_hz))
                row.update(serial_part(spec, n, args.seconds))
                row["load_after"] = os.getloadavg()[0]
                r["rows"].append(row)
                print(json.dumps({"rig": rig, **{k: v for k, v in row.items() if not k.endswith("_all")}}),
                      flush=True)
            # the fixed cost of one Ray round trip: one genome, a 0.02 s episode
            if ev is not None:
                g1 = genomes_all[:1]
                trainer.runner = runners[1]
                ev.evaluate(frozen, g1, tiny_task, seeds)
                local_fitness(trainer.runner, frozen, g1, tiny_task, seeds)
                lat = []
                for _ in range(20):
                    t0 = time.perf_counter()
                    ev.evaluate(frozen, g1, tiny_task, seeds)
                    a = time.perf_counter() - t0
                    t0 = time.perf_counter()
                    local_fitness(trainer.runner, frozen, g1, tiny_task, seeds)
                    lat.append(a - (time.perf_counter() - t0))
                r["ray_round_trip_s"] = statistics.median(lat)
                r["module_json_bytes"] = [len(ev._module(m)[1]) for m in frozen]
        finally:
            if ev is not None:
                ev.close()
    return out


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "?"


# ------------------------------------------------------------------ the report
def _f(x, nd=2):
    return f"{x:.{nd}f}"


def fit_line(xs, ys) -> tuple[float, float]:
    """Least-squares a + b*x."""
    b, a = np.polyfit(np.asarray(xs, float), np.asarray(ys, float), 1)
    return float(a), float(b)


BANDWIDTH = 117e6        # bytes/s: 1 Gbit/s Ethernet (assumed)
LAN_RTT = 0.0002         # s per round trip on a LAN, on top of Ray's own round trip measured on loopback (assumed)


def model(r: dict, n: int, machines: int, cores: int = 2) -> dict:
    """Seconds per generation of n genomes on `machines` machines like this one (one actor per core),
    from the measured figures of rig r: serial work, encoding, network, the slowest chunk."""
    rows = sorted(r["rows"], key=lambda row: row["n"])
    a, b = fit_line([row["n"] for row in rows], [row["local_t1_s"] for row in rows])
    big = rows[-1]
    p = machines * cores
    m = math.ceil(n / p)
    serial = big["serial_s"] / big["n"] * n           # reproduction etc. (per genome, measured at the largest n)
    enc = big.get("ray_serialize_s", 0.0) / big["n"] * n
    dec = big.get("ray_worker_decode_s", 0.0) / big["n"] * m
    nb = _late_bytes(big, "network_json_bytes") * n
    net = (nb / BANDWIDTH + LAN_RTT) if machines > 1 else 0.0
    rt = r.get("ray_round_trip_s", 0.0)
    ev_t = a + b * m
    return {"p": p, "m": m, "serial": serial + enc, "eval": ev_t + dec, "net": net + rt,
            "total": serial + enc + ev_t + dec + net + rt}


def _late_bytes(row: dict, key: str) -> float:
    d = row[key]
    return float(d[max(d, key=int)])


def report(m: dict) -> str:
    sec = m["seconds"]
    L = []
    L.append("# Scaling: seconds per generation, and how a population spreads over machines\n")
    L.append("Regenerate with `python benchmarks/bench_scaling.py` (rewrites this file; about half an hour "
             "on the 2-core machine). Everything under *Measured* comes from one run of that command on this "
             "project's machine; everything under *On paper* is computed from those figures plus the "
             "assumptions stated there, and is not measured.\n")
    mc = m["machine"]
    loads = [row[k] for r in m["rigs"].values() for row in r["rows"] for k in ("load_before", "load_after")
             if k in row]
    busy = max(loads) > mc["cpus"] + 0.5
    L.append(f"Machine: {mc['cpus']} CPUs ({mc['cpu']}), Python {mc['python']}, MuJoCo {mc['mujoco']}. It is "
             f"shared: the 1-minute load average during the run was {min(loads):.1f}–{max(loads):.1f} on "
             f"{mc['cpus']} CPUs ({'so other jobs held part of the machine' if busy else 'mostly the benchmark itself'}"
             f"). Each timing is the median of "
             f"{m['repeats']} runs, the variants of a row interleaved so that the noise hits them alike; "
             f"compare figures within a row."
             + ("" if not m.get("remeasured") else
                " Re-measured later in a separate run of the same command (another job had taken the second "
                "core during the first): " + ", ".join(f"{x['rig']} at {x['n']} ({x['when']})"
                                                      for x in m["remeasured"]) + ".")
             + "\n")
    if os.path.exists(os.path.join(ROOT, "docs", "scaling_serial.md")):
        L.append("Later re-measurements of the serial part alone (`--serial-only`), with what changed in the code "
                 "each time: [scaling_serial.md](scaling_serial.md).\n")
    L.append("## What a generation is here\n")
    L.append(f"The standing task (random pushes at the pelvis) with the posing module frozen underneath, "
             f"**one {sec:g} s episode per genome** (short, so that populations of 1000 fit this machine; "
             f"training's episodes are longer and evaluation time grows in proportion, the serial part does "
             f"not), on the generation-0 genomes of a real training run (with the trainer's seed connections: "
             f"a few hundred connections each). Evaluation is `local_fitness`: lock-stepped "
             f"`mujoco.batch.Batch`, one numpy pass of all networks per control step, early termination as "
             f"in training (*lived* is the mean fraction of the episode the first 100 genomes survived). "
             f"*Serial* is the rest of a generation in `Trainer.run` — reproduction, speciation, bookkeeping — "
             f"measured over 6 generations with a zero-cost evaluator (median of generations 1–5). *Ray* is "
             f"the same genomes through `RayEvaluator` on a private cluster on 127.0.0.1 with one "
             f"single-threaded actor per CPU and one chunk per actor; *Ray overhead* is Ray minus local on 2 "
             f"threads, same genomes, same run (median of the per-repeat differences). Every Ray result was "
             f"checked equal to the local one, bit for bit.\n")
    L.append("## Measured\n")
    for rig, r in m["rigs"].items():
        L.append(f"### {rig}: {r['bodies']} bodies, {r['dofs']} actuated DoFs, "
                 f"{r['inputs']} inputs × {r['outputs']} outputs\n")
        has_ray = "ray_s" in r["rows"][0]
        hdr = ("| population | lived | eval, 1 thread (s) | per genome (ms) | eval, 2 threads (s) | 1 → 2 threads | "
               "serial (s) |")
        sep = "| ---: | ---: | ---: | ---: | ---: | ---: | ---: |"
        if has_ray:
            hdr += " Ray, 2 actors (s) | Ray overhead (s) |"
            sep += " ---: | ---: |"
        hdr += " generation, 2 threads (s) | serial share |"
        sep += " ---: | ---: |"
        L += [hdr, sep]
        for row in r["rows"]:
            gen = row["local_t2_s"] + row["serial_s"]
            line = (f"| {row['n']} | {row['full_episode_fraction']:.2f} | {_f(row['local_t1_s'])} | "
                    f"{row['local_t1_s'] / row['n'] * 1e3:.1f} | {_f(row['local_t2_s'])} | "
                    f"{row['local_t1_s'] / row['local_t2_s']:.2f}× | {_f(row['serial_s'], 3)} |")
            if has_ray:
                line += f" {_f(row['ray_s'])} | {_f(row['ray_overhead_s'], 3)} |"
            line += f" {_f(gen)} | {row['serial_s'] / gen * 100:.1f} % |"
            L.append(line)
        L.append("")
        rows = sorted(r["rows"], key=lambda row: row["n"])
        big = rows[-1]
        ratio = statistics.median(row["local_t1_s"] / row["local_t2_s"] for row in rows)
        if ratio < 1.3:
            L.append(f"- 1 → 2 threads gained only {ratio:.2f}× (median): the second core was mostly taken by "
                     f"other jobs (load average above); this column does not show what two free cores give. "
                     f"On free cores MuJoCo steps about twice as fast on 2 threads (README, bench-raw: "
                     f"`mujoco.rollout` 18.9k → 36.9k steps/s); the numpy network pass and the bookkeeping "
                     f"run on one thread whatever the thread count.")
        a, b = fit_line([row["n"] for row in rows], [row["local_t1_s"] for row in rows])
        L.append(f"- Evaluation on one thread fits {a:.3f} s + {b * 1e3:.2f} ms × population: a fixed cost per "
                 f"generation (per control step, whatever the batch) plus {b / sec * 1e3:.2f} ms per genome per "
                 f"simulated second.")
        L.append(f"- Serial work grows with the population: {big['serial_s'] / big['n'] * 1e3:.2f} ms per genome "
                 f"at {big['n']}"
                 + (f", of which reproduction {big['reproduce_s']:.2f} s and speciation {big['speciate_s']:.2f} s "
                    f"(out of {big['serial_s']:.2f} s)" if "reproduce_s" in big else "") + ".")
        gj, nj = big["genome_json_bytes"], big["network_json_bytes"]
        L.append(f"- A genome as JSON: {gj['0']} bytes as a `genome_to_dict` dict, {nj['0']} bytes in the network "
                 f"form the Ray backend sends (hidden nodes and enabled connections only), at generation 0; "
                 f"{gj[max(gj, key=int)]} and {nj[max(nj, key=int)]} bytes after {max(int(k) for k in gj)} "
                 f"generations (means).")
        if has_ray:
            L.append(f"- Ray: {r['ray_workers']} actors, cluster started in {r['ray_start_s']:.1f} s (once per run). "
                     f"One round trip (one genome, a 0.02 s episode) costs {r['ray_round_trip_s'] * 1e3:.1f} ms more "
                     f"than local. At population {big['n']}: {big['ray_bytes_out'] / 1e6:.2f} MB of genomes out in "
                     f"{big['ray_chunks']} chunks, 8 bytes per genome back; the driver spends "
                     f"{big['ray_serialize_s'] * 1e3:.0f} ms encoding them (serial), the actors "
                     f"{big['ray_worker_decode_s'] * 1e3:.0f} ms in all decoding them (in parallel). Frozen modules "
                     f"({', '.join(str(x) for x in r['module_json_bytes'])} bytes) go once to each actor.")
            if "ray_small_chunks_s" in big:
                L.append(f"- Chunking at population {big['n']}: one chunk per actor {_f(big['ray_s'])} s; "
                         f"4 chunks per actor ({big['ray_small_chunks_chunks']} chunks) {_f(big['ray_small_chunks_s'])} s "
                         f"(overhead {_f(big['ray_small_chunks_overhead_s'], 3)} s against "
                         f"{_f(big['ray_overhead_s'], 3)} s). Full genome dicts on the wire "
                         f"(`wire=\"genome\"`): {big['ray_genome_wire_bytes_out'] / 1e6:.1f} MB, "
                         f"{big['ray_genome_wire_serialize_s'] * 1e3:.0f} ms to encode, "
                         f"{big['ray_genome_wire_worker_decode_s'] * 1e3:.0f} ms to decode and validate, "
                         f"{_f(big['ray_genome_wire_s'])} s in all.")
        L.append("")

    # ---------------------------------------------------------------- on paper
    r = m["rigs"].get("humanoid16") or next(iter(m["rigs"].values()))
    rows = sorted(r["rows"], key=lambda row: row["n"])
    big = rows[-1]
    n = big["n"]
    L.append(f"## On paper: {n} genomes over N machines\n")
    e1 = big["local_t1_s"]
    s = big["serial_s"]
    enc = big.get("ray_serialize_s", 0.0)
    serial = s + enc
    f = serial / (serial + e1)
    L.append(f"From the humanoid16 figures at population {n} ({sec:g} s episodes): evaluation on one core "
             f"E = {_f(e1)} s; serial work S = {_f(s, 3)} s (reproduction and bookkeeping) + {_f(enc, 3)} s "
             f"(encoding the genomes for Ray) = {_f(serial, 3)} s. The serial fraction on one core is "
             f"S / (S + E) = {f * 100:.1f} %, so by Amdahl's law no number of cores makes a generation more than "
             f"(S + E) / S = **{1 / f:.0f}×** faster than one core.\n")
    L.append(f"Model, per generation: S + network + the slowest actor's chunk, where a chunk of m genomes costs the "
             f"measured fit (fixed + per-genome, one thread) plus its decoding. Assumed, not measured: machines "
             f"like this one (2 cores, one single-threaded actor per core), 1 Gbit/s Ethernet "
             f"({BANDWIDTH / 1e6:.0f} MB/s of payload, the driver's upload serialised on its link), "
             f"{LAN_RTT * 1e3:.1f} ms LAN round trip on top of Ray's measured loopback round trip, chunks of equal "
             f"cost (equal episode lengths), the driver on its own core. Genome sizes after "
             f"{max(int(k) for k in big['network_json_bytes'])} generations.\n")
    L.append("| machines | actors | genomes per actor | serial (s) | evaluation (s) | network (s) | generation (s) | "
             "speed-up vs 1 core | efficiency |")
    L.append("| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    one_core = serial + e1
    for N in (1, 2, 4, 8, 16, 32, 64, 128, 256, 500):
        x = model(r, n, N)
        sp = one_core / x["total"]
        eff = sp / x["p"]
        L.append(f"| {N} | {x['p']} | {x['m']} | {_f(x['serial'], 3)} | {_f(x['eval'], 3)} | {_f(x['net'], 3)} | "
                 f"{_f(x['total'], 3)} | {sp:.1f}× | {eff * 100:.0f} % |")
    L.append("")
    half = next((N for N in (1, 2, 4, 8, 16, 32, 64, 128, 256, 500)
                 if one_core / model(r, n, N)["total"] / model(r, n, N)["p"] < 0.5), None)
    lim = model(r, n, 10 ** 6)
    a, b = fit_line([row["n"] for row in rows], [row["local_t1_s"] for row in rows])
    L.append("What dominates, and where it stops:\n")
    L.append(f"- On one machine, evaluation: {e1 / one_core * 100:.0f} % of a generation on one core; the serial "
             f"part is {s / (s + big['local_t2_s']) * 100:.0f} % of a local generation on 2 threads.")
    L.append(f"- Spread over machines, the serial part stays while evaluation shrinks; they are equal at "
             f"about E / S = {e1 / serial:.0f} cores. Efficiency falls below 50 % at "
             + (f"{half} machine(s) of 2 cores" if half else "more than 500 machines")
             + f". With one genome per actor a generation still costs {_f(lim['total'], 3)} s "
               f"(serial {_f(lim['serial'], 3)} s, the fixed per-generation evaluation cost {a:.3f} s, network "
               f"{_f(lim['net'], 3)} s): the ceiling is {one_core / lim['total']:.0f}× one core.")
    L.append(f"- The fixed per-control-step cost of a lock-stepped batch ({a:.3f} s per generation here) is why "
             f"small chunks are inefficient: at m genomes per actor a chunk costs {a:.3f} + {b * 1e3:.2f} ms × m, "
             f"so below m ≈ {a / b:.0f} genomes per actor the fixed part dominates.")
    T = m.get("default_seconds", {}).get("standing", 6.0)
    k = T / sec
    L.append(f"- Episode length: evaluation grows with it and the serial part does not. With {sec:g} s episodes "
             f"the useful cluster is small; with the default standing task's {T:g} s episodes E is ≈ {k:.0f}× "
             f"larger (if the genomes live as long), the serial fraction ≈ "
             f"{serial / (serial + e1 * k) * 100:.1f} % (ceiling ≈ {(serial + e1 * k) / serial:.0f}× one core), "
             f"and E / S ≈ {e1 * k / serial:.0f} cores are worth having.")
    nb = _late_bytes(big, "network_json_bytes") * n
    L.append(f"- Network: {nb / 1e6:.1f} MB of genomes per generation in the network form "
             f"({_late_bytes(big, 'genome_json_bytes') * n / 1e6:.1f} MB as full genome dicts), "
             f"{nb / BANDWIDTH * 1e3:.0f} ms at 1 Gbit/s — small next to the serial part; results are 8 bytes per "
             f"genome. Genomes grow as evolution adds structure, and this grows with them.")
    if "ray_overhead_s" in big:
        ohs = [row["ray_overhead_s"] for rr in m["rigs"].values() for row in rr["rows"]]
        L.append(f"- Ray on one machine, measured: {_f(big['ray_overhead_s'], 3)} s per generation over local at "
                 f"{n} genomes ({big['ray_overhead_s'] / big['local_t2_s'] * 100:+.1f} % of the local evaluation on "
                 f"the same 2 cores; {min(ohs):+.3f} to {max(ohs):+.3f} s over every row, both rigs). Its known "
                 f"costs are {big['ray_serialize_s'] * 1e3:.0f} ms encoding on the driver and "
                 f"{big['ray_worker_decode_s'] / max(1, r['ray_workers']) * 1e3:.0f} ms decoding per actor; they are "
                 f"won back, probably, because two actors also run the numpy network pass in parallel, which the "
                 f"local evaluator runs on one thread. So on one machine the backends cost the same, and Ray pays "
                 f"off only with more cores than one machine has.")
    L.append("")
    L.append("## Raw figures\n")
    L.append("```json")
    L.append(json.dumps(m, indent=1))
    L.append("```\n")
    return "\n".join(L)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=2.0, help="simulated seconds per episode")
    ap.add_argument("--populations", default="50,100,200,500,1000")
    ap.add_argument("--out", default=os.path.join(ROOT, "docs", "scaling.md"))
    ap.add_argument("--json", help="also write the raw figures here")
    ap.add_argument("--from-json", help="only rewrite the report from raw figures saved with --json")
    ap.add_argument("--no-ray", action="store_true")
    ap.add_argument("--serial-only", action="store_true",
                    help="only the serial part (wall and CPU ms per genome) at --populations; print JSON, write nothing")
    ap.add_argument("--rigs", help="only these rigs (comma-separated)")
    ap.add_argument("--merge-into", metavar="JSON", help="re-measure rows (--rigs, --populations) and replace them "
                                                       "in these raw figures; the report lists them")
    a = ap.parse_args(argv)
    if a.serial_only:
        for rig in (a.rigs.split(",") if a.rigs else ["humanoid16"]):
            spec = RigSpec.load(RIGS[rig])
            for n in (int(p) for p in a.populations.split(",")):
                load0 = os.getloadavg()[0]
                r = serial_part(spec, n, 0.2)
                print(json.dumps({"rig": rig, "n": n, "serial_ms_per_genome": round(r["serial_s"] / n * 1e3, 3),
                                  "serial_cpu_ms_per_genome": round(r["serial_cpu_s"] / n * 1e3, 3),
                                  "reproduce_ms_per_genome": round(r["reproduce_s"] / n * 1e3, 3),
                                  "speciate_ms_per_genome": round(r["speciate_s"] / n * 1e3, 3),
                                  "load_average": [round(load0, 2), round(os.getloadavg()[0], 2)]}), flush=True)
        return 0
    if a.from_json:
        with open(a.from_json) as fh:
            m = json.load(fh)
    else:
        m = measure(a)
        if a.merge_into:
            with open(a.merge_into) as fh:
                base = json.load(fh)
            when = time.strftime("%Y-%m-%d %H:%M")
            for rig, r in m["rigs"].items():
                rows = {row["n"]: row for row in base["rigs"][rig]["rows"]}
                for row in r["rows"]:
                    rows[row["n"]] = row
                    base.setdefault("remeasured", []).append({"rig": rig, "n": row["n"], "when": when})
                base["rigs"][rig]["rows"] = [rows[n] for n in sorted(rows)]
            m = base
        if a.json:
            atomic_write_text(a.json, json.dumps(m, indent=1))
    os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
    atomic_write_text(a.out, report(m))
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
