"""Any character: every test rig exported with default options, checked under PD alone, then
trained a little (posing + standing) and measured, next to the default humanoid.

    nice -n 10 .venv/bin/python benchmarks/bench_rigs.py [--rigs default,rigify,mixamo,humanoid_150cm,humanoid_210cm]
        [--population 40] [--generations 12] [--trials 40] [--seed 1] [--workers 2] [--json] [--out DIR]
        [--settings FILE]

Rigs: ``default`` (the shipped humanoid16.json), ``rigify`` (Rigify's Basic Human metarig,
generated), ``mixamo`` (a Mixamo-style FBX import: rotated 90 degrees about X, scale 0.01,
centimetres, _End leaves, finger chains), ``humanoid_150cm`` / ``humanoid_210cm`` (Add
Humanoid, object scaled). All but ``default`` are built through bpy from PyPI with a
Skin-modifier body skinned by automatic weights (tests/ops/real_rigs.py) and exported by the
add-on's Export MJCF operator with default options.

For each rig: bodies, DoFs, merged bones, the PD-alone check (seconds upright of 20 s, MuJoCo
warnings), then posing and standing are trained (``--generations`` generations each at
``--population``, default training settings otherwise, stop at targets included) and standing
survival is measured as ``evaluate`` does it (``--trials`` 10 s episodes with pushes of 50-150 N
for 0.1-0.2 s every 2 s, seeds not used in training), with the rest pose held by PD alone under
the same pushes for comparison, and with the trained posing module alone (what its frozen
output does to the standing), and what the standing module shipped (target met at generation
g, or missed: the best of its checks, or a module that adds nothing because posing alone did
better on the validation episodes). Each trained controller is written to the ``--out`` folder. The
target (issue 8): every rig >= 80 % standing survival after this small training (the default
rig: 90 %). This is a benchmark script, not a test: it prints
its figures (a table, or one JSON object with --json) and sets itself to nice 10.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import tempfile
import time

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "tests", "ops"))

RIGS = ("default", "rigify", "mixamo", "humanoid_150cm", "humanoid_210cm")
TARGET = {"default": 0.90}
TARGET_OTHER = 0.80


@contextlib.contextmanager
def stdout_to_stderr():
    """Blender and Rigify print to the process's stdout (C level): keep it for the table / --json."""
    sys.stdout.flush()
    saved = os.dup(1)
    os.dup2(2, 1)
    try:
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def export_with_bpy(names: list, folder: str) -> dict:
    """name -> (RigSpec JSON path, reader warnings) for the rigs built in bpy, exported by the operator."""
    import bpy

    import blender_hierneat
    import real_rigs
    from blender_hierneat.ops.report_panel import current_report

    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    blender_hierneat.register()
    out = {}
    for name in names:
        bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
        obj = real_rigs.BUILDERS[name]()
        layer = bpy.context.view_layer
        for o in layer.objects:
            o.select_set(False)
        obj.select_set(True)
        layer.objects.active = obj
        path = os.path.join(folder, f"{name}.json")
        result = bpy.ops.hierneat.export_mjcf(filepath=path)
        if result != {"FINISHED"}:
            raise RuntimeError(f"{name}: Export MJCF returned {result}")
        out[name] = (path, current_report(bpy.context).warnings)
    return out


