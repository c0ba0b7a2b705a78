"""The rest pose is contact-free: in the home keyframe only feet and toes touch (the floor),
on every test character, and the pairs that overlap at rest are excluded and listed."""

import functools

import mujoco
import pytest

import rig_variants
from blender_hierneat.sim.physics.mjcf import SimSettings, _build, build_mjcf, compile_model, rest_overlaps

VARIANTS = ("humanoid16", "humanoid_large", "scaled_150cm", "scaled_210cm", "large_as_user_rig", "overlapping",
            "bad_feet")


@functools.lru_cache(maxsize=None)
def variant(name):
    return rig_variants.all_variants()[name]


def home(model):
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    mujoco.mj_forward(model, data)
    return data


def body_pairs_in_contact(model, data):
    return sorted({tuple(sorted((model.body(model.geom_bodyid[c.geom1]).name,
                                 model.body(model.geom_bodyid[c.geom2]).name))) for c in data.contact[:data.ncon]})


@pytest.mark.parametrize("name", VARIANTS)
def test_home_keyframe_has_only_foot_and_toe_floor_contacts(name):
    spec = variant(name)
    cm = compile_model(spec)
    m, d = cm.model, home(cm.model)
    r = spec.roles
    feet = {r.left_foot, r.right_foot, r.left_toes, r.right_toes}
    allowed = {tuple(sorted(("world", f))) for f in feet}
    assert set(body_pairs_in_contact(m, d)) <= allowed, body_pairs_in_contact(m, d)
    # and the feet do stand on the floor: each foot's collider is at the floor (not floating)
    floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    for foot in (r.left_foot, r.right_foot):
        g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{foot}_col0")
        assert abs(mujoco.mj_geomDistance(m, d, floor, g, 1.0, None)) < 1e-6, foot
    # no pair of character geoms is closer than the rest gap unless the pair is excluded
    excluded = {(int(s) >> 16, int(s) & 0xFFFF) for s in m.exclude_signature}
    for g1 in range(m.ngeom):
        for g2 in range(g1 + 1, m.ngeom):
            b1, b2 = sorted((int(m.geom_bodyid[g1]), int(m.geom_bodyid[g2])))
            if b1 == 0 or b1 == b2 or (b1, b2) in excluded or not (m.geom_contype[g1] and m.geom_contype[g2]):
                continue
            assert mujoco.mj_geomDistance(m, d, g1, g2, 0.01, None) > 0.0, (m.body(b1).name, m.body(b2).name)


def test_overlapping_rig_excludes_exactly_its_overlapping_pairs_and_names_them():
    spec = variant("overlapping")
    found = rest_overlaps(spec)
    pairs = {(o.body1, o.body2) for o in found}
    assert pairs == {("thigh_l", "thigh_r"), ("pelvis", "forearm_l"), ("pelvis", "forearm_r")}
    thighs = next(o for o in found if o.body1 == "thigh_l")
    assert thighs.distance == pytest.approx(-0.029, abs=0.003)    # 2 cm hip shift + bounding-box capsules
    m = compile_model(spec).model
    names = {m.exclude(i).name for i in range(m.nexclude)}
    assert {f"rest_overlap:{a}:{b}" for a, b in pairs} <= names
    # without the excludes the same rest pose has those contacts active at t = 0
    offset = float(m.key_qpos[0][2] - spec.bodies[0].pos[2])   # the same floor offset as the real model
    plain = mujoco.MjModel.from_xml_string(_build(spec, SimSettings(), root_z_offset=offset, with_meshes=False))
    assert {("thigh_l", "thigh_r"), ("forearm_l", "pelvis")} <= set(body_pairs_in_contact(plain, home(plain)))


def test_default_rig_model_has_no_extra_excludes():
    """humanoid16's nearest non-adjacent colliders are > 5 cm apart: its model (and so the
    shipped controller's MJCF hash) is what it was before rest overlaps were excluded."""
    spec = variant("humanoid16")
    assert rest_overlaps(spec) == []
    assert "rest_overlap" not in build_mjcf(spec)
