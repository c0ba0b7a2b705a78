"""The Trajectory contract (hierneat-trajectory/1) and its computation from MuJoCo states (no bpy)."""

import json
import math

import numpy as np
import pytest

from blender_hierneat.sim.rig.spec import RigSpec
from blender_hierneat.sim.util.geometry import quat_mul
from blender_hierneat.sim.control.trajectory import (TRAJECTORY_FORMAT, Trajectory, TrajectoryBody, TrajectoryError,
                                             make_continuous, states_from_trajectory, trajectory_from_states)

from conftest import DEFAULT_RIG


def _axis_angle(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.array([math.cos(angle / 2), *(math.sin(angle / 2) * axis)])


def _small(frames=3):
    q = np.tile([1.0, 0.0, 0.0, 0.0], (frames, 1))
    return Trajectory(fps=30.0, bodies=[TrajectoryBody("hips", "mixamorig:Hips"), TrajectoryBody("leg", "Leg")],
                      root="hips", root_translation=np.zeros((frames, 3)),
                      rotations={"mixamorig:Hips": q.copy(), "Leg": q.copy()},
                      events=[{"frame": 1, "type": "push", "body": "hips", "force": [0, 50.0, 0]}])


def test_json_round_trip(tmp_path):
    t = _small()
    t.rotations["Leg"][2] = _axis_angle((1, 0, 0), 0.3)
    t.root_translation[1] = (0.1, -0.2, 0.05)
    path = tmp_path / "t.json"
    t.save(str(path))
    back = Trajectory.load(str(path))
    assert back.frame_count == 3 and back.fps == 30.0 and back.root_bone == "mixamorig:Hips"
    assert np.allclose(back.rotations["Leg"], t.rotations["Leg"])
    assert np.allclose(back.root_translation, t.root_translation)
    assert back.events == t.events
    assert json.loads(path.read_text())["format"] == TRAJECTORY_FORMAT


@pytest.mark.parametrize("change, message", [
    (lambda d: d.update(format="hierneat-trajectory/9"), "unsupported trajectory format"),
    (lambda d: d.update(fps=0), "fps must be a positive number"),
    (lambda d: d.update(frame_count=4), "has 3 frames, frame_count says 4"),
    (lambda d: d["rotations"].pop("Leg"), "rotations missing for bone(s): Leg"),
    (lambda d: d["rotations"].update(Arm=d["rotations"]["Leg"]), "rotations for unknown bone(s): Arm"),
    (lambda d: d["rotations"]["Leg"][1].__setitem__(0, 2.0), "frame 1 is not a unit quaternion"),
    (lambda d: d["root_translation"][0].pop(), "root_translation must be a list of [3 numbers]"),
    (lambda d: d.update(root="nobody"), "root 'nobody' is not one of the bodies"),
    (lambda d: d["events"].append({"frame": 9, "type": "push"}), "events[1] frame 9 is outside 0..2"),
    (lambda d: d["events"].append({"frame": 0, "type": "kick"}), "events[1] type must be one of"),
    (lambda d: d.update(extra=1), "unknown field(s) in trajectory: extra"),
    (lambda d: d["bodies"].append({"name": "leg2", "bone": "Leg"}), "is driven by two bodies"),
])
def test_validation_names_the_problem(change, message):
    d = _small().to_dict()
    change(d)
    with pytest.raises(TrajectoryError) as exc:
        Trajectory.from_json(json.dumps(d))
    assert message in str(exc.value)


def test_nan_and_truncated_json_are_rejected():
    text = _small().to_json()
    with pytest.raises(TrajectoryError, match="truncated"):
        Trajectory.from_json(text[:-10])
    with pytest.raises(TrajectoryError, match="NaN is not allowed"):
        Trajectory.from_json(text.replace('"fps": 30.0', '"fps": NaN'))


def test_make_continuous_picks_the_near_hemisphere():
    q = np.array([[1, 0, 0, 0], [-0.99, -0.141, 0, 0], [0.98, 0.199, 0, 0]], float)
    c = make_continuous(q)
    assert np.all(np.sum(c[1:] * c[:-1], axis=1) > 0)
    assert np.allclose(np.abs(c), np.abs(q))


def test_from_states_recovers_mujoco_joint_angles():
    """Pose the default rig's MuJoCo model by joint angles; the trajectory's pose-bone
    rotation of each body must be the product of its hinge rotations."""
    mujoco = pytest.importorskip("mujoco")
    from blender_hierneat.sim.physics.mjcf import build_mjcf

    spec = RigSpec.load(DEFAULT_RIG)
    model = mujoco.MjModel.from_xml_string(build_mjcf(spec, with_meshes=False))
    data = mujoco.MjData(model)
    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b.name) for b in spec.bodies]
    rng = np.random.default_rng(3)
    frames = 5
    xpos = np.zeros((frames, len(ids), 3))
    xquat = np.zeros((frames, len(ids), 4))
    angles = []
    root_q = []
    root_p = []
    for f in range(frames):
        mujoco.mj_resetData(model, data)
        a = {}
        for body, dof in spec.dofs:
            lo, hi = dof.range
            a[dof.name] = rng.uniform(lo, hi)
            data.qpos[model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, dof.name)]] = a[dof.name]
        q0 = _axis_angle(rng.normal(size=3), rng.uniform(-1, 1))
        p0 = rng.normal(size=3) * 0.3 + [0, 0, 1]
        data.qpos[0:3], data.qpos[3:7] = p0, q0
        mujoco.mj_kinematics(model, data)
        xpos[f], xquat[f] = data.xpos[ids], data.xquat[ids]
        angles.append(a)
        root_q.append(quat_mul(q0, [1, 0, 0, 0]))
        root_p.append(p0)
    traj = trajectory_from_states(spec, xpos, xquat, fps=50.0, events=[{"frame": 2, "type": "fsm", "state": "reach"}])
    assert traj.frame_count == frames and traj.root == "pelvis"
    for f in range(frames):
        for body in spec.bodies[1:]:
            expected = np.array([1.0, 0, 0, 0])
            for d in body.dofs:
                expected = quat_mul(expected, _axis_angle(d.axis, angles[f][d.name]))
            got = traj.rotations[body.bone][f]
            assert min(np.abs(got - expected).max(), np.abs(got + expected).max()) < 1e-9, (f, body.name)
        # root: world rotation relative to the root's world rest orientation
        rest = np.asarray(spec.bodies[0].quat)
        got_world = quat_mul(rest, traj.rotations["pelvis"][f])
        assert min(np.abs(got_world - xquat[f, 0]).max(), np.abs(got_world + xquat[f, 0]).max()) < 1e-9
        assert np.allclose(traj.root_translation[f], root_p[f] - np.asarray(spec.bodies[0].pos), atol=1e-12)
    # and forward kinematics through the rest frames gives MuJoCo's poses back
    fk_pos, fk_quat = states_from_trajectory(spec, traj)
    assert np.allclose(fk_pos, xpos, atol=1e-9)
    assert np.all(np.abs(np.sum(fk_quat * xquat, axis=2)) > 1 - 1e-9)


def test_from_states_checks_shapes():
    spec = RigSpec.load(DEFAULT_RIG)
    n = len(spec.bodies)
    with pytest.raises(TrajectoryError, match="xpos must have shape"):
        trajectory_from_states(spec, np.zeros((2, n + 1, 3)), np.zeros((2, n + 1, 4)), 30)
    bad = np.zeros((2, n, 4))
    bad[..., 0] = 1
    bad[1, 3] = np.nan
    with pytest.raises(TrajectoryError, match="NaN"):
        trajectory_from_states(spec, np.zeros((2, n, 3)), bad, 30)
