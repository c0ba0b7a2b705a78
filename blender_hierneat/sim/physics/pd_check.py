"""The rest-pose humanoid held by PD alone: how long it stays upright."""

from __future__ import annotations

import numpy as np

from .mjcf import CompiledModel

FALL_HEAD_DROP = 0.35  # fallen once the head is this far (m) below its rest height


def rest_pose_stand(cm: CompiledModel, seconds: float = 20.0) -> dict:
    """Simulate the home pose with PD targets at the rest angles and no controller.

    Returns seconds upright (head above rest height - FALL_HEAD_DROP), the
    largest centre-of-mass drift (m), MuJoCo's warning counts and step count.
    """
    import mujoco

    m = cm.model
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    mujoco.mj_forward(m, d)
    head = cm.sensor["head_pos"]
    com = cm.sensor["com"]
    head0 = float(d.sensordata[head][2])
    com0 = d.sensordata[com].copy()
    nstep = int(round(seconds / m.opt.timestep))
    upright_steps = None
    drift = 0.0
    for i in range(nstep):
        mujoco.mj_step(m, d)
        if not np.all(np.isfinite(d.qpos)):
            break
        drift = max(drift, float(np.linalg.norm(d.sensordata[com][:2] - com0[:2])))
        if upright_steps is None and d.sensordata[head][2] < head0 - FALL_HEAD_DROP:
            upright_steps = i + 1
    upright = (upright_steps if upright_steps is not None else nstep) * m.opt.timestep
    return {
        "simulated_s": nstep * m.opt.timestep,
        "upright_s": round(upright, 3),
        "fell": upright_steps is not None,
        "max_com_drift_m": round(drift, 4),
        "warnings": {mujoco.mjtWarning(i).name: int(w.number) for i, w in enumerate(d.warning) if w.number},
        "steps": nstep,
    }
