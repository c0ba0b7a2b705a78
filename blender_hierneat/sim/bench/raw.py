"""MuJoCo's raw throughput on a rig's model: the physical limit later figures are measured against.

First the figure training runs at: the character standing (PD targets at the
rest pose, all 12-16 sole contacts active), ``mj_step`` on one thread, in short
blocks interleaved with nothing else; the rate is steps per second of this
thread's CPU time (``time.thread_time``), the 10th-percentile-fastest block
(``standing_steps_per_cpu_s``) and the median, so that other processes on a
shared machine slow it far less than they slow wall time (wall time is given
too, with the load average).

Then three measurements of the same work (``nbatch`` rollouts of ``seconds``
from the home pose under fixed random targets, under which the character
falls): a Python loop of ``mj_step`` on one MjData (1 thread),
``mujoco.rollout`` open-loop on 1 and on all threads, and
``mujoco.batch.Batch`` stepping all rollouts in lock-step on all threads.
"""

from __future__ import annotations

import os
import time
from dataclasses import replace
from typing import Optional

import numpy as np

from ..physics.mjcf import LEGACY_SIM_SETTINGS, SimSettings, compile_model
from ..rig.spec import RigSpec


def initial_state(model) -> np.ndarray:
    """The full physics state of ``model`` at its home keyframe (what ``mujoco.rollout`` starts from)."""
    import mujoco

    d = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, d, 0)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state = np.empty(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, d, state, spec)
    return state


def standing_rates(models: dict, *, blocks: int = 48, steps: int = 250, settle: int = 200) -> dict:
    """For each named model, one thread stepping the standing character (ctrl 0: PD holds the rest
    pose), the models' blocks interleaved: steps per CPU second of this thread (10th-percentile-fastest
    block and median) and per wall second (median), with its contacts and constraint rows."""
    import mujoco

    datas = {k: mujoco.MjData(m) for k, m in models.items()}
    cpu = {k: [] for k in models}
    wall = {k: [] for k in models}
    for b in range(blocks):
        for k, m in models.items():
            d = datas[k]
            if b % 8 == 0:
                mujoco.mj_resetDataKeyframe(m, d, 0)
                for _ in range(settle):
                    mujoco.mj_step(m, d)
            t0, w0 = time.thread_time(), time.perf_counter()
            for _ in range(steps):
                mujoco.mj_step(m, d)
            cpu[k].append((time.thread_time() - t0) / steps)
            wall[k].append((time.perf_counter() - w0) / steps)
    out = {}
    for k in models:
        c = sorted(cpu[k])
        out[k] = {"standing_steps_per_cpu_s": round(1.0 / c[len(c) // 10]),
                  "standing_steps_per_cpu_s_median": round(1.0 / float(np.median(c))),
                  "standing_steps_per_wall_s_median": round(1.0 / float(np.median(wall[k]))),
                  "standing_contacts": int(datas[k].ncon), "standing_constraint_rows": int(datas[k].nefc)}
    return out


def run(spec: RigSpec, *, seconds: float = 5.0, nbatch: int = 150, threads: int = 0, seed: int = 0,
        sim: Optional[SimSettings] = None, compare_legacy: bool = False) -> dict:
    """Measure and return steps per second for each way of stepping. ``compare_legacy``: also the
    standing rate of the physics as it was before the elliptic cone and sole points
    (``LEGACY_SIM_SETTINGS``), interleaved with ours, and the ratio."""
    import mujoco
    import mujoco.batch
    import mujoco.rollout

    cm = compile_model(spec, sim)
    m = cm.model
    nstep = int(round(seconds / m.opt.timestep))
    nthread = threads or os.cpu_count() or 1
    rng = np.random.default_rng(seed)
    ctrl = rng.uniform(cm.ctrl_lo, cm.ctrl_hi, size=(nbatch, 1, m.nu)) * 0.3
    state0 = initial_state(m)
    results = {"model": spec.name, "nbody": len(spec.bodies), "nu": int(m.nu), "timestep": m.opt.timestep,
               "nbatch": nbatch, "nstep": nstep, "threads": nthread,
               "load_average_before": [round(v, 2) for v in os.getloadavg()]}
    models = {"ours": m}
    if compare_legacy:
        legacy = replace(cm.settings, **LEGACY_SIM_SETTINGS)
        models["legacy"] = compile_model(spec, legacy).model
    rates = standing_rates(models)
    results.update(rates["ours"])
    if compare_legacy:
        results["legacy"] = rates["legacy"]
        results["standing_over_legacy"] = round(rates["ours"]["standing_steps_per_cpu_s"]
                                                / rates["legacy"]["standing_steps_per_cpu_s"], 3)

    # 1: Python loop, one MjData, a few rollouts
    d = mujoco.MjData(m)
    n_loop = max(2, nbatch // 30)
    t0 = time.perf_counter()
    for b in range(n_loop):
        mujoco.mj_resetDataKeyframe(m, d, 0)
        d.ctrl[:] = ctrl[b, 0]
        for _ in range(nstep):
            mujoco.mj_step(m, d)
    results["mj_step_loop_steps_per_s"] = round(n_loop * nstep / (time.perf_counter() - t0))

    # 2: rollout open-loop, 1 thread and all threads
    ctrl_full = np.repeat(ctrl, nstep, axis=1)
    init = np.repeat(state0[None], nbatch, axis=0)
    for n in sorted({1, nthread}):
        datas = [mujoco.MjData(m) for _ in range(n)]
        t0 = time.perf_counter()
        mujoco.rollout.rollout(m, datas, init, ctrl_full)
        dt = time.perf_counter() - t0
        results[f"rollout_{n}thread_s"] = round(dt, 3)
        results[f"rollout_{n}thread_steps_per_s"] = round(nbatch * nstep / dt)

    # 3: Batch, lock-step, all threads
    batch = mujoco.batch.Batch(m, nbatch, nthread=nthread)
    batch.bind("qpos")
    batch.bind("ctrl")
    batch.reset(keyframe=0)
    batch.ctrl[...] = ctrl[:, 0]
    t0 = time.perf_counter()
    batch.step(nstep=nstep)
    dt = time.perf_counter() - t0
    results["batch_s"] = round(dt, 3)
    results["batch_steps_per_s"] = round(nbatch * nstep / dt)
    results["warnings"] = int(np.asarray(batch.warning).sum())
    results["load_average_after"] = [round(v, 2) for v in os.getloadavg()]
    return results

