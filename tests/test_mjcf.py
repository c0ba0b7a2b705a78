"""The MuJoCo model of every rig: compiles, steps cleanly, stands, has the parts the tasks read."""

import glob
import os
import subprocess
import sys

import mujoco
import numpy as np
import pytest

from blender_hierneat.sim.physics.layout import InputBuilder, make_layout
from blender_hierneat.sim.physics.mjcf import SENSOR_NAMES, build_mjcf, compile_model
from blender_hierneat.sim.rig.spec import RigSpec
from blender_hierneat.sim.physics.pd_check import rest_pose_stand
from conftest import DEFAULT_RIG, RIGS, ROOT

def _is_rig(path):
    with open(path, encoding="utf-8") as fh:
        return '"format": "hierneat-rig/1"' in fh.read(200)


RIG_FILES = sorted(p for p in glob.glob(os.path.join(RIGS, "*.json")) if _is_rig(p))


@pytest.fixture(scope="module")
def cm():
    return compile_model(RigSpec.load(DEFAULT_RIG))


@pytest.mark.parametrize("path", RIG_FILES, ids=os.path.basename)
def test_every_rig_steps_2s_under_random_targets_without_warnings(path):
    c = compile_model(RigSpec.load(path))
    m = c.model
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    for trial in range(3):
        mujoco.mj_resetDataKeyframe(m, d, 0)
        for step in range(int(2.0 / m.opt.timestep)):
            if step % 10 == 0:
                d.ctrl[:] = rng.uniform(c.ctrl_lo, c.ctrl_hi)
            mujoco.mj_step(m, d)
        assert np.all(np.isfinite(d.qpos))
        assert [w.number for w in d.warning] == [0] * len(d.warning), (path, trial)


def test_model_structure(cm):
    m = cm.model
    spec = cm.spec
    assert m.nu == len(spec.dofs) == 31
    assert m.njnt == 1 + 31  # free root + one hinge per DoF
    assert all(m.jnt_type[1:] == mujoco.mjtJoint.mjJNT_HINGE)
    # PD: kp, kv = 2 sqrt(kp), +-200 Nm
    for i, (_, d) in enumerate(spec.dofs):
        assert m.actuator_gainprm[i, 0] == pytest.approx(d.kp)
        assert m.actuator_biasprm[i, 1] == pytest.approx(-d.kp)
        assert m.actuator_biasprm[i, 2] == pytest.approx(-2 * np.sqrt(d.kp))
        assert tuple(m.actuator_forcerange[i]) == (-200.0, 200.0)
    toe = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "toes_l")
    assert m.jnt_stiffness[toe] == 30.0
    assert m.dof_damping[m.jnt_dofadr[toe]] > 0
    assert sum(m.body_mass) == pytest.approx(spec.total_mass)
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "home") == 0
    for name in SENSOR_NAMES:
        assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, name) >= 0


def test_no_collisions_between_parent_and_child(cm):
    m = cm.model
    pairs = {(int(m.exclude_signature[i]) >> 16, int(m.exclude_signature[i]) & 0xFFFF) for i in range(m.nexclude)}
    for b in range(2, m.nbody):
        p = int(m.body_parentid[b])
        if p > 0 and not m.body_mocapid[b] >= 0:
            assert (min(p, b), max(p, b)) in pairs


def test_home_pose_stands_on_the_floor_with_flat_feet(cm):
    m = cm.model
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    mujoco.mj_forward(m, d)
    lowest = []
    for g in range(m.ngeom):
        if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
            corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * m.geom_size[g]
            zs = (d.geom_xpos[g] + corners @ d.geom_xmat[g].reshape(3, 3).T)[:, 2]
            lowest.append(zs.min())
            # a flat sole: the four lowest corners at one height
            assert np.ptp(np.sort(zs)[:4]) < 1e-9
    assert min(lowest) == pytest.approx(0.0, abs=1e-9)
    assert d.sensordata[cm.sensor["head_pos"]][2] > 1.3


def _floor_contacts(m, d):
    floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    return np.array([d.contact.pos[i] for i in range(d.ncon) if floor in (d.contact.geom1[i], d.contact.geom2[i])])


