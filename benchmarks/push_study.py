"""Harder pushes: which standing-training settings make the character take a 150 N x 0.2 s push (docs/push_study.json).

    .venv/bin/python benchmarks/push_study.py [--variants control,wide,curriculum,episodes3]
        [--population 40] [--generations 20] [--seeds 1] [--trials 50] [--json docs/push_study.json]
        [--from-json docs/push_study.json]

Each variant trains a standing module on top of the shipped controller's posing
module (frozen, the same for all), with its own settings (the default
TrainSettings are not changed), then measures posing + standing on seeds no
training used (every variant runs its whole budget, no stop at the default target): survival over 10 s under 150 N x 0.2 s pushes every 2 s and
under the default pushes (50-150 N x 0.1-0.2 s), ``--trials`` each, and PD
alone for reference. Variants:

- control: the default standing task;
- wide: training pushes 50-250 N (instead of 50-150 N);
- curriculum: the training pushes' upper force rises linearly from 150 N at the first
  generation to 300 N at the last (the lower one stays 50 N);
- episodes3: 3 episodes per individual per generation (3x the evaluations);
- wide_episodes3: both.

``--from-json`` only rewrites the markdown kept in the JSON (paper_study.py folds it into docs/paper.md).
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import replace

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
sys.path.insert(0, ROOT)

import numpy as np  # noqa: E402

from blender_hierneat.sim.bench.robustness import PD_ALONE, push_survival  # noqa: E402
from blender_hierneat.sim.bench.study_files import load_raw, write_raw  # noqa: E402
from blender_hierneat.sim.control.controller import Controller  # noqa: E402
from blender_hierneat.sim.physics.tasks import PushSettings, default_task  # noqa: E402
from blender_hierneat.sim.rig.files import default_controller  # noqa: E402
from blender_hierneat.sim.training.events import EventLog  # noqa: E402
from blender_hierneat.sim.training.trainer import Trainer, TrainSettings  # noqa: E402

HARD = (150.0, 0.2)
EVAL_SEED = 600000


def variant_settings(name: str, base: TrainSettings) -> tuple[TrainSettings, bool]:
    """(settings, curriculum?) of a variant."""
    d = base.to_dict()
    standing = default_task("standing").to_dict()
    curriculum = False
    if name in ("wide", "wide_episodes3"):
        standing["pushes"] = {**standing["pushes"], "force_max": 250.0}
    if name in ("episodes3", "wide_episodes3"):
        d["episodes"] = 3
    if name == "curriculum":
        curriculum = True
    elif name not in ("control", "wide", "episodes3", "wide_episodes3"):
        raise ValueError(f"unknown variant {name!r}")
    d["tasks"] = {**d.get("tasks", {}), "standing": standing}
    return TrainSettings.from_dict(d), curriculum


class CurriculumTrainer(Trainer):
    """Standing pushes whose upper force rises from the task's force_max to ``top`` over the generations."""

    top = 300.0

    def _fitness_function(self, stage, task):
        generations = dict(self.settings.stages())[stage]

        def fitness(items, config):
            g = self.evolution.generation
            p = task.pushes
            frac = g / max(generations - 1, 1)
            hard = replace(task, pushes=replace(p, force_max=p.force_max + frac * (self.top - p.force_max)))
            return Trainer._fitness_function(self, stage, hard)(items, config)
        return fitness


def train_variant(name: str, seed: int, a, shipped: Controller, out_dir: str) -> dict:
    base = TrainSettings(modules=["posing", "standing"], seed=seed, population=a.population,
                         generations={"posing": 1, "standing": a.generations},
                         stop_at_targets=False)   # the whole budget: the default-push target is not the point here
    settings, curriculum = variant_settings(name, base)
    cls = CurriculumTrainer if curriculum else Trainer
    log = EventLog(os.path.join(out_dir, f"events_{name}_seed{seed}.jsonl"), progress=False)
    t = cls(shipped.spec, settings, workers=a.workers, events=log)
    t.frozen = [shipped.modules[0]]       # the shipped posing module
    t.stage_index = 1
    t0, c0 = time.monotonic(), time.process_time()
    ctl = t.run()
    log.close()
    wall, cpu = time.monotonic() - t0, time.process_time() - c0
    ctl.save(os.path.join(out_dir, f"controller_{name}_seed{seed}.json"))
    return {"variant": name, "seed": seed, "wall_s": round(wall, 1), "cpu_s": round(cpu, 1),
            "loadavg": round(os.getloadavg()[0], 2), "settings": settings.to_dict(), "controller": ctl}


