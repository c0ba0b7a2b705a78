"""``python -m blender_hierneat.sim bench-train``: time to the behaviour targets, per seed.

Trains the default hierarchy (default settings: each module stops at its target,
its budget a cap) for each seed and reports, per module, the wall time and the
simulated seconds until it met its target (or reached its cap), and, next to the
wall time, what MuJoCo's raw open-loop ``mujoco.rollout`` needs for the same
number of physics steps on the same threads, measured in the same run right
after each seed (``over_raw_rollout`` = training wall time / that raw time).
"""

from __future__ import annotations

import os
import statistics
import time
from typing import Optional, Sequence

import numpy as np

from ..rig.spec import RigSpec
from ..training.events import EventLog
from ..training.trainer import Trainer, TrainSettings


class _ModuleClock(EventLog):
    """Records, at each module_done, the wall time and the trainer's physics steps so far."""

    def __init__(self, path: Optional[str] = None):
        super().__init__(path, progress=False)
        self.trainer: Optional[Trainer] = None
        self.modules: list[dict] = []
        self._since = (time.monotonic(), 0)

    def emit(self, type_: str, **fields) -> dict:
        ev = super().emit(type_, **fields)
        if type_ == "module_done":
            now, steps = time.monotonic(), self.trainer.runner.physics_steps
            t0, s0 = self._since
            self.modules.append({"module": fields["module"], "target_met": bool(fields.get("target_met")),
                                 "generations": fields.get("generations_run"), "wall_s": round(now - t0, 2),
                                 "physics_steps": steps - s0})
            self._since = (now, steps)
        return ev


def raw_rollout_rate(trainer: Trainer, nbatch: int = 64, seconds: float = 4.0) -> float:
    """Physics steps per wall second of open-loop ``mujoco.rollout`` from the home pose (PD targets
    at rest: the character stands, as training's individuals mostly do) on the trainer's threads."""
    import mujoco
    import mujoco.rollout

    m = trainer.cm.model
    nthread = trainer.runner.nthread or os.cpu_count() or 1
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    kind = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state = np.empty(mujoco.mj_stateSize(m, kind))
    mujoco.mj_getState(m, d, state, kind)
    nstep = int(round(seconds / m.opt.timestep))
    init = np.repeat(state[None], nbatch, axis=0)
    ctrl = np.zeros((nbatch, nstep, m.nu))
    datas = [mujoco.MjData(m) for _ in range(nthread)]
    t0 = time.perf_counter()
    mujoco.rollout.rollout(m, datas, init, ctrl)
    return nbatch * nstep / (time.perf_counter() - t0)


def train_one(spec: RigSpec, seed: int, *, workers: int = 0, settings: Optional[TrainSettings] = None,
              events_path: Optional[str] = None, controller_path: Optional[str] = None,
              trainer_type: type = Trainer) -> dict:
    """Train the default hierarchy with ``seed``; per-module wall time, simulated seconds, targets.
    ``trainer_type``: a Trainer subclass (a benchmark's variant of training, e.g. a push curriculum)."""
    s = TrainSettings.from_dict({**(settings or TrainSettings()).to_dict(), "seed": seed})
    clock = _ModuleClock(events_path)
    trainer = trainer_type(spec, s, workers=workers, events=clock)
    clock.trainer = trainer
    load0 = os.getloadavg()[0]
    t0 = time.monotonic()
    c0 = time.process_time()
    try:
        ctl = trainer.run()
        wall = time.monotonic() - t0
        cpu = time.process_time() - c0
        if controller_path:
            ctl.save(controller_path)
            clock.emit("done", controller=controller_path, modules=ctl.module_names())
    finally:
        clock.close()
    rate = raw_rollout_rate(trainer)
    dt = trainer.cm.model.opt.timestep
    steps = trainer.runner.physics_steps
    modules = [{**m, "simulated_s": round(m["physics_steps"] * dt, 1),
                "raw_rollout_s": round(m["physics_steps"] / rate, 2)} for m in clock.modules]
    return {"seed": seed, "wall_s": round(wall, 2), "cpu_s": round(cpu, 1), "simulated_s": round(steps * dt, 1),
            "raw_rollout_s": round(steps / rate, 2), "over_raw_rollout": round(wall / (steps / rate), 3),
            "targets_met": all(m["target_met"] for m in modules), "modules": modules,
            "load_average": [round(load0, 2), round(os.getloadavg()[0], 2)]}


def run_bench_train(spec: RigSpec, seeds: Sequence[int], *, workers: int = 0, out=None,
                    settings: Optional[TrainSettings] = None, out_dir: Optional[str] = None) -> dict:
    """Train for each seed; print a line per seed (to ``out``); return the summary. With ``out_dir``,
    each seed's events and controller are written there (events_seed1.jsonl, controller_seed1.json)."""
    runs = []
    for seed in seeds:
        ev = os.path.join(out_dir, f"events_seed{seed}.jsonl") if out_dir else None
        ctl = os.path.join(out_dir, f"controller_seed{seed}.json") if out_dir else None
        if ev and os.path.exists(ev):
            os.unlink(ev)
        r = train_one(spec, seed, workers=workers, settings=settings, events_path=ev, controller_path=ctl)
        runs.append(r)
        if out is not None:
            mods = "; ".join(f"{m['module']} {'met' if m['target_met'] else 'MISSED'} after {m['generations']} gen, "
                             f"{m['wall_s']:.0f} s wall, {m['simulated_s']:.0f} s simulated "
                             f"(raw rollout {m['raw_rollout_s']:.0f} s)" for m in r["modules"])
            print(f"seed {seed}: {r['wall_s']:.0f} s to {'all targets' if r['targets_met'] else 'the caps'} "
                  f"({r['simulated_s']:.0f} s simulated; raw rollout of the same steps {r['raw_rollout_s']:.0f} s, "
                  f"x{r['over_raw_rollout']:.2f}; CPU {r['cpu_s']:.0f} s; load {r['load_average'][0]}-"
                  f"{r['load_average'][1]}): {mods}",
                  file=out, flush=True)
    med = lambda xs: round(statistics.median(xs), 2)  # noqa: E731
    names = [m["module"] for m in runs[0]["modules"]]
    per_module = {n: {"wall_s": med([next(m["wall_s"] for m in r["modules"] if m["module"] == n) for r in runs]),
                      "simulated_s": med([next(m["simulated_s"] for m in r["modules"] if m["module"] == n)
                                          for r in runs])} for n in names}
    return {"seeds": list(seeds), "seconds_to_targets": med([r["wall_s"] for r in runs]),
            "cpu_seconds": med([r["cpu_s"] for r in runs]),
            "simulated_seconds": med([r["simulated_s"] for r in runs]),
            "raw_rollout_s": med([r["raw_rollout_s"] for r in runs]),
            "targets_met": sum(r["targets_met"] for r in runs), "runs": len(runs),
            "over_raw_rollout": med([r["over_raw_rollout"] for r in runs]),
            "per_module_median": per_module, "per_seed": runs}
