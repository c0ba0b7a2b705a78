"""The controller's ordered inputs and outputs: one definition for evolution,
playback and the controller file.

Inputs (all float64, roughly unit scale):
  bias                      1
  angle:<dof>               joint angle relative to the rest pose (rad)
  velocity:<dof>            joint velocity * 0.1 (rad/s)
  up:x|y|z                  world up direction in the pelvis frame
  pelvis_angvel:x|y|z       pelvis angular velocity * 0.2, heading frame (rad/s)
  com:x|y|z                 centre of mass minus the feet's midpoint, heading frame (m)
  com_vel:x|y|z             centre-of-mass velocity * 0.5, heading frame (m/s)
  foot_height:left|right    foot origin height above its rest height (m) * 5
  contact:left|right        1 if the foot or its toes touch the ground, else 0
  reach                     1 while the reaching FSM is in its "reach" phase, else 0
  target:x|y|z              reach target minus the right shoulder, heading frame (m) * 2,
                            0 outside the reach phase
  hand_error:x|y|z          reach target minus the right hand, heading frame (m) * 5,
                            0 outside the reach phase
  hand_error_sum:x|y|z      hand_error (m, unscaled) times the control period, summed over the
                            steps of this reach phase with the hand within 0.3 m of the target
                            (m s) * 10, each axis clipped to +-0.2 m s (both lengths times the
                            rig's arm / the default humanoid's); 0 outside the reach phase.
                            What lets a memoryless network cancel the hand's steady-state
                            error (integral action); an episode keeps the sum
Outputs: one per DoF, ``target:<dof>``: the raw network sum, an offset from the
rest angle; the PD target is ``clip(rest + output, range)``.

The heading frame is the world frame turned about Z by the pelvis's yaw, so
the inputs do not change when the character turns.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..util.geometry import heading, rotate_inverse, to_heading
from .mjcf import CompiledModel

VELOCITY_SCALE = 0.1
ANGVEL_SCALE = 0.2
COM_VEL_SCALE = 0.5
FOOT_HEIGHT_SCALE = 5.0
CONTACT_NEWTONS = 5.0
TARGET_SCALE = 2.0
HAND_ERROR_SCALE = 5.0
HAND_ERROR_SUM_SCALE = 10.0
HAND_ERROR_SUM_LIMIT = 0.2      # m s, each axis (anti-windup: a target out of reach cannot wind it up)
HAND_ERROR_SUM_RADIUS = 0.3     # m: summed only this near the target (the start of a swing does not wind it up).
                                # Was 0.1: the hand then stalled 10-25 cm off at the top of the trained range
# inputs added at the end of the layout since controllers were first written (see earlier_inputs)
INPUTS_ADDED_LAST = ("hand_error_sum:x", "hand_error_sum:y", "hand_error_sum:z")
CONTROL_INPUTS = ("reach", "target:x", "target:y", "target:z",
                  "hand_error:x", "hand_error:y", "hand_error:z") + INPUTS_ADDED_LAST


@dataclass(frozen=True)
class Layout:
    """Input and output names in order (the controller file stores them; loading compares them)."""

    inputs: tuple[str, ...]
    outputs: tuple[str, ...]

    @property
    def n_inputs(self) -> int:
        return len(self.inputs)

    @property
    def n_outputs(self) -> int:
        return len(self.outputs)

    def index(self, name: str) -> int:
        return self.inputs.index(name)

    def to_dict(self) -> dict:
        return {"inputs": list(self.inputs), "outputs": list(self.outputs)}


def make_layout(dof_names) -> Layout:
    xyz = ("x", "y", "z")
    inputs = ["bias"]
    inputs += [f"angle:{d}" for d in dof_names]
    inputs += [f"velocity:{d}" for d in dof_names]
    inputs += [f"up:{a}" for a in xyz]
    inputs += [f"pelvis_angvel:{a}" for a in xyz]
    inputs += [f"com:{a}" for a in xyz]
    inputs += [f"com_vel:{a}" for a in xyz]
    inputs += ["foot_height:left", "foot_height:right", "contact:left", "contact:right"]
    inputs += list(CONTROL_INPUTS)
    return Layout(tuple(inputs), tuple(f"target:{d}" for d in dof_names))


def earlier_inputs(layout: Layout) -> tuple[str, ...]:
    """The inputs of this rig's layout before hand_error_sum was added (2026-12-16). A controller
    written then loads into today's layout: every input it knew keeps its index (the new ones come
    last) and no module of it reads the new ones."""
    return tuple(n for n in layout.inputs if n not in INPUTS_ADDED_LAST)


class InputBuilder:
    """Computes the layout's inputs for a batch of simulations from their state.

    Arrays: qpos (B, nq), qvel (B, nv), sensordata (B, nsensordata),
    reach (B,), target (B, 3) world. Returns (B, n_inputs) float64.

    ``error_sum`` (B, 3): the episode's hand_error_sum state (m s, heading frame), updated in
    place: this step's error added during a reach phase while the hand is near the target, reset
    to 0 outside a reach phase. None (a caller that keeps no state): the hand_error_sum inputs are 0.
    ``pelvis_heading``: (cos, sin) of the pelvis' heading (geometry.heading of this ``sensordata``'s
    pelvis_quat and ``pelvis_forward``) when the caller has it already; computed here otherwise.
    """

    def __init__(self, cm: CompiledModel, layout: Layout, reach_scale: float = 1.0):
        self.cm = cm
        self.layout = layout
        s = cm.sensor
        self.s = s
        self.rest_foot_z = np.array([cm.rest_sensor[s["left_foot_pos"]][2], cm.rest_sensor[s["right_foot_pos"]][2]])
        # the pelvis frame's axis that points forward at rest (world -Y)
        pq = cm.rest_sensor[s["pelvis_quat"]][None, :]
        self.pelvis_forward = rotate_inverse(pq, np.array([[0.0, -1.0, 0.0]]))[0]
        self.control_dt = 1.0 / cm.settings.control_hz
        # the hand_error_sum's radius and clip for this rig's arm (``TaskScale.reach``, 1 for the default humanoid)
        self.sum_radius = HAND_ERROR_SUM_RADIUS * reach_scale
        self.sum_limit = HAND_ERROR_SUM_LIMIT * reach_scale

    def __call__(self, qpos, qvel, sensordata, reach, target, error_sum=None, pelvis_heading=None) -> np.ndarray:
        cm, s = self.cm, self.s
        B = len(qpos)
        out = np.empty((B, self.layout.n_inputs))
        n = len(cm.dof_qpos)
        out[:, 0] = 1.0
        out[:, 1:1 + n] = qpos[:, cm.dof_qpos]
        out[:, 1 + n:1 + 2 * n] = qvel[:, cm.dof_qvel] * VELOCITY_SCALE
        k = 1 + 2 * n
        pq = sensordata[:, s["pelvis_quat"]]
        up = np.zeros((B, 3))
        up[:, 2] = 1.0
        out[:, k:k + 3] = rotate_inverse(pq, up)
        c, sn = heading(pq, self.pelvis_forward) if pelvis_heading is None else pelvis_heading
        out[:, k + 3:k + 6] = to_heading(c, sn, sensordata[:, s["pelvis_angvel"]]) * ANGVEL_SCALE
        feet_mid = 0.5 * (sensordata[:, s["left_foot_pos"]] + sensordata[:, s["right_foot_pos"]])
        out[:, k + 6:k + 9] = to_heading(c, sn, sensordata[:, s["com"]] - feet_mid)
        out[:, k + 9:k + 12] = to_heading(c, sn, sensordata[:, s["com_vel"]]) * COM_VEL_SCALE
        out[:, k + 12] = (sensordata[:, s["left_foot_pos"]][:, 2] - self.rest_foot_z[0]) * FOOT_HEIGHT_SCALE
        out[:, k + 13] = (sensordata[:, s["right_foot_pos"]][:, 2] - self.rest_foot_z[1]) * FOOT_HEIGHT_SCALE
        left = sensordata[:, s["left_foot_touch"]][:, 0] + sensordata[:, s["left_toes_touch"]][:, 0]
        right = sensordata[:, s["right_foot_touch"]][:, 0] + sensordata[:, s["right_toes_touch"]][:, 0]
        out[:, k + 14] = left > CONTACT_NEWTONS
        out[:, k + 15] = right > CONTACT_NEWTONS
        reach = np.asarray(reach, float)
        out[:, k + 16] = reach
        target = np.asarray(target, float)
        rel = to_heading(c, sn, target - sensordata[:, s["shoulder_pos"]])
        out[:, k + 17:k + 20] = rel * (reach * TARGET_SCALE)[:, None]
        err = to_heading(c, sn, target - sensordata[:, s["hand_pos"]])
        out[:, k + 20:k + 23] = err * (reach * HAND_ERROR_SCALE)[:, None]
        if error_sum is None:
            out[:, k + 23:k + 26] = 0.0
        else:
            near = (np.linalg.norm(err, axis=1) < self.sum_radius)[:, None]
            added = np.clip(error_sum + err * self.control_dt, -self.sum_limit, self.sum_limit)
            error_sum[...] = np.where((reach != 0)[:, None], np.where(near, added, error_sum), 0.0)
            out[:, k + 23:k + 26] = error_sum * HAND_ERROR_SUM_SCALE
        return out


def targets_from_outputs(cm: CompiledModel, outputs: np.ndarray) -> np.ndarray:
    """PD targets (B, nu) from network outputs: clip(rest + output, joint range)."""
    return np.clip(outputs, cm.ctrl_lo, cm.ctrl_hi)
