"""Time hierneat's bake of the default humanoid (16 bones) over 1000 frames, with bpy from PyPI.

    python benchmarks/bench_bake.py [--frames 1000] [--repeat 5] [--controller C.json]

Prints the best and median wall time of ``ops.bake.bake_trajectory`` (target <= 0.2 s).
With ``--controller``: also ``hierneat.bake`` from that controller over the same
frames at 24 fps with pushes and an animated Empty as reach target, split into
sampling the target, simulating (``sim.control.playback.play``) and keying.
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
        ctl_line = _bench_controller(bpy, obj, args) if args.controller else None
    finally:
        blender_hierneat.unregister()
    print(f"bake {len(spec.bodies)} bones x {args.frames} frames (Blender {bpy.app.version_string}): "
          f"best {min(times) * 1000:.1f} ms, median {statistics.median(times) * 1000:.1f} ms "
          f"over {args.repeat} runs (target <= 200 ms)")
    if ctl_line:
        print(ctl_line)
    return 0


def _bench_controller(bpy, obj, args) -> str:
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
        bpy.ops.hierneat.bake()
        total = time.perf_counter() - t0
    finally:
        playback_mod.sample_world_positions, sim_playback.play, bake_mod.bake_trajectory = \
            real_sample, real_play, real_bake
    parts = ", ".join(f"{k} {v * 1000:.0f} ms" for k, v in timing.items())
    return (f"hierneat.bake from a controller, {args.frames} frames at 24 fps ({args.frames / 24:.1f} s, pushes, "
            f"animated reach target): {total * 1000:.0f} ms ({parts})")


if __name__ == "__main__":
    raise SystemExit(main())
