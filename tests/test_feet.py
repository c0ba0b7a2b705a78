"""Feet that stand: under each foot a flat sole, level with the floor at rest, from heel to toe tip."""

import functools

import mujoco
import numpy as np
import pytest

import rig_variants
from blender_hierneat.sim.physics.mjcf import compile_model

VARIANTS = ("humanoid16", "humanoid_large", "scaled_150cm", "scaled_210cm", "large_as_user_rig", "overlapping",
            "bad_feet")


@functools.lru_cache(maxsize=None)
def model(name):
    cm = compile_model(rig_variants.all_variants()[name])
    d = mujoco.MjData(cm.model)
    mujoco.mj_resetDataKeyframe(cm.model, d, 0)
    mujoco.mj_forward(cm.model, d)
    return cm, d


def box_corners(m, d, body):
    g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{body}_col0")
    assert m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX, body
    signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)])
    return d.geom_xpos[g] + (signs * m.geom_size[g]) @ d.geom_xmat[g].reshape(3, 3).T


@pytest.mark.parametrize("name", VARIANTS)
def test_soles_are_flat_and_on_the_floor_under_foot_and_toes(name):
    cm, d = model(name)
    r = cm.spec.roles
    for body in (r.left_foot, r.left_toes, r.right_foot, r.right_toes):
        z = np.sort(box_corners(cm.model, d, body)[:, 2])
        assert z[:4] == pytest.approx([0.0] * 4, abs=1e-9), body      # the bottom face: level, at the floor
        assert z[4] > 0.01, body


def test_heel_weighted_to_the_shin_and_a_raised_foot_still_give_a_whole_sole():
    """bad_feet: the foot's own vertices start 2 cm above the floor and end at the ankle (the heel
    is weighted to the shin); the foot box still reaches the floor and the heel, 8 cm behind the
    ankle, as the default humanoid's does, and the toes' box does not stand lower than the foot's."""
    by = {b.name: b for b in rig_variants.bad_feet_bones()}
    own = np.asarray(by["foot_l"].vertices)
    assert own[:, 2].min() == pytest.approx(0.02) and own[:, 1].max() < 1e-9   # raised, no heel
    cm, d = model("bad_feet")
    ref, dref = model("humanoid16")
    for side in ("l", "r"):
        foot = box_corners(cm.model, d, f"foot_{side}")
        want = box_corners(ref.model, dref, f"foot_{side}")
        np.testing.assert_allclose(foot.min(0), want.min(0), atol=1e-6)
        np.testing.assert_allclose(foot.max(0)[:2], want.max(0)[:2], atol=1e-6)
    raw = np.asarray(cm.spec.body("foot_l").colliders[0].size)
    assert raw[1] == pytest.approx(0.10, abs=1e-6)    # half of heel (+0.08) to ball (-0.12)
