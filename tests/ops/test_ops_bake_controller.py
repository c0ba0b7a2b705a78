"""hierneat.bake from a controller: module toggles, pushes, an animated reach target, the frame range."""

import numpy as np
import pytest

from ops_helpers import BPY_REASON, train_controller_cli

bpy = pytest.importorskip("bpy", reason=BPY_REASON)
from ops_helpers import addon, fresh_blender_file  # noqa: E402,F401 - fixtures

from blender_hierneat.ops import playback as playback_mod  # noqa: E402
from blender_hierneat.ops.bake import object_fcurves as _fcurves  # noqa: E402
from blender_hierneat.ops.props import playback_request  # noqa: E402
from blender_hierneat.sim.control import playback as sim_playback  # noqa: E402
from blender_hierneat.sim.control.trajectory import Trajectory  # noqa: E402


@pytest.fixture(scope="module")
def controller(tmp_path_factory):
    return train_controller_cli(tmp_path_factory.mktemp("ctl"))


def _scene(frames=(1, 60), fps=30):
    assert bpy.ops.hierneat.add_humanoid() == {"FINISHED"}
    arm = bpy.context.active_object
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = frames
    scene.render.fps, scene.render.fps_base = fps, 1.0
    return arm, scene


def _animated_empty(scene, start, end, a=(0.25, -0.45, 1.25), b=(0.45, -0.3, 1.45)):
    empty = bpy.data.objects.new("Target", None)
    scene.collection.objects.link(empty)
    empty.location = a
    empty.keyframe_insert("location", frame=start)
    empty.location = b
    empty.keyframe_insert("location", frame=end)
    for fc in _fcurves(empty):
        for k in fc.keyframe_points:
            k.interpolation = "LINEAR"
    return empty


def _poses(arm, scene):
    out = []
    for f in range(scene.frame_start, scene.frame_end + 1):
        scene.frame_set(f)
        out.append([np.array(arm.matrix_world @ pb.matrix) for pb in arm.pose.bones])
    return np.array(out)


def _activate(obj):
    for o in bpy.context.view_layer.objects:
        o.select_set(False)
    obj.select_set(True)
    bpy.context.view_layer.objects.active = obj


def test_bake_from_controller_keys_the_frame_range_and_toggles_change_the_motion(controller, tmp_path):
    arm, scene = _scene()
    target = _animated_empty(scene, 1, 60)
    _activate(arm)
    pb = scene.hierneat.playback
    pb.controller_path = controller
    pb.pushes, pb.reach, pb.reach_target, pb.seed = True, True, target, 4
    saved = tmp_path / "traj.json"
    assert bpy.ops.hierneat.bake(save_trajectory=str(saved)) == {"FINISHED"}
    curves = _fcurves(arm)
    bones = {fc.data_path.split('"')[1] for fc in curves}
    assert bones == {b.name for b in arm.data.bones}
    for fc in curves:
        assert [round(k.co[0]) for k in fc.keyframe_points] == list(range(1, 61)), fc.data_path
    traj = Trajectory.load(str(saved))
    assert traj.fps == 30 and traj.frame_count >= 60
    assert any(e["type"] == "push" for e in traj.events)
    all_on = _poses(arm, scene)
    assert np.abs(all_on[-1] - all_on[0]).max() > 1e-3             # it moves

    pb.use_standing = False
    assert bpy.ops.hierneat.bake() == {"FINISHED"}
    assert len([a for a in bpy.data.actions if a.get("hierneat_baked")]) == 1   # the earlier bake was replaced
    no_standing = _poses(arm, scene)
    assert np.abs(no_standing - all_on).max() > 1e-3
    pb.use_standing, pb.pushes = True, False
    assert bpy.ops.hierneat.bake() == {"FINISHED"}
    assert np.abs(_poses(arm, scene) - all_on).max() > 1e-3          # pushes off: another motion
    pb.pushes = True
    assert bpy.ops.hierneat.bake() == {"FINISHED"}
    assert np.abs(_poses(arm, scene) - all_on).max() < 1e-6          # same settings: same motion


