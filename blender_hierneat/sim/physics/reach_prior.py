"""A kinematic prior for the reaching module's seed connections: the weights that make a
network of those connections alone a linear inverse-kinematics map for this rig's right arm.

Reaching's seed connections (the reach inputs to the right arm's DoFs) start at weight 0 by
default, and evolution must grow some of them to about 1 before the hand moves towards a
target at all. This computes, from the compiled model alone (any rig), the weights a network of
those connections needs to send the hand to its target from the posture the modules below hold:

1. The held posture: the task's target pose (what posing trains the character to hold), its
   right-arm PD targets including the static offset that holds it against gravity
   (``q + tau_gravity(q) / kp``; the pelvis fixed at its rest placement).
2. For a grid over the task's reach range (distance x azimuth x elevation, ``ReachSettings``,
   scaled to the rig's arm), inverse kinematics of the hand site over the right-arm DoFs
   (damped least squares within the joint ranges) from that posture, and the PD targets that
   hold each solution against gravity.
3. Least squares: the change of PD targets from the held posture ~ A @ target input + c, the
   ``target:*`` inputs' weights A and the ``reach`` input's weight c (it is 1 during a reach
   phase, the module's bias then). The ``hand_error:*`` inputs get ``feedback`` x the arm's
   damped pseudo-inverse at the middle of the range and the ``hand_error_sum:*`` inputs
   ``integral`` x it (a proportional-integral correction of what the linear map and the
   dynamics leave).

No random numbers are drawn: the same model gives the same weights. The result also says how well
the map fits (``fit_error``): the hand's distance from each grid target when the arm's angles
change by the map's PD-target change (kinematics only, gravity's offsets not subtracted), so a rig
whose arm the map fits badly shows it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .layout import HAND_ERROR_SCALE, HAND_ERROR_SUM_SCALE, TARGET_SCALE
from .mjcf import CompiledModel
from .tasks import RIGHT_ARM_OUTPUTS, ReachSettings, TaskSettings, match_dofs, reach_offset, resolve_target_pose

GRID = (3, 5, 5)           # distance x azimuth x elevation samples of the reach range
IK_ITERATIONS = 200
IK_DAMPING = 0.02          # m: damped least squares
# The correction's gains, measured on the default humanoid with its shipped posing and standing and
# a reaching module of the prior's connections alone (`evaluate`, 20 trials not used in training,
# median reach error, no falls in any): feedback 0 / 0.5 / 1 / 2 with integral 0: 8.2 / 6.0 / 4.6 /
# 3.1 cm; with integral 5: 3.8 / 0.55 / 0.30 / 0.28 cm; feedback 1 with integral 3 / 10: 0.41 / 0.25 cm
# (standard error 0.6 / 2.3 mm, against 0.5 mm at 5). Chosen from the middle of that plateau.
FEEDBACK = 1.0             # hand_error gain, as a fraction of the arm's damped pseudo-inverse
INTEGRAL = 5.0             # hand_error_sum gain (1/s), times the pseudo-inverse
DIGITS = 4                 # weights rounded: another CPU's last bits in LAPACK cannot change a run


@dataclass
class ReachPrior:
    """Seed-connection weights {(input name, DoF name): weight} and how well the map fits."""

    weights: dict
    fit_error: np.ndarray       # (grid targets,) m, kinematics only
    held_error: np.ndarray      # (grid targets,) m, the hand left in the held posture


def _grid(r: ReachSettings, scale: float) -> np.ndarray:
    """Targets relative to the shoulder in the heading frame over the reach range (GRID samples)."""
    nd, na, ne = GRID
    return np.array([reach_offset(d, a, e) for d in np.linspace(r.distance_min, r.distance_max, nd)
                     for a in np.linspace(*r.azimuth_deg, na) for e in np.linspace(*r.elevation_deg, ne)]) * scale


def reach_prior(cm: CompiledModel, task: TaskSettings, reach_scale: float, input_names, feedback: float = FEEDBACK,
                integral: float = INTEGRAL) -> ReachPrior:
    """The prior weights for ``task``'s reach seed connections on ``cm`` (see the module doc).
    ``input_names``: the layout's input names; ``reach_scale``: the rig's TaskScale.reach."""
    import mujoco

    if task.reach is None:
        raise ValueError(f"task {task.name} has no reach settings: no reach prior")
    m = cm.model
    d = mujoco.MjData(m)
    spec = cm.spec
    names = list(spec.dof_names)
    arm = [names.index(n) for n in match_dofs(spec, RIGHT_ARM_OUTPUTS)]
    if not arm:
        raise ValueError("the rig has no right-arm DoFs: no reach prior")
    qadr = cm.dof_qpos[arm]
    vadr = cm.dof_qvel[arm]
    lo, hi = cm.ctrl_lo[arm], cm.ctrl_hi[arm]
    kp = np.array([m.actuator_gainprm[a, 0] for a in arm])
    site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "hand")
    shoulder_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, spec.roles.right_shoulder)

    mujoco.mj_resetDataKeyframe(m, d, 0)
    pose = resolve_target_pose(spec, task.target_pose)
    for i, n in enumerate(names):
        d.qpos[cm.dof_qpos[i]] = pose.get(n, 0.0)
    held = np.clip(d.qpos[qadr].copy(), lo, hi)
    d.qvel[:] = 0.0

    def place(q):
        d.qpos[qadr] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)

    def pd_target(q):
        """The PD targets that hold q against gravity (at rest: qvel = 0, so the bias force is gravity's)."""
        d.qpos[qadr] = q
        mujoco.mj_fwdPosition(m, d)
        mujoco.mj_fwdVelocity(m, d)
        return q + d.qfrc_bias[vadr] / kp

    place(held)
    # the heading frame is the world's in the rest placement (layout.InputBuilder's pelvis_forward)
    shoulder = d.xpos[shoulder_body].copy()
    rel = _grid(task.reach, reach_scale)
    world = shoulder + rel

    jacp = np.zeros((3, m.nv))
    solutions, held_err = [], []
    for t in world:
        q = held.copy()
        place(q)
        held_err.append(np.linalg.norm(t - d.site_xpos[site]))
        for _ in range(IK_ITERATIONS):
            place(q)
            e = t - d.site_xpos[site]
            if np.linalg.norm(e) < 1e-4:
                break
            mujoco.mj_jacSite(m, d, jacp, None, site)
            J = jacp[:, vadr]
            dq = J.T @ np.linalg.solve(J @ J.T + IK_DAMPING ** 2 * np.eye(3), e)
            q = np.clip(q + dq, lo, hi)
        solutions.append(q)
    solutions = np.array(solutions)
    base = pd_target(held)
    y = np.array([pd_target(q) for q in solutions]) - base        # (targets, arm DoFs)
    X = np.hstack([rel * TARGET_SCALE, np.ones((len(rel), 1))])     # the target:* inputs and reach
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)                   # (4, arm DoFs)

    fit = []
    for t, x in zip(world, X):
        place(np.clip(held + x @ coef, lo, hi))       # kinematics only (see the module doc)
        fit.append(np.linalg.norm(t - d.site_xpos[site]))

    # feedback: the damped pseudo-inverse at the middle of the range, per unit of hand_error input
    place(np.clip(held + X.mean(axis=0) @ coef, lo, hi))
    mujoco.mj_jacSite(m, d, jacp, None, site)
    J = jacp[:, vadr]
    pinv = J.T @ np.linalg.inv(J @ J.T + IK_DAMPING ** 2 * np.eye(3))   # (arm, 3)
    gain = feedback * pinv / HAND_ERROR_SCALE
    igain = integral * pinv / HAND_ERROR_SUM_SCALE

    weights = {}
    dofs = [names[i] for i in arm]
    for j, dof in enumerate(dofs):
        for k, axis in enumerate("xyz"):
            weights[(f"target:{axis}", dof)] = round(float(coef[k, j]), DIGITS)
            weights[(f"hand_error:{axis}", dof)] = round(float(gain[j, k]), DIGITS)
            weights[(f"hand_error_sum:{axis}", dof)] = round(float(igain[j, k]), DIGITS)
        weights[("reach", dof)] = round(float(coef[3, j]), DIGITS)
    missing = sorted({i for i, _ in weights} - set(input_names))
    if missing:
        raise ValueError(f"the layout has no input(s) {', '.join(missing)}: no reach prior")
    return ReachPrior(weights=weights, fit_error=np.array(fit), held_error=np.array(held_err))
