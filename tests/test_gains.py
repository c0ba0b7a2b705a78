"""Gains scaled to the body: kp from the load each joint carries, so characters of other sizes,
a four-segment spine or heavier legs stand under PD alone."""

import mujoco
import numpy as np
import pytest

import rig_variants
from blender_hierneat.sim.physics.mjcf import compile_model
from blender_hierneat.sim.rig.build import GAIN_TABLE, REFERENCE_LOAD, TORQUE_LIMIT, joint_loads
from blender_hierneat.sim.rig.spec import RigSpec
from conftest import DEFAULT_RIG

KIND = {"abdomen": "spine", "chest": "spine", "head": "neck", "upper_arm_l": "shoulder", "forearm_l": "elbow",
        "thigh_l": "hip", "shin_l": "knee", "foot_l": "ankle", "toes_l": "toes"}


def test_reference_loads_are_the_default_humanoids():
    """REFERENCE_LOAD is re-measured here on the committed default rig (most loaded joint per kind)."""
    spec = RigSpec.load(DEFAULT_RIG)
    loads = joint_loads(spec)
    measured = {}
    for body, kind in KIND.items():
        measured[kind] = max(measured.get(kind, 0.0), loads[body])
    assert measured == pytest.approx(REFERENCE_LOAD, rel=5e-3)


def test_the_default_humanoid_as_a_user_rig_gets_about_its_table_gains():
    """(Not the toes: the table splits the foot's share between foot and toes by volume, 0.91/0.11 kg
    where the committed rig states 0.81/0.2, so the toes' load is half the reference.)"""
    spec = rig_variants.scaled(1.75)
    for body, kind in KIND.items():
        if kind == "toes":
            continue
        assert spec.body(body).dofs[0].kp == pytest.approx(GAIN_TABLE[kind], rel=0.1), body
        assert spec.body(body).dofs[0].torque_limit == pytest.approx(TORQUE_LIMIT, rel=0.1)


def test_gains_follow_the_load_and_the_clamp_rises_only_where_needed():
    short, tall = rig_variants.scaled(1.5), rig_variants.scaled(2.1)
    for body in ("foot_l", "shin_l", "thigh_l", "abdomen"):
        ratio = joint_loads(tall)[body] / joint_loads(short)[body]
        assert ratio > 3.0                                            # 2.75x the mass, 1.4x the lever
        assert tall.body(body).dofs[0].kp / short.body(body).dofs[0].kp == pytest.approx(ratio, rel=1e-3)
    # the spine is a chain: its upper joint gets the lower joint's gain
    assert tall.body("chest").dofs[0].kp == tall.body("abdomen").dofs[0].kp
    for _, d in short.dofs:
        assert d.torque_limit == TORQUE_LIMIT and d.kv is None        # kv = 2 sqrt(kp)
    ankle = tall.body("foot_l").dofs[0]
    assert ankle.torque_limit > 1.5 * TORQUE_LIMIT
    assert f"{ankle.name} {ankle.torque_limit:.0f} Nm" in tall.notes
    assert "Torque limits raised" not in short.notes


def test_explicit_gains_are_kept():
    """A rig that states its gains (the default humanoid's generator, a rig from a RigSpec) keeps them."""
    from blender_hierneat.sim.rig.build import build_rigspec

    bones = rig_variants.default_bones()
    spec = build_rigspec(bones, rig_variants.make_default_rig().roles, name="t", gains="load", total_mass=70.0)
    ref = RigSpec.load(DEFAULT_RIG)
    assert [d.kp for _, d in spec.dofs] != [d.kp for _, d in ref.dofs]   # the generator leaves kp to the table...
    for b in bones:
        for d in b.dofs:
            d.kp = 123.0
    spec = build_rigspec(bones, ref.roles, name="t", gains="load", total_mass=70.0)
    assert {d.kp for _, d in spec.dofs} == {123.0}                          # ...and stated gains stay


def _variant(name):
    if name == "volume_masses":       # masses by bounding-box volume (feet 2.5 kg instead of 1 kg, trunk 28.5 kg)
        return rig_variants.scaled(1.75, masses="volume")
    return rig_variants.all_variants()[name]


@pytest.mark.parametrize("name", ["scaled_150cm", "scaled_210cm", "large_as_user_rig", "volume_masses"])
def test_user_rigs_step_random_targets_cleanly(name):
    """(That each stands 20 s under PD alone is tests/test_pd_check.py's.)"""
    cm = compile_model(_variant(name))
    m, d = cm.model, mujoco.MjData(cm.model)
    rng = np.random.default_rng(0)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    for step in range(int(2.0 / m.opt.timestep)):
        if step % 10 == 0:
            d.ctrl[:] = rng.uniform(cm.ctrl_lo, cm.ctrl_hi)
        mujoco.mj_step(m, d)
    assert np.all(np.isfinite(d.qpos)) and [w.number for w in d.warning] == [0] * len(d.warning)


def test_bent_knees_get_the_gain_that_holds_their_rest_torque():
    """Knees 4 cm forward of the hip-ankle line at rest hold a gravity torque; their kp is at least
    that torque / MAX_REST_SAG, and the rig stands 20 s under PD alone."""
    from blender_hierneat.sim.physics.pd_check import check_rig
    from blender_hierneat.sim.rig.build import MAX_REST_SAG, rest_torques

    spec = rig_variants.bent_knees()
    knee = spec.body("shin_l").dofs[0]
    held = rest_torques(spec)[knee.name]
    assert held > 5.0                                     # Nm: straight knees hold ~0
    assert rest_torques(rig_variants.scaled(1.75))["knee_l"] < 1.0
    assert knee.kp == pytest.approx(held / MAX_REST_SAG, rel=1e-6)
    assert knee.kp > GAIN_TABLE["knee"] * joint_loads(spec)["shin_l"] / REFERENCE_LOAD["knee"]
    r = check_rig(spec)
    assert r.stands, r.summary