def test_the_reach_target_follows_the_animated_empty_at_the_control_rate(controller, monkeypatch):
    arm, scene = _scene(frames=(1, 25), fps=24)
    target = _animated_empty(scene, 1, 25, a=(0.0, -0.4, 1.2), b=(0.48, -0.4, 1.2))
    _activate(arm)
    pb = scene.hierneat.playback
    pb.controller_path, pb.reach, pb.reach_target = controller, True, target
    pb.use_posing = False
    seen = {}
    real_play = sim_playback.play

    def spy(ctl, request):
        seen.update(vars(request))
        return real_play(ctl, request)

    monkeypatch.setattr(sim_playback, "play", spy)
    scene.frame_set(7)
    assert bpy.ops.hierneat.bake() == {"FINISHED"}
    assert scene.frame_current == 7                                   # restored after sampling
    steps = int(np.ceil(25 * 50 / 24))
    tw = seen["target_world"]
    assert tw.shape == (steps, 3) and seen["seconds"] == pytest.approx(steps / 50)
    assert seen["modules"] == ("standing", "reaching") and seen["reach"] and seen["fps"] == 24
    t = np.arange(steps) / 50.0                                       # control step k starts at k/50 s
    x = np.clip(t * 24 / 24 * 0.48, 0, 0.48)                          # 0.48 m over 24 frames = 1 s
    assert np.allclose(tw[:, 0], x, atol=1e-6) and np.allclose(tw[:, 1:], [-0.4, 1.2], atol=1e-6)
    # a moved armature: the target is taken relative to it
    arm.location = (2.0, 0.0, 0.0)
    bpy.context.view_layer.update()
    assert bpy.ops.hierneat.bake() == {"FINISHED"}
    assert np.allclose(seen["target_world"][:, 0], x - 2.0, atol=1e-6)


def test_control_steps_cover_every_frame():
    for frames, fps in ((60, 30), (25, 24), (250, 24), (1, 60), (100, 29.97)):
        seconds, steps = playback_mod.control_steps(frames, fps, 50.0)
        assert steps == round(seconds * 50)
        assert int(np.floor(steps / 50 * fps + 1e-9)) >= frames


def test_toggles_become_one_playback_request():
    pb = bpy.context.scene.hierneat.playback
    pb.use_posing, pb.use_standing, pb.use_reaching = True, False, True
    pb.pushes, pb.reach, pb.seed = True, False, 7
    req = playback_request(pb)
    assert (req.modules, req.pushes, req.reach, req.seed) == (("posing", "reaching"), True, False, 7)
    pb.use_reaching = False
    assert playback_request(pb).modules == ("posing",)


def test_bad_controller_files_are_clear(tmp_path):
    _scene()
    pb = bpy.context.scene.hierneat.playback
    (tmp_path / "bad.json").write_text('{"format": "hierneat-controller/9"}')
    with pytest.raises(RuntimeError, match="unsupported controller format"):
        bpy.ops.hierneat.bake(controller=str(tmp_path / "bad.json"))
    with pytest.raises(RuntimeError, match="cannot read controller"):
        bpy.ops.hierneat.bake(controller=str(tmp_path / "missing.json"))
    pb.controller_path = "//ctl.json"
    with pytest.raises(RuntimeError, match="not saved yet"):
        bpy.ops.hierneat.bake()
    assert len(bpy.data.actions) == 0


def _follow_bake(timeout=120.0):
    """What the bake's timer does in a window (timers never fire in background mode)."""
    import time

    from blender_hierneat.ops import baking

    deadline = time.monotonic() + timeout
    while baking.running() and time.monotonic() < deadline:
        baking._tick()
        time.sleep(0.05)
    baking._tick()
    return bpy.context.window_manager.hierneat_bake


def test_bake_in_the_worker_returns_at_once_and_keys_what_this_process_would(controller, tmp_path):
    """Same scene, same seed: the worker's trajectory is the in-process one (keys equal); the
    operator returns before the controller is read (a thread reads it) and the timer does the rest."""
    from blender_hierneat.ops import baking

    arm, scene = _scene(frames=(1, 90))
    target = _animated_empty(scene, 1, 90)
    _activate(arm)
    pb = scene.hierneat.playback
    pb.controller_path = controller
    pb.pushes, pb.reach, pb.reach_target, pb.seed = True, True, target, 3
    here, there = tmp_path / "here.json", tmp_path / "there.json"
    assert bpy.ops.hierneat.bake(worker="HERE", save_trajectory=str(here)) == {"FINISHED"}
    keys_here = _poses(arm, scene)
    playback_mod._CONTROLLERS.clear()                               # not read yet when the operator returns
    assert bpy.ops.hierneat.bake(worker="WORKER", save_trajectory=str(there)) == {"FINISHED"}
    pending = baking._pending
    assert baking.running() and pending.phase == "load" and pending.job is None
    assert bpy.context.window_manager.hierneat_bake.message == "reading the controller"
    assert not bpy.ops.hierneat.bake.poll()                         # one bake at a time
    state = _follow_bake()
    assert state.state == "DONE", state.message
    assert state.percent == 100                                     # Blender 3.4's bar: a percentage
    assert "baked 90 frames of 16 bones" in state.message and "push" in state.message
    assert pending.sampler.method == "fcurves"                      # keyed Empty: no frame_set per frame
    a, b = Trajectory.load(str(here)), Trajectory.load(str(there))
    assert a.frame_count == b.frame_count == 90
    assert np.allclose(a.root_translation, b.root_translation, atol=1e-9)
    assert np.allclose(_poses(arm, scene), keys_here, atol=1e-5)
    assert pending.job.process.poll() is not None


