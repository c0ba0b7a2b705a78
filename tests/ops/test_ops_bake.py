"""Baking a Trajectory onto an armature: poses, speed, scene range and fps, errors."""

import math

import numpy as np
import pytest

from ops_helpers import BPY_REASON, DEFAULT_RIG, activate, make_armature, skin_mesh

bpy = pytest.importorskip("bpy", reason=BPY_REASON)
from ops_helpers import addon, fresh_blender_file  # noqa: E402,F401 - fixtures

from blender_hierneat.ops.bake import bake_trajectory  # noqa: E402
from blender_hierneat.ops.rig_extract import extract_rigspec  # noqa: E402
from blender_hierneat.sim.rig.spec import RigSpec  # noqa: E402
from blender_hierneat.sim.util.geometry import quat_to_mat  # noqa: E402
from blender_hierneat.sim.control.trajectory import (Trajectory, TrajectoryBody, states_from_trajectory,  # noqa: E402
                                             make_continuous)


def random_trajectory(spec, frames, fps=24.0, seed=0, amplitude=0.6):
    """Smooth random motion: each body rotates about a random axis, the root drifts."""
    rng = np.random.default_rng(seed)
    t = np.arange(frames) / fps
    rotations = {}
    for body in spec.bodies:
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = amplitude * np.sin(2 * math.pi * rng.uniform(0.2, 1.0) * t + rng.uniform(0, 6))
        q = np.column_stack([np.cos(angle / 2), np.outer(np.sin(angle / 2), axis)])
        rotations[body.bone] = make_continuous(q)
    root = np.column_stack([0.3 * np.sin(t), 0.5 * t, 0.1 * np.cos(3 * t) - 0.1])
    return Trajectory(fps=fps, bodies=[TrajectoryBody(b.name, b.bone) for b in spec.bodies],
                      root=spec.bodies[0].name, root_translation=root, rotations=rotations,
                      events=[{"frame": 3, "type": "push", "force": [0, 100, 0]}])


def world_pose(obj, bone):
    m = np.array(obj.matrix_world) @ np.array(obj.pose.bones[bone].matrix)
    return m[:3, 3], m[:3, :3] / np.linalg.norm(m[:3, :3], axis=0)


def assert_pose_matches(obj, spec, traj, frame_start, frames, tol=2e-4):
    xpos, xquat = states_from_trajectory(spec, traj)
    scene = bpy.context.scene
    for f in frames:
        scene.frame_set(frame_start + f)
        for i, body in enumerate(spec.bodies):
            pos, rot = world_pose(obj, body.bone)
            assert np.allclose(pos, xpos[f, i], atol=tol), (f, body.name, pos, xpos[f, i])
            assert np.allclose(rot, quat_to_mat(xquat[f, i]), atol=tol), (f, body.name)


def test_bake_reproduces_the_trajectory_on_the_default_humanoid():
    assert bpy.ops.hierneat.add_humanoid() == {"FINISHED"}
    obj = bpy.context.active_object
    spec = RigSpec.load(DEFAULT_RIG)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, 60
    scene.render.fps, scene.render.fps_base = 24, 1.0
    traj = random_trajectory(spec, 60)
    action = bake_trajectory(obj, traj)
    assert obj.animation_data.action == action
    assert tuple(action.frame_range) == (1.0, 60.0)
    if bpy.app.version >= (4, 4, 0):
        from bpy_extras import anim_utils

        assert not hasattr(action, "fcurves") or bpy.app.version < (5, 0, 0)
        bag = anim_utils.action_get_channelbag_for_slot(action, obj.animation_data.action_slot)
        fcurves = list(bag.fcurves)
    else:
        fcurves = list(action.fcurves)
    assert len(fcurves) == 16 * 4 + 3
    assert all(len(fc.keyframe_points) == 60 for fc in fcurves)
    assert_pose_matches(obj, spec, traj, 1, [0, 1, 17, 59])


def test_bake_onto_a_scaled_rotated_armature():
    arm = make_armature(scale=0.01, rot_z=0.8, location=(1.0, 2.0, 0.0))
    skin_mesh(arm)
    activate(arm)
    spec, _ = extract_rigspec(bpy.context, arm)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 10, 40
    traj = random_trajectory(spec, 31, fps=scene.render.fps / scene.render.fps_base, seed=4)
    bake_trajectory(arm, traj)
    assert_pose_matches(arm, spec, traj, 10, [0, 5, 30])


def test_bake_resamples_to_the_scene_fps_and_stops_at_the_trajectory_end():
    assert bpy.ops.hierneat.add_humanoid() == {"FINISHED"}
    obj = bpy.context.active_object
    spec = RigSpec.load(DEFAULT_RIG)
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 25, 1.0
    scene.frame_start, scene.frame_end = 1, 100
    traj = random_trajectory(spec, 101, fps=100.0)     # 1 s at 100 fps -> 26 frames at 25 fps
    action = bake_trajectory(obj, traj)
    assert tuple(action.frame_range) == (1.0, 26.0)
    # scene frame 1 + k shows trajectory frame 4k
    sub = Trajectory(fps=25.0, bodies=traj.bodies, root=traj.root, root_translation=traj.root_translation[::4],
                     rotations={k: v[::4] for k, v in traj.rotations.items()})
    assert_pose_matches(obj, spec, sub, 1, [0, 7, 25])


