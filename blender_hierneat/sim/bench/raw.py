"""MuJoCo's raw throughput on a rig's model: the physical limit later figures are measured against.

Three measurements of the same work (``nbatch`` rollouts of ``seconds`` from
the home pose under fixed random targets): a Python loop of ``mj_step`` on one
MjData (1 thread), ``mujoco.rollout`` open-loop on 1 and on all threads, and
``mujoco.batch.Batch`` stepping all rollouts in lock-step on all threads.
"""

from __future__ import annotations

import os
import time

import numpy as np

from ..physics.mjcf import compile_model
from ..rig.spec import RigSpec


def _initial_state(model, cm):
    import mujoco

    d = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, d, 0)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state = np.empty(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, d, state, spec)
    return state


def run(spec: RigSpec, *, seconds: float = 5.0, nbatch: int = 150, threads: int = 0, seed: int = 0) -> dict:
    """Measure and return steps per second for each way of stepping."""
    import mujoco
    import mujoco.batch
    import mujoco.rollout

    cm = compile_model(spec)
    m = cm.model
    nstep = int(round(seconds / m.opt.timestep))
    nthread = threads or os.cpu_count() or 1
    rng = np.random.default_rng(seed)
    ctrl = rng.uniform(cm.ctrl_lo, cm.ctrl_hi, size=(nbatch, 1, m.nu)) * 0.3
    state0 = _initial_state(m, cm)
    results = {"model": spec.name, "nbody": len(spec.bodies), "nu": int(m.nu), "timestep": m.opt.timestep,
               "nbatch": nbatch, "nstep": nstep, "threads": nthread}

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
    return results