def test_a_bake_in_the_worker_of_another_rigs_controller_fails_naming_the_bones(tmp_path):
    """Checked once the thread has read the controller: reported whole, nothing simulated or keyed."""
    from ops_helpers import make_armature, skin_mesh

    from blender_hierneat.ops import baking
    from blender_hierneat.sim.rig.files import default_controller

    arm = make_armature()
    skin_mesh(arm)
    _activate(arm)
    pb = bpy.context.scene.hierneat.playback
    pb.controller_path = default_controller()
    assert bpy.ops.hierneat.bake(worker="WORKER") == {"FINISHED"}
    state = _follow_bake(timeout=30)
    assert state.state == "FAILED" and "has no bone(s)" in state.message and "another rig?" in state.message
    assert baking._pending is None and (arm.animation_data is None or arm.animation_data.action is None)


def test_cancel_a_bake_in_the_worker_keys_nothing_and_ends_it(controller):
    """Cancelled while the worker simulates (6000 frames): the worker goes, nothing is keyed.
    How fast it goes is benchmarks/bench_ui.py's figure, not this test's."""
    import time

    from blender_hierneat.ops import baking

    arm, scene = _scene(frames=(1, 6000))
    _activate(arm)
    scene.hierneat.playback.controller_path = controller
    assert bpy.ops.hierneat.bake(worker="WORKER") == {"FINISHED"}
    deadline = time.monotonic() + 60
    while baking._pending.job is None and time.monotonic() < deadline:   # through load and sample
        baking._tick()
        time.sleep(0.02)
    job = baking._pending.job
    assert job is not None and job.process.poll() is None
    assert bpy.ops.hierneat.bake_cancel() == {"FINISHED"}
    state = _follow_bake(timeout=30)
    assert state.state == "CANCELLED" and state.message == "bake cancelled"
    assert job.process.poll() is not None
    assert arm.animation_data is None or arm.animation_data.action is None


def test_cancel_while_the_controller_is_read_starts_no_worker(controller):
    from blender_hierneat.ops import baking

    arm, scene = _scene(frames=(1, 60))
    _activate(arm)
    scene.hierneat.playback.controller_path = controller
    playback_mod._CONTROLLERS.clear()
    assert bpy.ops.hierneat.bake(worker="WORKER") == {"FINISHED"}
    pending = baking._pending
    assert bpy.ops.hierneat.bake_cancel() == {"FINISHED"}
    state = _follow_bake(timeout=30)
    assert state.state == "CANCELLED" and pending.job is None and not baking.running()


def test_a_failing_bake_worker_is_reported_whole(controller, tmp_path):
    from blender_hierneat.ops import baking

    arm, scene = _scene(frames=(1, 30))
    _activate(arm)
    scene.hierneat.playback.controller_path = controller
    fake = tmp_path / "python_that_dies"
    ver = "%d.%d" % __import__("sys").version_info[:2]
    fake.write_text(f'#!/bin/sh\ncase "$*" in *version_info*) echo {ver}; exit 0;; esac\n'
                    'echo "error: the controller went missing" >&2\nexit 2\n')
    fake.chmod(0o755)
    from blender_hierneat.ops import training

    original = training.job_preferences
    training.job_preferences = lambda context: (str(fake), 1)
    try:
        assert bpy.ops.hierneat.bake(worker="WORKER") == {"FINISHED"}
    finally:
        training.job_preferences = original
    state = _follow_bake(timeout=20)
    assert state.state == "FAILED" and "the controller went missing" in state.message
    assert not baking.running()


