"""Test characters built in plain Python (no bpy) from the rig generators' bones.

- ``scaled(height)``: the default humanoid's bones (rigs/make_default_rig.py) scaled to a
  height, masses and gains left to build_rigspec (as for a user's rig), total mass scaled
  with height cubed (70 kg at 1.75 m);
- ``large_as_user_rig()``: rigs/make_large_rig.py's bones (four-segment spine, clavicles,
  fingers) with masses and gains left to build_rigspec;
- ``overlapping()``: the default humanoid with its thighs moved together until they overlap
  by 2 cm and its arms hanging into the pelvis, masses and gains left to build_rigspec;
- ``bad_feet()``: heels weighted to the shins, the foot's underside above the toes'.
"""

from __future__ import annotations

import copy
import os
import sys

import numpy as np

from conftest import GENERATORS, RIGS

if GENERATORS not in sys.path:
    sys.path.insert(0, GENERATORS)

from make_default_rig import default_bones, make_default_rig  # noqa: E402
from make_large_rig import large_bones, make_large_rig  # noqa: E402

from blender_hierneat.sim.rig.build import build_rigspec  # noqa: E402

DEFAULT_HEIGHT = 1.75


def _as_user_rig(bones):
    """Forget what the generators give explicitly (masses, gains, armature): a user's rig."""
    bones = copy.deepcopy(bones)
    for b in bones:
        b.mass = None
        for d in b.dofs:
            d.kp = None
            d.armature = None
    return bones


def _build(bones, like, name, total_mass, scale=1.0, **options):
    options.setdefault("gains", "load")
    return build_rigspec(bones, like.roles, name=name, total_mass=total_mass,
                         hand_site=tuple(scale * np.asarray(like.hand_site)), notes=f"test variant {name}", **options)


def scaled(height: float, **options):
    """The default humanoid scaled to ``height`` (m), as a user's rig."""
    k = height / DEFAULT_HEIGHT
    bones = _as_user_rig(default_bones())
    for b in bones:
        b.pos = tuple(k * np.asarray(b.pos, float))
        b.length *= k
        b.vertices = k * np.asarray(b.vertices, float)
    like = make_default_rig()
    return _build(bones, like, f"humanoid16_{round(height * 100)}cm", 70.0 * k ** 3, scale=k, **options)


def large_as_user_rig(**options):
    return _build(_as_user_rig(large_bones()), make_large_rig(), "humanoid_large_user", 70.0, **options)


def _rotate_about(b, centre, rot):
    """Rotate a BoneInput rigidly about a world point."""
    centre = np.asarray(centre, float)
    b.pos = tuple(centre + rot @ (np.asarray(b.pos, float) - centre))
    b.rot = rot @ np.asarray(b.rot, float)
    b.vertices = centre + (np.asarray(b.vertices, float) - centre) @ rot.T


def overlapping(**options):
    """Thighs 2 cm into each other (hips 5 cm from the centre, thigh radius 7 cm) and arms
    hanging straight down against the abdomen and into the pelvis, at rest."""
    bones = _as_user_rig(default_bones())
    by = {b.name: b for b in bones}
    for side, sx in (("l", 1.0), ("r", -1.0)):
        shift = np.array([-0.04 * sx, 0.0, 0.0])
        for part in ("thigh", "shin", "foot", "toes"):
            b = by[f"{part}_{side}"]
            b.pos = tuple(np.asarray(b.pos) + shift)
            b.vertices = np.asarray(b.vertices) + shift
        a = np.radians(45.0) * sx           # A-pose (45 degrees out) -> arms straight down
        down = np.array([[np.cos(a), 0.0, np.sin(a)], [0.0, 1.0, 0.0], [-np.sin(a), 0.0, np.cos(a)]])
        shoulder = by[f"upper_arm_{side}"].pos
        for part in ("upper_arm", "forearm"):
            _rotate_about(by[f"{part}_{side}"], shoulder, down)
    return _build(bones, make_default_rig(), "humanoid16_overlapping", 70.0, **options)


def bad_feet_bones():
    """Feet as automatic weights often leave them: the heel (behind the ankle) weighted to the
    shin, and the rest of the foot's underside 2 cm above the toes' (a foot box that alone would
    stand on its toe box)."""
    bones = _as_user_rig(default_bones())
    by = {b.name: b for b in bones}
    for side in ("l", "r"):
        foot, shin = by[f"foot_{side}"], by[f"shin_{side}"]
        v = np.asarray(foot.vertices, float)
        local_y = (v - np.asarray(foot.pos)) @ np.asarray(foot.rot)[:, 1]
        heel = local_y < -1e-9
        shin.vertices = np.vstack([shin.vertices, v[heel]])
        v = v[~heel].copy()
        v[:, 2] = np.maximum(v[:, 2], 0.02)
        foot.vertices, foot.faces = v, None
    return bones


def bad_feet(**options):
    return _build(bad_feet_bones(), make_default_rig(), "humanoid16_bad_feet", 70.0, **options)


def all_variants():
    """name -> RigSpec of every test character (the committed rigs too)."""
    from blender_hierneat.sim.rig.spec import RigSpec

    return {
        "humanoid16": RigSpec.load(os.path.join(RIGS, "humanoid16.json")),
        "humanoid_large": RigSpec.load(os.path.join(RIGS, "humanoid_large.json")),
        "scaled_150cm": scaled(1.5),
        "scaled_210cm": scaled(2.1),
        "large_as_user_rig": large_as_user_rig(),
        "overlapping": overlapping(),
        "bad_feet": bad_feet(),
    }


def feet_behind(**options):
    """The feet 25 cm behind the legs (a rig whose centre of mass is in front of its feet)."""
    bones = _as_user_rig(default_bones())
    for b in bones:
        if b.name.startswith(("foot", "toes")):
            b.pos = tuple(np.asarray(b.pos) + (0.0, 0.25, 0.0))
            b.vertices = np.asarray(b.vertices) + (0.0, 0.25, 0.0)
    return _build(bones, make_default_rig(), "humanoid16_feet_behind", 70.0, **options)


def bent_knees(angle: float = 0.1, **options):
    """Knees bent forward at rest (thighs tilted ``angle`` rad forward, shins as much back, feet
    level), as Rigify's metarig stands: the knees hold a gravity torque at rest."""
    bones = _as_user_rig(default_bones())
    by = {b.name: b for b in bones}

    def about_x(a):
        c, s = np.cos(a), np.sin(a)
        return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])

    for side in ("l", "r"):
        leg = [by[f"{p}_{side}"] for p in ("thigh", "shin", "foot", "toes")]
        for b in leg:                                  # forward (-y) at the knee: rotate about x by +angle
            _rotate_about(b, leg[0].pos, about_x(angle))
        for b in leg[1:]:
            _rotate_about(b, leg[1].pos, about_x(-2 * angle))
        for b in leg[2:]:
            _rotate_about(b, leg[2].pos, about_x(angle))
    return _build(bones, make_default_rig(), "humanoid16_bent_knees", 70.0, **options)