def _hull_area(points):
    """Area of the convex hull of points' (x, y) (monotone chain, then the shoelace formula)."""
    pts = sorted(map(tuple, np.round(points[:, :2], 9)))

    def half(seq):
        h = []
        for p in seq:
            while len(h) >= 2 and np.cross(np.subtract(h[-1], h[-2]), np.subtract(p, h[-2])) <= 0:
                h.pop()
            h.append(p)
        return h[:-1]

    hull = np.array(half(pts) + half(pts[::-1]))
    x, y = hull[:, 0], hull[:, 1]
    return 0.5 * abs(np.dot(x, np.roll(y, 1)) - np.dot(y, np.roll(x, 1)))


def test_soles_touch_at_their_distinct_corners_with_the_support_polygon_of_the_boxes():
    """Sole points (the default): one contact per distinct bottom corner of the feet and toes
    boxes (the toes' back corners are the feet's front ones): 12 instead of 16, the same polygon."""
    from blender_hierneat.sim.physics.mjcf import SimSettings

    spec = RigSpec.load(DEFAULT_RIG)
    polygons = {}
    for soles in ("points", "boxes"):
        c = compile_model(spec, SimSettings(sole_contacts=soles))
        d = mujoco.MjData(c.model)
        mujoco.mj_resetDataKeyframe(c.model, d, 0)
        for _ in range(20):     # settle into the floor (contacts need penetration)
            mujoco.mj_step(c.model, d)
        pts = _floor_contacts(c.model, d)
        assert len(pts) == d.ncon     # nothing but the soles on the floor
        polygons[soles] = (len(pts), _hull_area(pts))
    assert polygons["points"][0] == 12 and polygons["boxes"][0] == 16
    assert polygons["points"][1] == pytest.approx(polygons["boxes"][1], rel=0.02)


def test_rest_pose_held_by_pd_alone_stands(cm):
    """Pinned behaviour (README): targets at the rest pose, no controller, no pushes:
    the default humanoid stays upright for the whole 20 s with the centre of mass
    drifting less than 5 cm, and no MuJoCo warning."""
    r = rest_pose_stand(cm, seconds=20.0)
    assert not r["fell"] and r["upright_s"] == 20.0
    assert r["max_com_drift_m"] < 0.05
    assert r["warnings"] == {}


def test_mjcf_cli_writes_a_model_that_compiles(tmp_path):
    out = tmp_path / "model.xml"
    r = subprocess.run([sys.executable, "-m", "blender_hierneat.sim", "mjcf", "--rig", DEFAULT_RIG, "--out", str(out)],
                       cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    m = mujoco.MjModel.from_xml_path(str(out))
    assert m.nu == 31 and m.nmesh == 16


def test_mjcf_cli_bad_rig_is_a_clear_error(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "hierneat-rig/1", "bodies": [')
    r = subprocess.run([sys.executable, "-m", "blender_hierneat.sim", "mjcf", "--rig", str(bad), "--out",
                        str(tmp_path / "m.xml")], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 2
    assert "truncated" in r.stderr
    assert not (tmp_path / "m.xml").exists()


def test_build_is_deterministic():
    spec = RigSpec.load(DEFAULT_RIG)
    assert build_mjcf(spec) == build_mjcf(spec)


def test_layout_inputs_do_not_change_when_the_character_turns(cm):
    layout = make_layout(cm.spec.dof_names)
    assert layout.n_inputs == 1 + 2 * 31 + 12 + 4 + 10
    assert layout.n_outputs == 31
    assert len(set(layout.inputs)) == layout.n_inputs
    ib = InputBuilder(cm, layout)
    m = cm.model
    rows = []
    for yaw in (0.0, 0.7, -2.0):
        d = mujoco.MjData(m)
        mujoco.mj_resetDataKeyframe(m, d, 0)
        q = np.array([np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)])
        root = d.qpos[3:7].copy()
        res = np.zeros(4)
        mujoco.mju_mulQuat(res, q, root)
        d.qpos[3:7] = res
        d.qpos[cm.dof_qpos[5]] = 0.3
        mujoco.mj_forward(m, d)
        shoulder = d.sensordata[cm.sensor["shoulder_pos"]]
        rel = np.array([0.1, -0.4, 0.05])
        target = shoulder + np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]]) @ rel
        rows.append(ib(d.qpos[None], d.qvel[None], d.sensordata[None], np.array([1.0]), target[None])[0])
    for r in rows[1:]:
        np.testing.assert_allclose(r, rows[0], atol=1e-9)
    np.testing.assert_allclose(rows[0][layout.index("target:x"):layout.index("target:z") + 1], [0.2, -0.8, 0.1],
                               atol=1e-9)


