"""Rotations and frames: quaternions ``(w, x, y, z)``, the heading (yaw) frame, forward kinematics.

Conventions: metres, Z up, the character faces world -Y at rest. Batched
functions take arrays with a leading batch axis ``B`` and state their shapes.
Every formula lives here once, so training, playback, the rig builder and the
Blender side rotate the same way (bit for bit).
"""

from __future__ import annotations

import math
from typing import Optional, Sequence

import numpy as np


# ------------------------------------------------------------------ single quaternions
def quat_mul(a: Sequence[float], b: Sequence[float]) -> np.ndarray:
    """Hamilton product of (w, x, y, z) quaternions."""
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    ])


def quat_to_mat(q: Sequence[float]) -> np.ndarray:
    """Unit quaternion (normalised first) -> 3x3 rotation matrix."""
    w, x, y, z = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def mat_to_quat(m: np.ndarray) -> np.ndarray:
    """Rotation matrix -> unit quaternion (w, x, y, z), its first clearly non-zero component positive."""
    m = np.asarray(m, dtype=float)
    t = np.trace(m)
    if t > 0:
        s = math.sqrt(t + 1.0) * 2
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    q = np.array(q)
    q /= np.linalg.norm(q)
    # q and -q are one rotation: the first component clear of float noise is made positive, so a
    # half-turn (w ~ 0) does not flip sign with the noise of the CPU or of Blender's float32 matrices
    lead = next((c for c in q if abs(c) > 1e-6), q[0])
    return q if lead >= 0 else -q


# ------------------------------------------------------------------ batches
def quat_mul_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise Hamilton product of (N, 4) arrays (the formula of :func:`quat_mul`)."""
    w1, x1, y1, z1 = a[:, 0], a[:, 1], a[:, 2], a[:, 3]
    w2, x2, y2, z2 = b[:, 0], b[:, 1], b[:, 2], b[:, 3]
    return np.stack([
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    ], axis=1)


def quat_conj_rows(q: np.ndarray) -> np.ndarray:
    """Conjugates (inverses of unit quaternions) of (N, 4) rows."""
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def cross_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross products of (B, 3) arrays: the same operations in the same order as ``np.cross``
    (so the same bits), without its axis handling, which cost more than the products at B = 100."""
    a0, a1, a2 = a[:, 0], a[:, 1], a[:, 2]
    b0, b1, b2 = b[:, 0], b[:, 1], b[:, 2]
    cp = np.empty((max(len(a), len(b)), 3))
    np.multiply(a1, b2, out=cp[:, 0])
    tmp = a2 * b1
    cp[:, 0] -= tmp
    np.multiply(a2, b0, out=cp[:, 1])
    np.multiply(a0, b2, out=tmp)
    cp[:, 1] -= tmp
    np.multiply(a0, b1, out=cp[:, 2])
    np.multiply(a1, b0, out=tmp)
    cp[:, 2] -= tmp
    return cp


def _rotate(w: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    t = 2.0 * cross_rows(u, v)
    return v + w * t + cross_rows(u, t)


def rotate(quat: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors v (B, 3) by unit quaternions quat (B, 4): v + 2w(u x v) + u x (2 u x v)."""
    return _rotate(quat[:, :1], quat[:, 1:], v)


def rotate_inverse(quat: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors v (B, 3) by the inverse of unit quaternions quat (B, 4)."""
    return _rotate(quat[:, :1], -quat[:, 1:], v)


# ------------------------------------------------------------------ heading frame
def heading(quat: np.ndarray, forward_axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """cos and sin (B,) of the yaw of a body's forward axis (``forward_axis`` in its frame),
    measured from world -Y (the rest facing direction); ``quat`` (B, 4) its world orientation."""
    f = rotate(quat, np.broadcast_to(forward_axis, (len(quat), 3)))
    yaw_vec = f[:, :2]
    norm = np.maximum(np.linalg.norm(yaw_vec, axis=1), 1e-9)
    fx, fy = yaw_vec[:, 0] / norm, yaw_vec[:, 1] / norm
    # angle a such that R(a) @ (0, -1) = (fx, fy): fx = sin a, fy = -cos a
    return -fy, fx


def to_heading(cos_a: np.ndarray, sin_a: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Express world vectors v (B, 3) in the heading frame (rotate by -yaw about Z)."""
    x = cos_a * v[:, 0] + sin_a * v[:, 1]
    y = -sin_a * v[:, 0] + cos_a * v[:, 1]
    return np.stack([x, y, v[:, 2]], axis=1)


def from_heading(cos_a: np.ndarray, sin_a: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Heading-frame vectors v (B, 3) in the world (rotate by +yaw about Z): the inverse of :func:`to_heading`."""
    x = cos_a * v[:, 0] - sin_a * v[:, 1]
    y = sin_a * v[:, 0] + cos_a * v[:, 1]
    return np.stack([x, y, v[:, 2]], axis=1)


# ------------------------------------------------------------------ forward kinematics
def forward_kinematics(bodies: Sequence, pose: Optional[Sequence] = None,
                       root_offset: Optional[Sequence[float]] = None) -> tuple[np.ndarray, np.ndarray]:
    """World positions (n, 3) and orientations (n, 4) of a body tree.

    ``bodies``: parent-first, each with ``name``, ``parent`` (None for the root), ``pos`` and
    ``quat`` (its rest frame in the parent's frame; the root's in the world). ``pose``: per body
    a rotation in its own rest frame (a pose-bone rotation), or None for the rest pose.
    ``root_offset``: a world displacement of the root (metres)."""
    n = len(bodies)
    xpos = np.zeros((n, 3))
    xquat = np.zeros((n, 4))
    index: dict[str, int] = {}
    for i, body in enumerate(bodies):
        if body.parent is None:
            q = np.asarray(body.quat, float)
            xpos[i] = np.asarray(body.pos) if root_offset is None else np.asarray(body.pos) + root_offset
        else:
            p = index[body.parent]
            q = quat_mul(xquat[p], body.quat)
            xpos[i] = xpos[p] + quat_to_mat(xquat[p]) @ np.asarray(body.pos)
        xquat[i] = q if pose is None else quat_mul(q, pose[i])
        index[body.name] = i
    return xpos, xquat