def test_placed_pushes_from_the_panel_reach_the_bake_and_its_report(tmp_path):
    """Two pushes placed with Add Push (frames 31 and 91): the bake applies them at those frames and
    the report says how each went; a push without a direction is refused naming it."""
    from blender_hierneat.ops import pushes
    from blender_hierneat.sim.rig.files import default_controller

    arm, scene = _scene(frames=(1, 120))
    _activate(arm)
    pb = scene.hierneat.playback
    pb.controller_path = default_controller()
    pb.use_reaching = False
    for frame, direction, force in ((31, (0.0, 1.0, 0.0), 600.0), (91, (1.0, 0.0, 0.0), 40.0)):
        scene.frame_set(frame)
        assert bpy.ops.hierneat.push_add() == {"FINISHED"}
        item = pb.scene_pushes[pb.push_index]
        item.direction, item.force, item.duration = direction, force, 0.3
    saved = tmp_path / "traj.json"
    assert bpy.ops.hierneat.bake(worker="HERE", save_trajectory=str(saved)) == {"FINISHED"}
    traj = Trajectory.load(str(saved))
    assert [(e["frame"], e["force"]) for e in traj.events if e["type"] == "push"] == \
        [(30, [0.0, 600.0, 0.0]), (90, [40.0, 0.0, 0.0])]
    scene.frame_set(35)
    assert pushes.active_pushes(scene) == [([0.0, 1.0, 0.0], 600.0)]          # drawn as an arrow now
    scene.frame_set(60)
    assert pushes.active_pushes(scene) == []
    assert len(pushes.arrow_lines([0, 0, 1], [0, 1, 0], 600.0)) == 6
    pb.scene_pushes[1].direction = (0.0, 0.0, 0.0)
    with pytest.raises(RuntimeError, match="placed push 2 \\(frame 91\\) has no direction"):
        bpy.ops.hierneat.bake(worker="HERE")
    assert bpy.ops.hierneat.push_remove() == {"FINISHED"} and len(pb.scene_pushes) == 1


def _keyed(obj, path, frames_values, interpolation=None):
    for frame, value in frames_values:
        setattr(obj, path, value)
        obj.keyframe_insert(path, frame=frame)
    if interpolation:
        for fc in _fcurves(obj):
            if fc.data_path == path:
                for k in fc.keyframe_points:
                    k.interpolation = interpolation


def _frame_set_matrices(scene, obj, frames):
    out = []
    for f in frames:
        scene.frame_set(int(f))
        out.append(np.array(obj.matrix_world))
    return np.array(out)


def test_a_keyed_target_under_keyed_parents_is_read_from_its_fcurves_as_frame_set_would():
    """Three rotation modes, delta transforms, parent inverse, scale, Bezier keys and an F-curve
    modifier: the F-curve evaluation gives frame_set's world matrices without changing the frame."""
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, 40
    objs = []
    for name in ("Root", "Mid", "Target"):
        o = bpy.data.objects.new(name, None)
        scene.collection.objects.link(o)
        objs.append(o)
    root, mid, target = objs
    root.rotation_mode = "ZXY"
    root.delta_location = (0.1, -0.2, 0.05)
    root.delta_rotation_euler = (0.0, 0.2, 0.1)
    _keyed(root, "location", [(1, (0.0, 0.0, 0.0)), (40, (1.0, 0.5, 0.2))])
    _keyed(root, "rotation_euler", [(1, (0.0, 0.0, 0.0)), (25, (0.4, -0.3, 1.2))])
    _keyed(root, "scale", [(1, (1.0, 1.0, 1.0)), (40, (1.5, 0.8, 1.2))], interpolation="LINEAR")
    mid.location, mid.rotation_mode = (0.3, 0.0, 0.1), "QUATERNION"
    mid.parent = root
    bpy.context.view_layer.update()
    mid.matrix_parent_inverse = root.matrix_world.inverted()
    mid.delta_rotation_quaternion = (0.98, 0.0, 0.199, 0.0)
    _keyed(mid, "rotation_quaternion", [(1, (1.0, 0.0, 0.0, 0.0)), (30, (0.7, 0.1, 0.7, 0.1))])
    target.parent, target.rotation_mode = mid, "AXIS_ANGLE"
    target.location = (0.0, 0.4, 0.0)
    _keyed(target, "rotation_axis_angle", [(1, (0.0, 0.0, 0.0, 1.0)), (40, (2.0, 1.0, 1.0, 0.0))])
    _keyed(target, "location", [(1, (0.0, 0.4, 0.0)), (40, (0.2, 0.6, -0.1))])
    noise = next(fc for fc in _fcurves(target) if fc.data_path == "location" and fc.array_index == 0)
    noise.modifiers.new("NOISE").strength = 0.3
    frames = np.arange(1, 41)
    scene.frame_set(7)
    sampler = playback_mod.TargetSampler(scene, target, frames)
    assert sampler.method == "fcurves" and sampler.done and scene.frame_current == 7
    world = playback_mod.fcurve_world_matrices(target, frames)
    expected = _frame_set_matrices(scene, target, frames)
    assert np.abs(world - expected).max() < 1e-5
    assert np.abs(sampler.positions - expected[:, :3, 3]).max() < 1e-5
    assert np.ptp(expected[:, 0, 3]) > 0.2                            # it does move


