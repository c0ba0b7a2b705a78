"""The PD-alone check as a report: what stands, and for what does not, what fails first and why."""

import json
import subprocess
import sys

import numpy as np
import pytest

import rig_variants
from blender_hierneat.sim.physics.mjcf import _build, compile_model
from blender_hierneat.sim.physics.pd_check import RigCheck, check_rig, convex_hull, polygon_margin
from conftest import DEFAULT_RIG, ROOT

VARIANTS = ("humanoid16", "humanoid_large", "scaled_150cm", "scaled_210cm", "large_as_user_rig", "overlapping",
            "bad_feet", "volume_masses")


@pytest.fixture(scope="module")
def reports():
    specs = dict(rig_variants.all_variants(), volume_masses=rig_variants.scaled(1.75, masses="volume"))
    return {name: check_rig(spec) for name, spec in specs.items()}


@pytest.mark.parametrize("name", VARIANTS)
def test_every_test_character_stands_20s_under_pd_alone(reports, name):
    r = reports[name]
    assert r.stands and r.upright_s == 20.0 and r.warnings == {} and r.failure is None, r.summary
    assert r.summary == "stands 20 s under PD alone"
    assert r.com_margin_m > 0.03                      # the COM well inside the feet at rest
    assert sum(row.mass for row in r.masses) == pytest.approx(r.total_mass_kg, abs=1e-3)
    assert r.bodies == len(r.masses)


def test_report_lists_bodies_dofs_masses_and_excluded_pairs(reports):
    r = reports["overlapping"]
    assert (r.bodies, r.dofs) == (16, 31)
    assert {(p.body1, p.body2) for p in r.excluded_pairs} == {("thigh_l", "thigh_r"), ("pelvis", "forearm_l"),
                                                              ("pelvis", "forearm_r")}
    thigh = next(row for row in r.masses if row.body == "thigh_l")
    assert thigh.segment == "thigh/left" and thigh.share == pytest.approx(0.100, abs=1e-4)
    text = r.text()
    assert "thigh_l - thigh_r" in text and "thigh/left" in text and text.endswith("stands 20 s under PD alone")
    d = json.loads(json.dumps(r.to_dict()))           # plain data
    assert d["summary"] == r.summary and d["excluded_pairs"][0]["body1"] == "pelvis"


def test_colliders_in_contact_at_rest_are_named():
    spec = rig_variants.overlapping()
    cm = compile_model(spec)
    offset = float(cm.model.key_qpos[0][2] - spec.bodies[0].pos[2])
    plain = compile_model(spec, xml=_build(spec, cm.settings, root_z_offset=offset, with_meshes=False))
    r = check_rig(spec, cm=plain)                     # the model without the rest-overlap excludes
    assert not r.stands and r.failure == "overlapping colliders"
    assert "thigh_l - thigh_r" in r.cause and "forearm_l - pelvis" in r.cause


def test_centre_of_mass_in_front_of_the_feet():
    r = check_rig(rig_variants.feet_behind())
    assert not r.stands and r.failure == "centre of mass outside the support polygon"
    assert r.com_margin_m < 0 and r.upright_s < 20.0


def test_a_joint_that_gives_way_is_named():
    """The 2.1 m, 121 kg character with the default humanoid's fixed gains (no load scaling): the
    trunk buckles at the lower spine joint."""
    r = check_rig(rig_variants.scaled(2.1, gains="table"))
    assert not r.stands and r.failure == "a joint gives way"
    assert r.cause.startswith("joint 'abdomen_")
    assert "gain is too low" in r.cause
    assert r.upright_s < 5.0


def test_support_polygon_geometry():
    hull = convex_hull(np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.5]]))
    assert len(hull) == 4
    assert polygon_margin(hull, np.array([0.5, 0.5])) == pytest.approx(0.5)
    assert polygon_margin(hull, np.array([1.2, 0.5])) == pytest.approx(-0.2)


def test_check_rig_cli(tmp_path):
    out = tmp_path / "report.json"
    r = subprocess.run([sys.executable, "-m", "blender_hierneat.sim", "check-rig", "--rig", DEFAULT_RIG,
                        "--seconds", "2", "--json", str(out)], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "humanoid16: 16 bodies, 31 DoFs" in r.stdout and "stands 2 s under PD alone" in r.stdout
    assert json.loads(out.read_text())["stands"] is True
    assert RigCheck.__dataclass_fields__.keys() <= json.loads(out.read_text()).keys()


def test_feet_without_a_support_polygon_are_named_without_a_bogus_distance():
    """Round feet (a ball each: an upright capsule 0.2 mm long; the toes' balls smaller, above the floor): only two
    points touch at rest, so there is no polygon to measure the COM against, and the report says so
    (it used to print 'inf cm outside the polygon', then '-100.0 cm inside')."""
    import dataclasses

    from blender_hierneat.sim.rig.spec import RigSpec
    from blender_hierneat.sim.util.geometry import forward_kinematics

    spec = RigSpec.load(DEFAULT_RIG)
    r = spec.roles
    _, xquat = forward_kinematics(spec.bodies)
    for b, q in zip(spec.bodies, xquat):
        if b.name in (r.left_foot, r.right_foot, r.left_toes, r.right_toes):
            radius = 0.05 if b.name in (r.left_foot, r.right_foot) else 0.02
            upright = (float(q[0]), -float(q[1]), -float(q[2]), -float(q[3]))   # the capsule's axis: world z
            b.colliders = [dataclasses.replace(b.colliders[0], type="capsule", size=(radius, 1e-4), quat=upright)]
    check = check_rig(spec.validate(), seconds=20.0)
    assert not check.stands and check.failure == "no support polygon"
    assert check.com_margin_m is None
    text = check.text()
    assert "no support polygon at rest" in text and "inf" not in text and "-100" not in text
    assert json.loads(json.dumps(check.to_dict()))["com_margin_m"] is None


def test_polygon_reach_is_the_distance_to_the_edge_along_a_direction():
    from blender_hierneat.sim.physics.pd_check import polygon_reach

    box = convex_hull(np.array([[-0.1, -0.2], [0.1, -0.2], [0.1, 0.1], [-0.1, 0.1]]))
    p = np.zeros(2)
    assert polygon_reach(box, p, np.array([1.0, 0.0])) == pytest.approx(0.1)
    assert polygon_reach(box, p, np.array([0.0, -3.0])) == pytest.approx(0.2)      # any length of direction
    assert polygon_reach(box, p, np.array([0.0, 1.0])) == pytest.approx(0.1)
    assert polygon_reach(box, p, np.array([1.0, 1.0])) == pytest.approx(0.1 * np.sqrt(2))   # the corner
    assert polygon_reach(box, np.array([0.05, 0.0]), np.array([1.0, 0.0])) == pytest.approx(0.05)


def test_the_default_rig_stands_on_a_polygon_around_its_centre_of_mass():
    from blender_hierneat.sim.physics.pd_check import polygon_reach, rest_support
    from blender_hierneat.sim.rig.spec import RigSpec

    hull, com = rest_support(compile_model(RigSpec.load(DEFAULT_RIG)))
    assert len(hull) >= 4 and polygon_margin(hull, com[:2]) > 0.05 and 0.8 < com[2] < 1.2
    front, back = polygon_reach(hull, com[:2], np.array([0.0, -1.0])), polygon_reach(hull, com[:2], np.array([0.0, 1.0]))
    assert front > back > 0.0     # it faces -y: the toes are in front of the centre of mass, the heels close behind
