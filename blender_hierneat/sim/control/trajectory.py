"""Trajectory: a played-back motion as plain data (``"format": "hierneat-trajectory/1"``).

What the simulation hands to Blender's bake (and to plots): per frame, the
root body's world displacement and every body's pose-bone rotation.

Conventions (those of :mod:`..rig.spec`): metres, Z up, quaternions ``(w, x, y, z)``.

- ``root_translation`` ``(F, 3)``: world-space displacement of the root body's
  origin (the root bone's head) from its rest position, in metres.
- ``rotations[bone]`` ``(F, 4)``: the pose-bone rotation of that bone: the
  body's rotation relative to its rest orientation in its parent's (moving)
  frame, expressed in the bone frame. For the root it is relative to the root's
  world rest orientation. It can be written directly to
  ``pose_bone.rotation_quaternion``; consecutive frames are on the same
  hemisphere (``q`` and ``-q`` are the same rotation; we pick the one closest
  to the previous frame so interpolation never spins the long way round).
- ``events``: what happened, for display: ``{"frame": int, "type": "push" |
  "fsm", ...}`` with any further JSON fields (force, body, state...).

The JSON form is validated on load (no NaN/Infinity, shapes, unit quaternions,
known bodies); every error names the field and the problem.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any, Optional, Sequence

import numpy as np

from ..rig.spec import RigSpec
from ..util.jsonio import HierneatError, JsonFile, atomic_write_text, check_format, is_finite, is_int
from ..util.geometry import forward_kinematics, quat_conj_rows, quat_mul_rows

TRAJECTORY_FORMAT = "hierneat-trajectory/1"
MAX_TRAJECTORY_BYTES = 256 * 1024 * 1024
EVENT_TYPES = ("push", "fsm")
QUAT_NORM_TOLERANCE = 1e-3


class TrajectoryError(HierneatError):
    """A trajectory that cannot be used; the message names the field and the problem."""


@dataclass
class TrajectoryBody:
    """One simulated body and the Blender bone it drives."""

    name: str
    bone: str


@dataclass
class Trajectory(JsonFile):
    """A motion: ``frame_count`` frames at ``fps``; arrays float64.

    ``root_translation`` has shape ``(frame_count, 3)``; each
    ``rotations[bone]`` has shape ``(frame_count, 4)`` and there is one entry
    per body (keyed by its bone).
    """

    _WHAT, _MAX_BYTES, _ERROR = "trajectory", MAX_TRAJECTORY_BYTES, TrajectoryError

    fps: float
    bodies: list[TrajectoryBody]
    root: str
    root_translation: np.ndarray
    rotations: dict[str, np.ndarray]
    events: list[dict] = field(default_factory=list)

    @property
    def frame_count(self) -> int:
        return int(self.root_translation.shape[0])

    @property
    def root_bone(self) -> str:
        for b in self.bodies:
            if b.name == self.root:
                return b.bone
        raise KeyError(self.root)

    # ------------------------------------------------------------------ JSON
    def to_dict(self) -> dict:
        return {
            "format": TRAJECTORY_FORMAT,
            "fps": float(self.fps),
            "frame_count": self.frame_count,
            "bodies": [{"name": b.name, "bone": b.bone} for b in self.bodies],
            "root": self.root,
            "root_translation": np.asarray(self.root_translation, float).tolist(),
            "rotations": {k: np.asarray(v, float).tolist() for k, v in self.rotations.items()},
            "events": [dict(e) for e in self.events],
        }

    def to_json(self, indent: Optional[int] = None) -> str:
        return json.dumps(self.to_dict(), indent=indent, allow_nan=False)

    def save(self, path: str) -> None:
        """Write atomically (temp file + rename)."""
        atomic_write_text(path, self.to_json() + "\n")

    # from_dict, from_json, load (at most MAX_TRAJECTORY_BYTES) and validate: util.jsonio.JsonFile
    @staticmethod
    def _parse(data: Any) -> "Trajectory":
        return _parse(data)


# ------------------------------------------------------------------ parsing
def _array(value: Any, cols: int, frames: int, what: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise TrajectoryError(f"{what} must be a list of [{cols} numbers] per frame") from None
    if frames == 0 and arr.size == 0:
        return np.zeros((0, cols))
    if arr.ndim != 2 or arr.shape[1] != cols:
        raise TrajectoryError(f"{what} must have shape (frames, {cols}), got {arr.shape}")
    if arr.shape[0] != frames:
        raise TrajectoryError(f"{what} has {arr.shape[0]} frames, frame_count says {frames}")
    if not np.all(np.isfinite(arr)):
        raise TrajectoryError(f"{what} must be finite")
    return arr


def _json_value_ok(v: Any) -> bool:
    if v is None or isinstance(v, (str, bool, int)):
        return True
    if isinstance(v, float):
        return math.isfinite(v)
    if isinstance(v, list):
        return all(_json_value_ok(x) for x in v)
    if isinstance(v, dict):
        return all(isinstance(k, str) and _json_value_ok(x) for k, x in v.items())
    return False


def _parse_event(e: Any, index: int, frames: int) -> dict:
    if not isinstance(e, dict):
        raise TrajectoryError(f"events[{index}] must be an object")
    frame = e.get("frame")
    if not is_int(frame):
        raise TrajectoryError(f"events[{index}] frame must be an integer, got {frame!r}")
    if not 0 <= frame < max(frames, 1):
        raise TrajectoryError(f"events[{index}] frame {frame} is outside 0..{frames - 1}")
    etype = e.get("type")
    if etype not in EVENT_TYPES:
        raise TrajectoryError(f"events[{index}] type must be one of {EVENT_TYPES}, got {etype!r}")
    if not _json_value_ok(e):
        raise TrajectoryError(f"events[{index}] holds a value that is not plain finite JSON")
    return dict(e)


def _parse(data: Any) -> Trajectory:
    check_format(data, TRAJECTORY_FORMAT, "trajectory", TrajectoryError)
    allowed = {"format", "fps", "frame_count", "bodies", "root", "root_translation", "rotations", "events"}
    extra = sorted(set(data) - allowed)
    if extra:
        raise TrajectoryError(f"unknown field(s) in trajectory: {', '.join(extra)}")
    for key in ("fps", "frame_count", "bodies", "root", "root_translation", "rotations"):
        if key not in data:
            raise TrajectoryError(f"trajectory is missing {key!r}")
    fps = data["fps"]
    if not is_finite(fps) or fps <= 0:
        raise TrajectoryError(f"fps must be a positive number, got {fps!r}")
    frames = data["frame_count"]
    if not is_int(frames) or frames < 0:
        raise TrajectoryError(f"frame_count must be a non-negative integer, got {frames!r}")

    bodies_raw = data["bodies"]
    if not isinstance(bodies_raw, list) or not bodies_raw:
        raise TrajectoryError("bodies must be a non-empty list of {name, bone}")
    bodies: list[TrajectoryBody] = []
    names, bones = set(), set()
    for i, b in enumerate(bodies_raw):
        if not isinstance(b, dict) or set(b) != {"name", "bone"}:
            raise TrajectoryError(f"bodies[{i}] must be an object with exactly 'name' and 'bone'")
        name, bone = b["name"], b["bone"]
        if not isinstance(name, str) or not name or not isinstance(bone, str) or not bone:
            raise TrajectoryError(f"bodies[{i}] name and bone must be non-empty strings")
        if name in names:
            raise TrajectoryError(f"bodies[{i}]: duplicate body name {name!r}")
        if bone in bones:
            raise TrajectoryError(f"bodies[{i}]: bone {bone!r} is driven by two bodies")
        names.add(name)
        bones.add(bone)
        bodies.append(TrajectoryBody(name, bone))
    root = data["root"]
    if root not in names:
        raise TrajectoryError(f"root {root!r} is not one of the bodies")

    root_translation = _array(data["root_translation"], 3, frames, "root_translation")
    rot_raw = data["rotations"]
    if not isinstance(rot_raw, dict):
        raise TrajectoryError("rotations must be an object {bone: [[w, x, y, z], ...]}")
    missing = sorted(bones - set(rot_raw))
    unknown = sorted(set(rot_raw) - bones)
    if missing:
        raise TrajectoryError(f"rotations missing for bone(s): {', '.join(missing)}")
    if unknown:
        raise TrajectoryError(f"rotations for unknown bone(s): {', '.join(unknown)}")
    rotations = {}
    for bone in (b.bone for b in bodies):
        q = _array(rot_raw[bone], 4, frames, f"rotations[{bone!r}]")
        if len(q):
            norms = np.linalg.norm(q, axis=1)
            bad = np.flatnonzero(np.abs(norms - 1.0) > QUAT_NORM_TOLERANCE)
            if len(bad):
                raise TrajectoryError(f"rotations[{bone!r}] frame {int(bad[0])} is not a unit quaternion "
                                      f"(norm {norms[bad[0]]:.6g})")
            q = q / norms[:, None]
        rotations[bone] = q

    events_raw = data.get("events", [])
    if not isinstance(events_raw, list):
        raise TrajectoryError("events must be a list")
    events = [_parse_event(e, i, frames) for i, e in enumerate(events_raw)]
    return Trajectory(fps=float(fps), bodies=bodies, root=root, root_translation=root_translation,
                      rotations=rotations, events=events)


# ------------------------------------------------------------------ resampling
def resample(values: np.ndarray, src_hz: float, times: np.ndarray, *, quaternion: bool = False) -> np.ndarray:
    """The one resampler (playback to the frame rate, bake to the scene's frames).

    ``values`` ``(K, ...)``: sample k at time ``k / src_hz``; returns ``(len(times), ...)`` at
    ``times`` (s), linear between neighbouring samples and held at the ends. ``quaternion``:
    the last axis holds (w, x, y, z); the second of each pair is flipped onto the first's
    hemisphere, and the blend normalised (nlerp)."""
    values = np.asarray(values, float)
    K = len(values)
    t_src = np.arange(K) / src_hz
    i0 = np.clip(np.searchsorted(t_src, times, side="right") - 1, 0, K - 1)
    i1 = np.clip(i0 + 1, 0, K - 1)
    w = np.where(i1 > i0, (times - t_src[i0]) * src_hz, 0.0).reshape((-1,) + (1,) * (values.ndim - 1))
    a, b = values[i0], values[i1]
    if quaternion:
        b = np.where(np.sum(a * b, axis=-1, keepdims=True) < 0, -b, b)
    out = a * (1 - w) + b * w
    if quaternion:
        out /= np.linalg.norm(out, axis=-1, keepdims=True)
    return out


# ------------------------------------------------------------------ from MuJoCo
def make_continuous(q: np.ndarray) -> np.ndarray:
    """Flip quaternions (F, 4) so each is on the hemisphere of the previous frame."""
    q = np.array(q, dtype=float)
    for i in range(1, len(q)):
        if float(np.dot(q[i], q[i - 1])) < 0.0:
            q[i] = -q[i]
    return q


def trajectory_from_states(spec: RigSpec, xpos: np.ndarray, xquat: np.ndarray, fps: float,
                           events: Sequence[dict] = ()) -> Trajectory:
    """A Trajectory from simulated body world poses.

    ``xpos`` ``(F, nbody, 3)`` world positions of the body origins (metres) and
    ``xquat`` ``(F, nbody, 4)`` world orientations (w, x, y, z), as MuJoCo's
    ``data.xpos``/``data.xquat`` per frame, with body ``i`` = ``spec.bodies[i]``
    (drop MuJoCo's world body 0 first). ``fps`` frames per second.

    For each body: ``q_pose = (q_parent_world * q_rest_rel)^-1 * q_world``;
    for the root ``q_rest_rel`` is its world rest orientation and
    ``q_parent_world`` the identity. Returns a validated Trajectory.
    """
    xpos = np.asarray(xpos, dtype=float)
    xquat = np.asarray(xquat, dtype=float)
    n = len(spec.bodies)
    if xpos.ndim != 3 or xpos.shape[1:] != (n, 3):
        raise TrajectoryError(f"xpos must have shape (frames, {n}, 3) for this rig, got {xpos.shape}")
    if xquat.ndim != 3 or xquat.shape[1:] != (n, 4) or xquat.shape[0] != xpos.shape[0]:
        raise TrajectoryError(f"xquat must have shape ({xpos.shape[0]}, {n}, 4), got {xquat.shape}")
    if not (np.all(np.isfinite(xpos)) and np.all(np.isfinite(xquat))):
        raise TrajectoryError("simulated states contain NaN or Infinity")
    norms = np.linalg.norm(xquat, axis=2, keepdims=True)
    if np.any(norms < 1e-9):
        raise TrajectoryError("simulated states contain a zero quaternion")
    xquat = xquat / norms
    index = {b.name: i for i, b in enumerate(spec.bodies)}
    root = spec.bodies[0]
    rotations: dict[str, np.ndarray] = {}
    frames = xpos.shape[0]
    for i, body in enumerate(spec.bodies):
        rest_rel = np.asarray(body.quat, float)
        if body.parent is None:
            rest_world = np.broadcast_to(rest_rel, (frames, 4))
        else:
            parent_world = xquat[:, index[body.parent]]
            rest_world = quat_mul_rows(parent_world, np.broadcast_to(rest_rel, (frames, 4)))
        q_pose = quat_mul_rows(quat_conj_rows(rest_world), xquat[:, i])
        q_pose /= np.linalg.norm(q_pose, axis=1, keepdims=True)
        if len(q_pose) and q_pose[0, 0] < 0:
            q_pose = -q_pose
        rotations[body.bone] = make_continuous(q_pose)
    root_translation = xpos[:, 0] - np.asarray(root.pos, float)
    traj = Trajectory(fps=float(fps), bodies=[TrajectoryBody(b.name, b.bone) for b in spec.bodies],
                      root=root.name, root_translation=root_translation, rotations=rotations,
                      events=[dict(e) for e in events])
    return traj.validate()


def states_from_trajectory(spec: RigSpec, traj: Trajectory) -> tuple[np.ndarray, np.ndarray]:
    """The inverse of :func:`trajectory_from_states`: body world ``(xpos, xquat)``, shapes ``(F, nbody, 3|4)``.

    Forward kinematics through the rest frames; used by tests and plots.
    """
    frames = traj.frame_count
    n = len(spec.bodies)
    xpos = np.zeros((frames, n, 3))
    xquat = np.zeros((frames, n, 4))
    for f in range(frames):
        pose = [traj.rotations[body.bone][f] for body in spec.bodies]
        xpos[f], xquat[f] = forward_kinematics(spec.bodies, pose, traj.root_translation[f])
    return xpos, xquat
