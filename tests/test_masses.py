"""Human masses by default: Winter's segment shares scaled to the total; volume for creatures."""

import copy

import numpy as np
import pytest

import rig_variants
from blender_hierneat.sim.rig.anthropometry import WINTER_SHARES, NotHumanoid, segment_kind, spec_segments
from blender_hierneat.sim.rig.build import build_rigspec
from blender_hierneat.sim.rig.spec import RigError, RigSpec
from conftest import DEFAULT_RIG


def segment_totals(spec):
    seg = spec_segments(spec).segment
    out = {}
    for b in spec.bodies:
        out[seg[b.name]] = out.get(seg[b.name], 0.0) + b.mass
    return out


@pytest.mark.parametrize("height", [1.5, 1.75, 2.1])
def test_a_user_humanoid_gets_winters_segment_shares(height):
    spec = rig_variants.scaled(height)
    totals = segment_totals(spec)
    assert sorted(totals) == sorted(["pelvis", "spine", "head_neck", "upper_arm/left", "upper_arm/right",
                                     "forearm_hand/left", "forearm_hand/right", "thigh/left", "thigh/right",
                                     "shank/left", "shank/right", "foot/left", "foot/right"])
    for s, m in totals.items():
        assert m == pytest.approx(spec.total_mass * WINTER_SHARES[segment_kind(s)], rel=1e-9), s
    assert "Winter" in spec.notes


def test_the_default_humanoid_rebuilt_as_a_user_rig_gets_its_explicit_masses_back():
    """The committed rig states Winter's masses by hand; the table, from the bones alone, gives the
    same segments (trunk chain by length: abdomen/chest within 0.4 kg; foot/toes by volume)."""
    ref = RigSpec.load(DEFAULT_RIG)
    user = rig_variants.scaled(1.75)
    for b in ref.bodies:
        tol = 0.4 if b.name in ("abdomen", "chest") else 0.1
        assert user.body(b.name).mass == pytest.approx(b.mass, abs=tol), b.name


def test_four_segment_spine_and_hands_and_fingers():
    spec = rig_variants.large_as_user_rig()
    seg = spec_segments(spec)
    assert seg.spine_chain == ["lumbar", "thorax_lower", "thorax_upper"]
    assert seg.segment["neck"] == seg.segment["head"] == "head_neck"
    assert seg.segment["clavicle_l"] == seg.segment["clavicle_r"] == "spine"
    assert seg.segment["index2_l"] == "hand/left" and seg.segment["thumb1_r"] == "hand/right"
    totals = segment_totals(spec)
    assert totals["hand/left"] == pytest.approx(0.006 * 70.0)
    chain = [spec.body(n) for n in seg.spine_chain]
    per_metre = [b.mass / b.length for b in chain]
    assert np.ptp(per_metre) < 1e-9       # the spine chain shares by length


def test_volume_option_and_a_non_humanoid_fall_back_to_volume_with_a_reason():
    bones = rig_variants._as_user_rig(rig_variants.default_bones())
    like = rig_variants.make_default_rig()
    vol = build_rigspec(copy.deepcopy(bones), like.roles, name="v", total_mass=70.0, masses="volume")
    from blender_hierneat.sim.rig.build import _collider_volume

    ratio = [b.mass / _collider_volume(b.colliders[0]) for b in vol.bodies]
    assert np.ptp(ratio) < 1e-9 * max(ratio)
    # a "creature": its feet hang straight from the pelvis (no thigh or shank)
    creature = [b for b in copy.deepcopy(bones) if not b.name.startswith(("thigh", "shin"))]
    for b in creature:
        if b.name.startswith("foot"):
            b.parent = "pelvis"
    spec = build_rigspec(creature, like.roles, name="c", total_mass=70.0)
    assert "not by the human table" in spec.notes and "foot_l" in spec.notes
    with pytest.raises(NotHumanoid):
        spec_segments(spec)
    with pytest.raises(RigError, match="unknown mass model 'bogus'"):
        build_rigspec(copy.deepcopy(bones), like.roles, name="v", total_mass=70.0, masses="bogus")


def test_a_one_armed_rig_gives_the_missing_arm_share_to_the_rest():
    bones = [b for b in rig_variants._as_user_rig(rig_variants.default_bones()) if not b.name.endswith("arm_l")]
    spec = build_rigspec(bones, rig_variants.make_default_rig().roles, name="one_arm", total_mass=70.0)
    seg = spec_segments(spec)
    assert seg.missing == ["left arm"] and "no left arm" in spec.notes
    assert spec.total_mass == pytest.approx(70.0)
    assert spec.body("thigh_l").mass == pytest.approx(70.0 * 0.100 / (1 - 0.050))


def test_single_body_segments_get_winters_centre_of_mass():
    """Thigh and shank 0.433 of their length from the proximal joint, upper arm 0.436: in the
    RigSpec and in the compiled model; the default humanoid (explicit masses) keeps its colliders'."""
    import mujoco

    from blender_hierneat.sim.physics.mjcf import compile_model

    spec = rig_variants.scaled(1.75)
    m = compile_model(spec).model
    for body, frac in (("thigh_l", 0.433), ("shin_r", 0.433), ("upper_arm_l", 0.436)):
        b = spec.body(body)
        assert b.com[1] == pytest.approx(frac * b.length, rel=1e-9)
        ipos = m.body_ipos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body)]
        assert ipos == pytest.approx(b.com, abs=1e-9)
    assert spec.body("forearm_l").com is None and spec.body("chest").com is None
    assert RigSpec.from_json(spec.to_json()) == spec
    ref = RigSpec.load(DEFAULT_RIG)
    assert all(b.com is None for b in ref.bodies) and '"com"' not in ref.to_json()
