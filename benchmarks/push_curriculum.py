"""Does a push curriculum shorten the time to the behaviour targets? (issue 11, docs/training.md)

    .venv/bin/python benchmarks/push_curriculum.py [--variants ramp5,ramp10] [--seeds 1,2,3]
        [--workers 1] [--json out.json]

Each variant trains the default hierarchy (default settings: every module stops at its target, its
budget a cap) like ``bench-train``, except that standing's *training* pushes follow a curriculum.
Its target checks (and reaching's) still use the default pushes (50-150 N x 0.1-0.2 s), so a
variant only wins if it gets there in fewer simulated seconds. Variants:

- control: the default (no curriculum); the same seed gives the same bytes, so its simulated
  seconds are those of any bench-train of the same code;
- rampN: the pushes' upper force rises linearly from the lower one (50 N: every push 50 N) at
  generation 0 to the default 150 N at generation N, and stays there.

Prints one line per seed and variant (simulated seconds and generations per module, wall time
with the load average) and the medians; ``--json`` writes every figure.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
from dataclasses import replace

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
sys.path.insert(0, ROOT)

from blender_hierneat.sim.bench.training import train_one  # noqa: E402
from blender_hierneat.sim.rig.files import find_rig  # noqa: E402
from blender_hierneat.sim.rig.spec import RigSpec  # noqa: E402
from blender_hierneat.sim.training.trainer import Trainer  # noqa: E402
from blender_hierneat.sim.util.jsonio import atomic_write_text, dumps_strict  # noqa: E402


def ramp_trainer(generations: int) -> type:
    """A Trainer whose standing stage trains under pushes ramped over ``generations`` (see the module doc)."""

    class RampTrainer(Trainer):
        def _fitness_function(self, stage, task):
            if stage != "standing" or task.pushes is None:
                return super()._fitness_function(stage, task)

            def fitness(items, config):
                p = task.pushes
                frac = min(1.0, self.evolution.generation / generations)
                eased = replace(task, pushes=replace(p, force_max=p.force_min + frac * (p.force_max - p.force_min)))
                return Trainer._fitness_function(self, stage, eased)(items, config)
            return fitness

    RampTrainer.__name__ = f"Ramp{generations}Trainer"
    return RampTrainer


def trainer_for(variant: str) -> type:
    if variant == "control":
        return Trainer
    if variant.startswith("ramp") and variant[4:].isdigit() and int(variant[4:]) > 0:
        return ramp_trainer(int(variant[4:]))
    raise SystemExit(f"unknown variant {variant!r} (control or rampN, N >= 1)")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--variants", default="ramp5,ramp10")
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    spec = RigSpec.load(find_rig())
    variants = a.variants.split(",")
    types = {v: trainer_for(v) for v in variants}
    runs = []
    for v in variants:
        for seed in (int(s) for s in a.seeds.split(",")):
            r = train_one(spec, seed, workers=a.workers, trainer_type=types[v])
            r["variant"] = v
            runs.append(r)
            mods = "; ".join(f"{m['module']} {'met' if m['target_met'] else 'MISSED'} gen {m['generations']} "
                             f"{m['simulated_s']:.0f} s" for m in r["modules"])
            print(f"{v} seed {seed}: {r['simulated_s']:.0f} s simulated, {r['wall_s']:.0f} s wall "
                  f"(load {r['load_average'][0]}-{r['load_average'][1]}), "
                  f"{'all targets met' if r['targets_met'] else 'A TARGET MISSED'}: {mods}", flush=True)
    for v in variants:
        mine = [r for r in runs if r["variant"] == v]
        print(f"{v}: median {statistics.median(r['simulated_s'] for r in mine):.0f} s simulated, "
              f"{sum(r['targets_met'] for r in mine)}/{len(mine)} seeds met every target", flush=True)
    if a.json:
        command = " ".join(["benchmarks/push_curriculum.py"] + (argv or sys.argv[1:]))
        atomic_write_text(a.json, dumps_strict({"command": command, "runs": runs}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