def train_and_measure(spec, *, population: int, generations: int, trials: int, seed: int, workers: int,
                      events_path: str, controller_path: str = "", settings_path: str = "") -> dict:
    """Posing + standing trained on ``spec`` (the controller written to ``controller_path`` if given;
    ``settings_path``: a TrainSettings overrides file, as for ``train --settings``); standing
    survival as ``evaluate`` measures it, with both modules and with posing alone."""
    from blender_hierneat.sim.control.playback import controller_network, standing_figures
    from blender_hierneat.sim.physics.episodes import EpisodeRunner
    from blender_hierneat.sim.training.events import EventLog, target_summary
    from blender_hierneat.sim.training.jobs import train_request
    from blender_hierneat.sim.training.trainer import Trainer

    settings = train_request(modules=["posing", "standing"], population=population, seed=seed,
                             generations=generations, settings_path=settings_path).train_settings()
    t0 = time.perf_counter()
    events = EventLog(events_path, progress=False)
    try:
        ctl = Trainer(spec, settings, workers=workers, events=events).run()
    finally:
        events.close()
    ran: dict = {}                      # generations each module ran (stop at targets may end one early)
    verdicts: dict = {}                 # and what it shipped: met, or missed (its best check, or adds nothing)
    with open(events_path, encoding="utf-8") as fh:
        for line in fh:
            ev = json.loads(line)
            if ev["type"] == "module_done":
                ran[ev["module"]] = ev["generations_run"]
                if "target_met" in ev:
                    verdicts[ev["module"]] = target_summary(ev)
    train_s = time.perf_counter() - t0
    if controller_path:
        ctl.save(controller_path)
    runner = EpisodeRunner(ctl.compiled_model(), ctl.layout, nthread=workers)
    net = controller_network(ctl, ["posing", "standing"], copies=trials)
    task = next(m.task for m in ctl.modules if m.task.name == "standing")
    seeds = [12345 + 1000 * i + 1 for i in range(trials)]       # evaluate's standing seeds (seed 12345)
    figures = standing_figures(runner, net, task, seeds, seconds=10.0, pd_baseline=True)
    posing = standing_figures(runner, controller_network(ctl, ["posing"], copies=trials), task, seeds, seconds=10.0,
                              pd_baseline=False)       # what the frozen posing module alone does under the pushes
    return {"train_s": round(train_s, 1), "generations_run": ran, "verdicts": verdicts, **figures,
            "posing_only_standing_survival": posing["standing_survival"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rigs", default=",".join(RIGS))
    ap.add_argument("--population", type=int, default=40)
    ap.add_argument("--generations", type=int, default=12, help="generations per module (posing, standing)")
    ap.add_argument("--trials", type=int, default=40, help="10 s pushed episodes per rig (one is 2.5 points)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    ap.add_argument("--out", default="", help="folder for the exported rigs (default: a temporary one)")
    ap.add_argument("--settings", default="", help="JSON file of TrainSettings overrides (as for train --settings)")
    args = ap.parse_args(argv)
    try:
        os.nice(max(0, 10 - os.nice(0)))      # nice 10 (not more when started under `nice -n 10`)
    except OSError:
        pass
    names = [n.strip() for n in args.rigs.split(",") if n.strip()]
    unknown = [n for n in names if n not in RIGS]
    if unknown:
        ap.error(f"unknown rig(s) {', '.join(unknown)}; rigs are {', '.join(RIGS)}")
    if args.settings:
        from blender_hierneat.sim.training.jobs import train_request
        try:        # a bad settings file is one line before any rig is built
            train_request(modules=["posing", "standing"], settings_path=args.settings).train_settings()
        except (ValueError, OSError) as exc:
            ap.error(f"--settings: {exc}")
    folder = args.out or tempfile.mkdtemp(prefix="bench_rigs_")
    os.makedirs(folder, exist_ok=True)

    from blender_hierneat.sim.physics.report import export_report
    from blender_hierneat.sim.rig.files import find_rig
    from blender_hierneat.sim.rig.spec import RigSpec

    sources = {"default": (find_rig(), [])} if "default" in names else {}
    built = [n for n in names if n != "default"]
    if built:
        with stdout_to_stderr():
            sources.update(export_with_bpy(built, folder))
    rows = []
    for name in names:
        path, warnings = sources[name]
        spec = RigSpec.load(path)
        report = export_report(spec, warnings)
        row = {"rig": name, "bodies": report.bodies, "dofs": report.dofs, "merged_bones": len(report.merged),
               "height_m": round(report.height, 3), "pd_upright_s": report.pd_check["upright_s"],
               "pd_stands": report.pd_check["stands"], "pd_warnings": report.pd_check["warnings"],
               "pd_line": report.pd_line(), "rig_file": path}
        print(f"{name}: {report.headline()}; PD alone: {report.pd_line()}; training...", file=sys.stderr,
              flush=True)
        events = os.path.join(folder, f"{name}_events.jsonl")
        if os.path.exists(events):
            os.unlink(events)
        row.update(train_and_measure(spec, population=args.population, generations=args.generations,
                                     trials=args.trials, seed=args.seed, workers=args.workers,
                                     events_path=events,
                                     controller_path=os.path.join(folder, f"{name}_controller.json"),
                                     settings_path=args.settings))
        row["target"] = TARGET.get(name, TARGET_OTHER)
        row["meets_target"] = row["standing_survival"] >= row["target"]
        rows.append(row)
        print(f"{name}: standing survival {100 * row['standing_survival']:.0f} % "
              f"(PD alone {100 * row.get('pd_only_standing_survival', float('nan')):.0f} %), "
              f"trained in {row['train_s']} s", file=sys.stderr, flush=True)
    load = os.getloadavg()
    result = {"population": args.population, "generations": args.generations, "trials": args.trials,
              "seed": args.seed, "settings": args.settings, "workers": args.workers,
              "load_average": [round(x, 2) for x in load], "rigs": rows}
    if args.json:
        print(json.dumps(result, indent=1))
        return 0
    default = next((r for r in rows if r["rig"] == "default"), None)
    head = ("rig", "bodies", "DoFs", "merged", "PD upright (s)", "standing", "PD-alone standing",
            "posing module alone", "standing module", "default's", "target")
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    def pct(x):
        return "-" if x is None else f"{100 * x:.0f} %"

    for r in rows:
        cells = [r["rig"], r["bodies"], r["dofs"], r["merged_bones"], f"{r['pd_upright_s']:g}",
                 pct(r["standing_survival"]), pct(r.get("pd_only_standing_survival")),
                 pct(r.get("posing_only_standing_survival")), r.get("verdicts", {}).get("standing", "-"),
                 pct(default["standing_survival"] if default else None),
                 pct(r["target"]) + ("" if r["meets_target"] else " (missed)")]
        print("| " + " | ".join(str(c) for c in cells) + " |")
    print(f"\npopulation {args.population}, {args.generations} generations per module (posing, standing), "
          f"{args.trials} standing trials of 10 s with pushes; load average {load[0]:.2f} {load[1]:.2f} "
          f"{load[2]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
