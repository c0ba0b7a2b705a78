"""Time hierneat's bake of the default humanoid (16 bones) over 1000 frames, with bpy from PyPI.

    nice -n 10 python benchmarks/bench_bake.py [--frames 1000] [--repeat 5] [--controller C.json]

Prints the best and median wall time of ``ops.bake.bake_trajectory`` (target <= 0.2 s on an idle
machine), the load average, and a ratio measured in the same run: the same keys written with
``keyframe_insert`` (Blender's per-key API) over ``--baseline-frames`` frames, scaled to the
frame count, divided by our time (how many times faster; it does not depend on the load).
With ``--controller``: also ``hierneat.bake`` from that controller over the same
frames at 24 fps with pushes and an animated Empty as reach target, split into
sampling the target, simulating (``sim.control.playback.play``) and keying; and the same bake
in the worker (what a window does), with the longest main-thread call of each phase (the
operator, each timer tick) for an F-curve-keyed target and for a constraint-driven one.
"""

import argparse
import math
import os
import statistics
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--baseline-frames", type=int, default=100,
                    help="frames keyed with keyframe_insert for the in-run baseline")
    ap.add_argument("--controller", help="also time a bake from this controller")
    args = ap.parse_args(argv)

    import bpy
    import numpy as np

    import blender_hierneat
    from blender_hierneat.ops.bake import bake_trajectory
    from blender_hierneat.sim.rig.spec import RigSpec
    from blender_hierneat.sim.rig.files import find_rig
    from blender_hierneat.sim.control.trajectory import Trajectory, TrajectoryBody

    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    blender_hierneat.register()
    try:
        bpy.ops.hierneat.add_humanoid()
        obj = bpy.context.active_object
        spec = RigSpec.load(find_rig())
        scene = bpy.context.scene
        scene.frame_start, scene.frame_end = 1, args.frames
        t = np.arange(args.frames) / 24.0
        rotations = {}
        for k, body in enumerate(spec.bodies):
            angle = 0.5 * np.sin(2 * math.pi * (0.3 + 0.05 * k) * t)
            rotations[body.bone] = np.column_stack([np.cos(angle / 2), np.sin(angle / 2), 0 * t, 0 * t])
        traj = Trajectory(fps=24.0, bodies=[TrajectoryBody(b.name, b.bone) for b in spec.bodies],
                          root=spec.bodies[0].name, root_translation=np.column_stack([0 * t, t, 0 * t]),
                          rotations=rotations)
        bake_trajectory(obj, traj)      # warm-up
        times = []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            bake_trajectory(obj, traj)
            times.append(time.perf_counter() - t0)
        baseline = _keyframe_insert_seconds(bpy, obj, traj, args.baseline_frames) * args.frames / args.baseline_frames
        ctl_lines = _bench_controller(bpy, obj, args) if args.controller else []
    finally:
        blender_hierneat.unregister()
    best = min(times)
    print(f"bake {len(spec.bodies)} bones x {args.frames} frames (Blender {bpy.app.version_string}): "
          f"best {best * 1000:.1f} ms, median {statistics.median(times) * 1000:.1f} ms "
          f"over {args.repeat} runs (target <= 200 ms idle); load average {os.getloadavg()[0]:.2f} "
          f"on {os.cpu_count()} cores")
    print(f"same run, keyframe_insert of the same keys ({args.baseline_frames} frames, scaled to {args.frames}): "
          f"{baseline * 1000:.0f} ms -> ours is {baseline / best:.0f}x faster")
    for line in ctl_lines:
        print(line)
    return 0


def _keyframe_insert_seconds(bpy, obj, traj, frames: int) -> float:
    """Wall time to key ``frames`` frames of ``traj`` onto ``obj`` with ``keyframe_insert`` (the
    per-key API), the same channels the bake writes (rotation of every body, root location)."""
    import time as _time

    obj.animation_data_clear()
    pose = obj.pose
    bones = [pose.bones[b.bone] for b in traj.bodies]
    root = pose.bones[traj.root_bone]
    for pb in bones:
        pb.rotation_mode = "QUATERNION"
    t0 = _time.perf_counter()
    for f in range(frames):
        for pb, body in zip(bones, traj.bodies):
            pb.rotation_quaternion = traj.rotations[body.bone][f]
            pb.keyframe_insert("rotation_quaternion", frame=f + 1)
        root.location = traj.root_translation[f]
        root.keyframe_insert("location", frame=f + 1)
    return _time.perf_counter() - t0