def measure(ctl: Controller, trials: int, workers: int, variants=(None,)) -> dict:
    """Survival under the hard push and under the default pushes (random 50-150 N x 0.1-0.2 s)."""
    hard = push_survival(ctl, forces=[HARD[0]], durations=[HARD[1]], variants=variants, trials=trials,
                         seed=EVAL_SEED, workers=workers)
    from blender_hierneat.sim.control.playback import ZeroNet, controller_network
    from blender_hierneat.sim.physics.episodes import EpisodeRunner
    from blender_hierneat.sim.physics.tasks import make_schedule

    runner = EpisodeRunner(ctl.compiled_model(), ctl.layout, nthread=workers)
    standing = replace(default_task("standing"), pushes=PushSettings())
    scheds = [make_schedule(standing, ctl.sim.control_hz, EVAL_SEED + 5000 + i, seconds=10.0) for i in range(trials)]
    default = {}
    for v in variants:
        net = ZeroNet(ctl.layout.n_outputs) if v == PD_ALONE else controller_network(ctl, v, copies=trials)
        res = runner.run(net, trials, standing, scheds)
        default[PD_ALONE if v == PD_ALONE else ("+".join(v) if v else "all modules")] = \
            round(float(np.mean(res.failure == 0)), 4)
    return {"hard": {r["variant"]: r["survival"] for r in hard}, "default": default}


def markdown(raw: dict) -> list:
    L = ["## Harder pushes: what was tried", "",
         f"Standing modules trained on top of the shipped posing module with other settings (population "
         f"{raw['population']}, {raw['generations']} generations, seeds {raw['seeds']}; the shipped standing module "
         "had population 100 and 50 generations), measured with posing + standing on "
         f"{raw['trials']} unseen trials per condition (10 s, a push every 2 s). Targets: 150 N × 0.2 s ≥ 50 % "
         "with the default pushes ≥ 90 %.", "",
         "    " + raw["command"], "",
         "| variant | seed | 150 N × 0.2 s | default pushes | wall s | CPU s |", "|---|---|---|---|---|---|"]
    s = raw["shipped"]
    L.append(f"| shipped posing + standing (reference) | 1 | {100 * s['hard']['posing+standing']:.0f} % | "
             f"{100 * s['default']['posing+standing']:.0f} % | – | – |")
    L.append(f"| PD alone (reference) | – | {100 * s['hard'][PD_ALONE]:.0f} % | {100 * s['default'][PD_ALONE]:.0f} % "
             "| – | – |")
    for r in raw["runs"]:
        L.append(f"| {r['variant']} | {r['seed']} | {100 * r['hard']:.0f} % | {100 * r['default']:.0f} % | "
                 f"{r['wall_s']:.0f} | {r['cpu_s']:.0f} |")
    met = [r for r in raw["runs"] if r["hard"] >= 0.5 and r["default"] >= 0.9]
    L += ["", ("Met the push target: " + ", ".join(f"{r['variant']} (seed {r['seed']})" for r in met)) if met
          else "No variant met the push target (150 N × 0.2 s ≥ 50 % with default pushes ≥ 90 %) at this budget.", ""]
    return L


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variants", default="control,wide,curriculum,episodes3")
    ap.add_argument("--population", type=int, default=40)
    ap.add_argument("--generations", type=int, default=20)
    ap.add_argument("--seeds", default="1")
    ap.add_argument("--trials", type=int, default=50)
    ap.add_argument("--workers", type=int, default=0)
    ap.add_argument("--runs-dir", default=os.path.join(ROOT, "out", "push_study"))
    ap.add_argument("--json", default=os.path.join(ROOT, "docs", "push_study.json"))
    ap.add_argument("--from-json")
    a = ap.parse_args(argv)
    if a.from_json:
        raw = load_raw(a.from_json)
    else:
        os.makedirs(a.runs_dir, exist_ok=True)
        shipped = Controller.load(default_controller())
        raw = {"command": "nice -n 10 .venv/bin/python benchmarks/push_study.py " + " ".join(argv or sys.argv[1:]),
               "population": a.population, "generations": a.generations, "seeds": a.seeds, "trials": a.trials,
               "shipped": measure(shipped, a.trials, a.workers, variants=(["posing", "standing"], PD_ALONE)),
               "runs": []}
        for seed in [int(s) for s in a.seeds.split(",")]:
            for name in a.variants.split(","):
                r = train_variant(name, seed, a, shipped, a.runs_dir)
                m = measure(r.pop("controller"), a.trials, a.workers)
                r.update(hard=m["hard"]["all modules"], default=m["default"]["all modules"])
                raw["runs"].append(r)
                print(f"{name} seed {seed}: 150 N x 0.2 s {100 * r['hard']:.0f} %, default {100 * r['default']:.0f} %,"
                      f" {r['wall_s']:.0f} s wall, {r['cpu_s']:.0f} s cpu", file=sys.stderr, flush=True)
                write_raw(a.json, raw, markdown, echo=False)     # after every run: a cut study keeps its runs
    write_raw(a.json, raw, markdown)
    return 0


if __name__ == "__main__":
    sys.exit(main())
