"""Time hierneat's bake of the default humanoid (16 bones) over 1000 frames, with bpy from PyPI.

    python benchmarks/bench_bake.py [--frames 1000] [--repeat 5]

Prints the best and median wall time of ``ops.bake.bake_trajectory`` (target <= 0.2 s).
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
    args = ap.parse_args(argv)

    import bpy
    import numpy as np

    import blender_hierneat
    from blender_hierneat.ops.bake import bake_trajectory
    from blender_hierneat.sim.rig import RigSpec
    from blender_hierneat.sim.rig_files import find_rig
    from blender_hierneat.sim.trajectory import Trajectory, TrajectoryBody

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
    finally:
        blender_hierneat.unregister()
    print(f"bake {len(spec.bodies)} bones x {args.frames} frames (Blender {bpy.app.version_string}): "
          f"best {min(times) * 1000:.1f} ms, median {statistics.median(times) * 1000:.1f} ms "
          f"over {args.repeat} runs (target <= 200 ms)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