def _bench_controller(bpy, obj, args) -> list:
    from blender_hierneat.ops import bake as bake_mod
    from blender_hierneat.ops import playback as playback_mod
    from blender_hierneat.sim.control import playback as sim_playback

    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 24, 1.0
    empty = bpy.data.objects.new("Target", None)
    scene.collection.objects.link(empty)
    empty.location = (-0.3, -0.4, 1.3)
    empty.keyframe_insert("location", frame=scene.frame_start)
    empty.location = (-0.15, -0.45, 1.5)
    empty.keyframe_insert("location", frame=scene.frame_end)
    follower = bpy.data.objects.new("Follower", None)        # only frame_set knows where it is
    scene.collection.objects.link(follower)
    follower.constraints.new("COPY_LOCATION").target = empty
    pb = scene.hierneat.playback
    pb.controller_path, pb.pushes, pb.reach, pb.reach_target = os.path.abspath(args.controller), True, True, empty
    timing = {}
    real_sample, real_play, real_bake = (playback_mod.sample_world_positions, sim_playback.play,
                                         bake_mod.bake_trajectory)

    def timed(name, fn):
        def wrapper(*a, **kw):
            t0 = time.perf_counter()
            try:
                return fn(*a, **kw)
            finally:
                timing[name] = timing.get(name, 0.0) + time.perf_counter() - t0
        return wrapper

    playback_mod.sample_world_positions = timed("sample target", real_sample)
    sim_playback.play = timed("simulate", real_play)
    bake_mod.bake_trajectory = timed("key", real_bake)
    try:
        bpy.context.view_layer.objects.active = obj
        playback_mod.load_controller(pb.controller_path)            # warm: parse once, as the panel does
        t0 = time.perf_counter()
        bpy.ops.hierneat.bake(worker="HERE")
        total = time.perf_counter() - t0
    finally:
        playback_mod.sample_world_positions, sim_playback.play, bake_mod.bake_trajectory = \
            real_sample, real_play, real_bake
    parts = ", ".join(f"{k} {v * 1000:.0f} ms" for k, v in timing.items())
    lines = [f"hierneat.bake from a controller in this process, {args.frames} frames at 24 fps "
             f"({args.frames / 24:.1f} s, pushes, animated reach target): {total * 1000:.0f} ms ({parts})"]
    # what all frames through frame_set at once cost (the old main-thread call for a constrained target)
    at, frames = playback_mod.target_frames(scene.frame_start, 24.0, int(args.frames * 50 / 24), 50.0)
    t0 = time.perf_counter()
    playback_mod.TargetSampler(scene, follower, frames).step()
    all_at_once = time.perf_counter() - t0
    for target in (empty, follower):
        pb.reach_target = target
        longest, method, wall = _worker_bake_main_thread(bpy, pb)
        lines.append(f"hierneat.bake in the worker, target {target.name!r} ({method}): longest main-thread call "
                     "per phase, wall (its CPU time, which the load does not inflate): "
                     + ", ".join(f"{k} {w * 1000:.0f} ({c * 1000:.0f}) ms" for k, (w, c) in longest.items())
                     + f"; {wall:.1f} s to the keys")
    lines.append(f"same run: the constrained target through frame_set in one call (before): "
                 f"{all_at_once * 1000:.0f} ms for {len(frames)} frames")
    return lines


def _worker_bake_main_thread(bpy, pb) -> tuple:
    """A worker bake driven as the window's timer drives it: the longest main-thread call per
    phase (the operator, then each tick by the phase it ran in), the sampling method, wall seconds."""
    from blender_hierneat.ops import baking
    from blender_hierneat.ops import playback as playback_mod

    playback_mod._CONTROLLERS.clear()               # read in the thread, as on the first bake
    longest: dict = {}                              # phase -> (wall s, main-thread CPU s) of its longest call

    def record(phase, wall, cpu):
        w, c = longest.get(phase, (0.0, 0.0))
        longest[phase] = (max(w, wall), max(c, cpu))

    t_start, c_start = time.perf_counter(), time.thread_time()
    bpy.ops.hierneat.bake(worker="WORKER")
    record("operator", time.perf_counter() - t_start, time.thread_time() - c_start)
    p = baking._pending
    while baking.running():
        phase = p.phase
        t0, c0 = time.perf_counter(), time.thread_time()
        baking._tick()
        record("key" if not baking.running() else phase, time.perf_counter() - t0, time.thread_time() - c0)
        time.sleep(baking.POLL_SECONDS)
    state = bpy.context.window_manager.hierneat_bake
    if state.state != "DONE":
        raise RuntimeError(f"the worker bake ended {state.state}: {state.message}")
    return longest, p.sampler.method if p.sampler else "none", time.perf_counter() - t_start


if __name__ == "__main__":
    raise SystemExit(main())
