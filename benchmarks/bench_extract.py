"""How long reading a user's character holds Blender's main thread (Start Training, Export MJCF,
Bake and the PD check all start with it), by mesh size:

    nice -n 10 .venv/bin/python benchmarks/bench_extract.py [--levels 0,1,2] [--repeats 5]

The character is tests/ops/real_rigs.py's Mixamo-style import (65 bones, a Skin-modifier body of
7 246 vertices skinned by automatic weights); level L puts a Subdivision Surface modifier of L
levels under its Armature modifier (4x the vertices a level, weights interpolated). Printed per
level, median of ``--repeats``: vertices, ``armature_data`` (the bpy reads: rest pose, evaluated
mesh, vertex weights), ``extract_rigspec`` (all of the main thread's part: the reads, then
colliders, masses, gains and validation), and writing the job's rig.json (``RigSpec.save``
as Start Training calls it). With the load average; needs bpy. For a before/after figure, run it
with PYTHONPATH set to a worktree of the older commit, in the same session.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "tests", "ops"))


def _subdivide(body, levels: int) -> None:
    import bpy

    for m in [m for m in body.modifiers if m.type == "SUBSURF"]:
        body.modifiers.remove(m)
    if levels:
        m = body.modifiers.new("bench_subsurf", "SUBSURF")
        m.levels = levels
        with bpy.context.temp_override(object=body, active_object=body):
            bpy.ops.object.modifier_move_to_index(modifier=m.name, index=0)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--levels", default="0,1,2")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json", action="store_true", help="one JSON object instead of the table")
    args = ap.parse_args(argv)
    os.nice(10)
    import bpy

    import blender_hierneat
    from blender_hierneat.ops.props import import_options
    from blender_hierneat.ops.rig_extract import armature_data, extract_rigspec
    from real_rigs import mixamo_rig

    blender_hierneat.register()
    arm = mixamo_rig()
    ctx = bpy.context
    body = bpy.data.objects["Body"]
    options = import_options(ctx.scene.hierneat.rig)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for level in (int(x) for x in args.levels.split(",")):
            _subdivide(body, level)
            verts = len(body.evaluated_get(ctx.evaluated_depsgraph_get()).data.vertices)
            read, extract, save = [], [], []
            for _ in range(args.repeats):
                t = time.perf_counter()
                armature_data(ctx, arm, options)
                read.append(time.perf_counter() - t)
                t = time.perf_counter()
                spec, _ = extract_rigspec(ctx, arm, options)
                extract.append(time.perf_counter() - t)
                t = time.perf_counter()
                try:
                    spec.save(os.path.join(tmp, "rig.json"), indent=None, durable=False)
                except TypeError:                    # before afba2b4 (for a before/after run)
                    spec.save(os.path.join(tmp, "rig.json"))
                save.append(time.perf_counter() - t)
            rows.append({"subdivision": level, "vertices": verts, "bodies": len(spec.bodies),
                         "armature_data_s": round(statistics.median(read), 3),
                         "extract_rigspec_s": round(statistics.median(extract), 3),
                         "save_s": round(statistics.median(save), 3)})
    load = os.getloadavg()[0]
    if args.json:
        print(json.dumps({"rows": rows, "load": round(load, 2), "cores": os.cpu_count()}))
        return 0
    print(f"Mixamo-style character, median of {args.repeats}; load average {load:.2f} on {os.cpu_count()} cores")
    print(f"{'subdivision':>11} {'vertices':>9} {'bodies':>6} {'bpy reads':>10} {'extract':>8} {'rig.json':>9}")
    for r in rows:
        print(f"{r['subdivision']:>11} {r['vertices']:>9} {r['bodies']:>6} {r['armature_data_s']:>9.3f}s "
              f"{r['extract_rigspec_s']:>7.3f}s {r['save_s']:>8.3f}s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