def test_a_constrained_target_is_sampled_with_frame_set_a_few_frames_a_step():
    """Only frame_set knows where a constraint puts it: a step samples at least one frame within its
    budget and the scene's frame is restored after each step."""
    scene = bpy.context.scene
    leader = bpy.data.objects.new("Leader", None)
    follower = bpy.data.objects.new("Follower", None)
    for o in (leader, follower):
        scene.collection.objects.link(o)
    _keyed(leader, "location", [(1, (0.0, 0.0, 1.0)), (30, (0.6, -0.3, 1.4))], interpolation="LINEAR")
    c = follower.constraints.new("COPY_LOCATION")
    c.target = leader
    frames = np.arange(1, 31)
    scene.frame_set(12)
    sampler = playback_mod.TargetSampler(scene, follower, frames)
    assert sampler.method == "frame_set" and not sampler.done
    assert sampler.step(budget_s=0.0) is False and sampler.done_count == 1 and scene.frame_current == 12
    steps = 1
    while not sampler.step(budget_s=0.0):
        steps += 1
        assert scene.frame_current == 12
    assert steps == len(frames) - 1
    expected = _frame_set_matrices(scene, leader, frames)[:, :3, 3]
    assert np.abs(sampler.positions - expected).max() < 1e-6


def test_an_undo_while_the_keys_are_written_restarts_the_keying(controller, monkeypatch):
    """Blender's objects are replaced by an undo: the key writer starts over on the next tick, the
    half-keyed action is dropped, and the keys are the whole bake's; a frame range changed after
    the click does not change what is baked."""
    from blender_hierneat.ops import baking

    arm, scene = _scene(frames=(1, 40))
    _activate(arm)
    scene.hierneat.playback.controller_path = controller
    assert bpy.ops.hierneat.bake(worker="HERE") == {"FINISHED"}
    keys_here = _poses(arm, scene)
    monkeypatch.setattr(baking, "KEY_BUDGET_S", 0.0)                  # one F-curve a tick
    assert bpy.ops.hierneat.bake(worker="WORKER") == {"FINISHED"}
    scene.frame_end = 80                                               # after the click: not baked
    pending = baking._pending
    import time

    deadline = time.monotonic() + 120
    while pending.keyer is None and baking.running() and time.monotonic() < deadline:
        baking._tick()
        time.sleep(0.02)
    assert pending.keyer is not None and baking.running()             # keying, not done
    baking._on_undo()
    assert pending.keyer is None
    state = _follow_bake()
    assert state.state == "DONE" and "baked 40 frames" in state.message, state.message
    assert len([a for a in bpy.data.actions if a.get("hierneat_baked")]) == 1
    scene.frame_end = 40
    assert np.allclose(_poses(arm, scene), keys_here, atol=1e-5)


def test_a_target_removed_while_it_is_sampled_is_named_not_a_crash():
    scene = bpy.context.scene
    leader = bpy.data.objects.new("Leader", None)
    follower = bpy.data.objects.new("Follower", None)
    for o in (leader, follower):
        scene.collection.objects.link(o)
    _keyed(leader, "location", [(1, (0.0, 0.0, 1.0)), (30, (0.6, -0.3, 1.4))])
    follower.constraints.new("COPY_LOCATION").target = leader
    sampler = playback_mod.TargetSampler(scene, follower, np.arange(1, 31))
    assert sampler.step(budget_s=0.0) is False
    bpy.data.objects.remove(follower)
    with pytest.raises(ValueError, match="the reach target 'Follower' or the scene .* is gone"):
        sampler.step()