def test_hand_error_sum_integrates_near_the_target_clips_and_resets(cm):
    from blender_hierneat.sim.physics.layout import (HAND_ERROR_SCALE, HAND_ERROR_SUM_LIMIT, HAND_ERROR_SUM_RADIUS,
                                                      HAND_ERROR_SUM_SCALE)
    layout = make_layout(cm.spec.dof_names)
    ib = InputBuilder(cm, layout)
    d = mujoco.MjData(cm.model)
    mujoco.mj_resetDataKeyframe(cm.model, d, 0)
    mujoco.mj_forward(cm.model, d)
    he = [layout.index(f"hand_error:{a}") for a in "xyz"]
    hs = [layout.index(f"hand_error_sum:{a}") for a in "xyz"]
    hand = d.sensordata[cm.sensor["hand_pos"]].copy()
    args = (d.qpos[None], d.qvel[None], d.sensordata[None])
    dt = 1.0 / cm.settings.control_hz
    near = hand + np.array([0.03, -0.02, 0.01])
    state = np.zeros((1, 3))
    x1 = ib(*args, np.array([1.0]), near[None], state)[0]
    err = x1[he] / HAND_ERROR_SCALE
    assert 0.0 < np.linalg.norm(err) < HAND_ERROR_SUM_RADIUS
    np.testing.assert_allclose(x1[hs], err * dt * HAND_ERROR_SUM_SCALE, rtol=1e-12)
    x2 = ib(*args, np.array([1.0]), near[None], state)[0]
    np.testing.assert_allclose(x2[hs], 2 * err * dt * HAND_ERROR_SUM_SCALE, rtol=1e-12)
    # held long enough, each axis stops at the limit (anti-windup)
    for _ in range(int(2 * HAND_ERROR_SUM_LIMIT / (dt * np.abs(err).max())) + 2):
        x = ib(*args, np.array([1.0]), near[None], state)[0]
    big = int(np.argmax(np.abs(err)))
    assert abs(state[0, big]) == HAND_ERROR_SUM_LIMIT
    assert np.all(np.abs(state) <= HAND_ERROR_SUM_LIMIT)
    np.testing.assert_allclose(x[hs], state[0] * HAND_ERROR_SUM_SCALE)
    # a target beyond the radius adds nothing (the swing towards it does not wind the sum up)
    held = state.copy()
    far = hand + np.array([2 * HAND_ERROR_SUM_RADIUS, 0.0, 0.0])
    ib(*args, np.array([1.0]), far[None], state)
    np.testing.assert_array_equal(state, held)
    # outside a reach phase: reset, and the inputs are 0
    x = ib(*args, np.array([0.0]), near[None], state)[0]
    assert np.all(state == 0.0) and np.all(x[hs] == 0.0)
    # a caller without state gets 0
    x = ib(*args, np.array([1.0]), near[None])[0]
    assert np.all(x[hs] == 0.0) and np.any(x[he] != 0.0)
    # for a rig with twice the arm, radius and clip are twice as long
    ib2 = InputBuilder(cm, layout, reach_scale=2.0)
    mid = hand + np.array([1.5 * HAND_ERROR_SUM_RADIUS, 0.0, 0.0])
    s1, s2 = np.zeros((1, 3)), np.zeros((1, 3))
    ib(*args, np.array([1.0]), mid[None], s1)
    ib2(*args, np.array([1.0]), mid[None], s2)
    assert np.all(s1 == 0.0) and np.any(s2 != 0.0)
    for _ in range(int(4 * HAND_ERROR_SUM_LIMIT / (dt * 1.5 * HAND_ERROR_SUM_RADIUS)) + 2):
        ib2(*args, np.array([1.0]), mid[None], s2)
    assert np.abs(s2).max() == 2 * HAND_ERROR_SUM_LIMIT