def test_bake_16_bones_1000_frames_keys_every_frame_linearly_and_a_rebake_replaces_it():
    """What a long bake writes (its speed is benchmarks/bench_bake.py's figure): one key per frame
    on every channel, linear, the trajectory's own quaternions, the poses it describes."""
    from blender_hierneat.ops.bake import object_fcurves

    assert bpy.ops.hierneat.add_humanoid() == {"FINISHED"}
    obj = bpy.context.active_object
    spec = RigSpec.load(DEFAULT_RIG)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, 1000
    scene.render.fps, scene.render.fps_base = 24, 1.0
    traj = random_trajectory(spec, 1000)
    bake_trajectory(obj, traj)
    action = bake_trajectory(obj, traj)
    assert len(bpy.data.actions) == 1 and obj.animation_data.action == action   # the earlier bake replaced
    assert tuple(action.frame_range) == (1.0, 1000.0)
    curves = object_fcurves(obj)
    assert len(curves) == 16 * 4 + 3
    frames = np.arange(1, 1001, dtype=np.float32)
    for fc in curves:
        co = np.empty(2 * len(fc.keyframe_points), dtype=np.float32)
        fc.keyframe_points.foreach_get("co", co)
        assert np.array_equal(co[0::2], frames), fc.data_path
        assert {k.interpolation for k in fc.keyframe_points} == {"LINEAR"}, fc.data_path
        if fc.data_path.endswith("rotation_quaternion"):
            bone = fc.data_path.split('"')[1]
            q = make_continuous(traj.rotations[bone])
            assert np.allclose(co[1::2], q[:, fc.array_index], atol=1e-6), fc.data_path
    assert_pose_matches(obj, spec, traj, 1, [0, 1, 499, 998, 999])


def test_bake_operator_from_a_file(tmp_path):
    assert bpy.ops.hierneat.add_humanoid() == {"FINISHED"}
    obj = bpy.context.active_object
    spec = RigSpec.load(DEFAULT_RIG)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, 20
    path = tmp_path / "motion.json"
    traj = random_trajectory(spec, 20)
    traj.save(str(path))
    assert bpy.ops.hierneat.bake(filepath=str(path)) == {"FINISHED"}
    assert obj.animation_data.action is not None
    assert_pose_matches(obj, spec, Trajectory.load(str(path)), 1, [0, 19])


def test_bake_errors_are_clear_and_change_nothing(tmp_path):
    assert bpy.ops.hierneat.add_humanoid() == {"FINISHED"}
    obj = bpy.context.active_object
    spec = RigSpec.load(DEFAULT_RIG)
    traj = random_trajectory(spec, 10)
    traj.bodies[3] = TrajectoryBody("ghost", "ghost_bone")
    traj.rotations["ghost_bone"] = traj.rotations.pop(spec.bodies[3].bone)
    path = tmp_path / "bad.json"
    traj.save(str(path))
    with pytest.raises(RuntimeError, match="has no bone\\(s\\) ghost_bone"):
        bpy.ops.hierneat.bake(filepath=str(path))
    (tmp_path / "nan.json").write_text(random_trajectory(spec, 3).to_json().replace("0.0", "NaN", 1))
    with pytest.raises(RuntimeError, match="NaN is not allowed"):
        bpy.ops.hierneat.bake(filepath=str(tmp_path / "nan.json"))
    with pytest.raises(RuntimeError, match="no controller: train one"):
        bpy.ops.hierneat.bake()                      # the panel's default source: a controller, none yet
    bpy.context.scene.hierneat.playback.source = "TRAJECTORY"
    with pytest.raises(RuntimeError, match="no trajectory file given"):
        bpy.ops.hierneat.bake()
    with pytest.raises(RuntimeError, match="cannot read trajectory file"):
        bpy.ops.hierneat.bake(filepath=str(tmp_path / "missing.json"))
    assert obj.animation_data is None or obj.animation_data.action is None
    assert len(bpy.data.actions) == 0


def test_bake_when_the_root_body_has_a_merged_parent_bone():
    """Unreal-style rigs: a geometry-less 'root' bone at the floor above the pelvis."""
    from ops_helpers import BIPED

    bones = {"root": (None, (0, 0, 0), (0, 0.3, 0))}
    bones.update({k: (p or "root", h, t) for k, (p, h, t) in BIPED.items()})
    arm = make_armature(bones, scale=0.01, rot_z=-0.4)
    skin_mesh(arm, bones, skip=("root",))
    activate(arm)
    spec, _ = extract_rigspec(bpy.context, arm)
    assert spec.bodies[0].bone == "hips" and "root" not in [b.bone for b in spec.bodies]
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, 12
    traj = random_trajectory(spec, 12, fps=scene.render.fps / scene.render.fps_base, seed=9)
    bake_trajectory(arm, traj)
    assert_pose_matches(arm, spec, traj, 1, [0, 6, 11])


def test_bake_steps_keys_one_fcurve_a_step_and_ends_with_what_bake_trajectory_writes():
    """The timer's way of keying a long bake (a few F-curves a tick): nothing changes before the
    first step, one F-curve a step, the same keys as the bake in one call."""
    from blender_hierneat.ops.bake import bake_steps, object_fcurves

    assert bpy.ops.hierneat.add_humanoid() == {"FINISHED"}
    obj = bpy.context.active_object
    spec = RigSpec.load(DEFAULT_RIG)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, 50
    traj = random_trajectory(spec, 50, fps=scene.render.fps / scene.render.fps_base, seed=2)
    steps = bake_steps(obj, traj)
    assert obj.animation_data is None and len(bpy.data.actions) == 0
    count = 0
    while True:
        try:
            next(steps)
            count += 1
            assert len(object_fcurves(obj)) == count
        except StopIteration as done:
            action = done.value
            break
    assert count == 3 + 4 * len(spec.bodies) and obj.animation_data.action == action
    assert_pose_matches(obj, spec, traj, 1, [0, 25, 49])
