"""Headless pipeline: build or open a scene, export the rig, train, bake, save, export, render.

Through a Blender binary (3.4 or later; the file is opened by Blender)::

    blender -b scene.blend --python-exit-code 1 --python <install dir>/blender_hierneat/headless.py -- ARGS

With bpy from PyPI (this script opens the file itself)::

    python blender_hierneat/headless.py [--blend scene.blend] ARGS

Steps, each optional, run in this order:

  --add-humanoid              the default 16-body humanoid (into an empty scene unless a .blend is open)
  --add-target X Y Z [X Y Z]  an Empty "Target" there (moving to the second point over the frame range),
                              used as the reach target
  --export-rig R.json|M.xml   the active armature as a RigSpec (.json) or MuJoCo model (.xml); prints the
                              export report (bodies, DoFs, merged bones, masses, PD-alone check)
  --train                     evolve a controller (--modules --population --generations --seed --baseline
                              --workers --settings); the worker runs as a subprocess, progress is printed
  --controller C.json         use this controller instead of training
  --bake                      simulate the controller over the frame range (--frames START END, --fps,
                              --pushes, --reach, --target-object NAME, --seed, --modules-on) and key it;
                              or --trajectory T.json to bake a trajectory file
  --save OUT.blend
  --export OUT.glb|OUT.fbx    repeatable
  --render OUT.png            a filmstrip of a few frames of the result (Workbench, no GPU needed)

Exit code 0 on success; otherwise one line ``headless: error: ...`` on stderr and 1
(2 for bad arguments). Extra import folders (mujoco, neat-python, numpy for a
Blender whose Python lacks them) come from the environment variable
HIERNEAT_PYTHONPATH (os.pathsep-separated); Blender itself ignores PYTHONPATH.
"""

import argparse
import importlib
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))


def _fix_sys_path() -> None:
    # `python blender_hierneat/headless.py` puts the package folder itself first on sys.path,
    # where ops/ and sim/ would shadow top-level modules of those names.
    if sys.path and os.path.abspath(sys.path[0] or os.getcwd()) == HERE:
        sys.path.pop(0)
    extra = [p for p in os.environ.get("HIERNEAT_PYTHONPATH", "").split(os.pathsep) if p]
    for p in reversed(extra):
        if p not in sys.path:
            sys.path.insert(0, p)


class HeadlessError(Exception):
    """A step failed; the message is the one line the user sees."""


def script_args(argv: list) -> list:
    """The arguments meant for this script: after ``--`` (Blender binary), else after the script."""
    if "--" in argv:
        return argv[argv.index("--") + 1:]
    import bpy

    return [] if getattr(bpy.app, "binary_path", "") else argv[1:]


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="headless.py", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--blend", help="open this .blend first (bpy from PyPI; a Blender binary opens it itself)")
    ap.add_argument("--add-humanoid", action="store_true", help="add the default humanoid")
    ap.add_argument("--rig-file", default="", help="RigSpec JSON for --add-humanoid (default: humanoid16)")
    ap.add_argument("--add-target", type=float, nargs="+", metavar="X Y Z",
                    help="add an Empty at X Y Z (world metres); 6 numbers: it moves from the first point to the "
                         "second over the frame range; it becomes the reach target (implies --reach)")
    ap.add_argument("--armature", help="name of the armature to use (default: the active one, else the only one)")
    ap.add_argument("--export-rig", metavar="PATH", help="write the rig: .json RigSpec or .xml MJCF")
    g = ap.add_argument_group("training")
    g.add_argument("--train", action="store_true", help="evolve a controller")
    g.add_argument("--modules", help="modules to evolve, in order (default: --settings', else posing,standing,"
                                     "reaching)")
    g.add_argument("--population", type=int, help="default: --settings', else the trainer's (100)")
    g.add_argument("--generations", type=int, default=0, help="per module; 0: the budgets of --settings or the "
                                                              "trainer's")
    g.add_argument("--seed", type=int, help="default: --settings', else 1")
    g.add_argument("--baseline", action="store_true", help="one network for the last module's task")
    g.add_argument("--workers", type=int, default=0, help="simulation threads (0: all cores but one)")
    g.add_argument("--settings", help="JSON of TrainSettings overrides")
    g.add_argument("--interpreter", default="", help="Python for the worker (default: Blender's)")
    g.add_argument("--jobs-dir", default="", help="where job folders go (default: //hierneat_jobs or a temp dir)")
    g = ap.add_argument_group("playback")
    g.add_argument("--controller", help="controller JSON to bake (instead of --train)")
    g.add_argument("--trajectory", help="bake this trajectory JSON instead of simulating a controller")
    g.add_argument("--bake", action="store_true", help="bake onto the armature over the frame range")
    g.add_argument("--modules-on", help="modules switched on for playback (default: all)")
    g.add_argument("--pushes", action="store_true", help="random pushes during playback")
    g.add_argument("--reach", action="store_true", help="run the reach cycle")
    g.add_argument("--target-object", help="object whose (animated) position is the reach target")
    g.add_argument("--play-seed", type=int, default=0, help="seed of pushes and random targets")
    g.add_argument("--frames", type=int, nargs=2, metavar=("START", "END"), help="scene frame range")
    g.add_argument("--fps", type=int, help="scene frame rate")
    g = ap.add_argument_group("output")
    g.add_argument("--save", metavar="OUT.blend")
    g.add_argument("--export", metavar="OUT.glb|OUT.fbx", action="append", default=[])
    g.add_argument("--render", metavar="OUT.png")
    g.add_argument("--render-frames", type=int, default=5, help="frames in the filmstrip")
    g.add_argument("--render-size", type=int, nargs=2, default=(300, 480), metavar=("W", "H"),
                   help="pixels per frame")
    return ap


# ------------------------------------------------------------------ steps
def load_addon():
    """The add-on package, registered: the enabled extension if Blender has one, else this folder."""
    import bpy

    cls = bpy.types.Operator.bl_rna_get_subclass_py("HIERNEAT_OT_bake")
    if cls is not None and hasattr(bpy.types.Scene, "hierneat"):
        return importlib.import_module(cls.__module__.rsplit(".ops", 1)[0])
    parent, name = os.path.dirname(HERE), os.path.basename(HERE)
    if parent not in sys.path:
        sys.path.insert(0, parent)
    pkg = importlib.import_module(name)
    pkg.register()
    return pkg


def _addon_module(name: str):
    """A module of the registered add-on (``ops.rig_extract``...), whatever its package name."""
    cls = __import__("bpy").types.Operator.bl_rna_get_subclass_py("HIERNEAT_OT_bake")
    return importlib.import_module(cls.__module__.rsplit(".ops", 1)[0] + "." + name)


def call(op, what: str, **kw) -> None:
    """Run an operator; its ERROR report becomes a HeadlessError."""
    try:
        result = op(**kw)
    except RuntimeError as exc:
        raise HeadlessError(f"{what}: {_clean(str(exc))}") from None
    if "FINISHED" not in result:
        raise HeadlessError(f"{what} did not finish ({', '.join(sorted(result))})")


def _clean(text: str) -> str:
    text = text.strip()
    for prefix in ("Error: ", "Error:"):
        if text.startswith(prefix):
            text = text[len(prefix):]
    return " ".join(text.split())


def add_target(scene, coords) -> str:
    """An Empty at ``coords[:3]`` (keyed to move to ``coords[3:]`` over the frame range); returns its name."""
    import bpy

    if len(coords) not in (3, 6):
        raise HeadlessError(f"--add-target takes 3 or 6 numbers (X Y Z [X Y Z]), got {len(coords)}")
    empty = bpy.data.objects.new("Target", None)
    empty.empty_display_type, empty.empty_display_size = "SPHERE", 0.05
    scene.collection.objects.link(empty)
    empty.location = coords[:3]
    if len(coords) == 6:
        empty.keyframe_insert("location", frame=scene.frame_start)
        empty.location = coords[3:]
        empty.keyframe_insert("location", frame=scene.frame_end)
    print(f"added Empty {empty.name!r} at {tuple(coords[:3])}" +
          (f" moving to {tuple(coords[3:])}" if len(coords) == 6 else ""), flush=True)
    return empty.name


def choose_armature(name):
    import bpy

    if name:
        obj = bpy.data.objects.get(name)
        if obj is None or obj.type != "ARMATURE":
            raise HeadlessError(f"no armature named {name!r}")
    else:
        active = _addon_module("ops.rig_extract").armature_of(bpy.context.view_layer.objects.active)
        arms = [o for o in bpy.context.view_layer.objects if o.type == "ARMATURE"]
        if active is not None:
            obj = active
        elif len(arms) == 1:
            obj = arms[0]
        elif not arms:
            raise HeadlessError("the scene has no armature (use --add-humanoid or open a .blend with one)")
        else:
            raise HeadlessError(f"several armatures ({', '.join(o.name for o in arms)}); pick one with --armature")
    for o in bpy.context.view_layer.objects:
        o.select_set(False)
    obj.select_set(True)
    bpy.context.view_layer.objects.active = obj
    return obj


def fmt_time(seconds) -> str:
    if seconds is None:
        return "?"
    seconds = max(0, int(round(seconds)))
    m, s = divmod(seconds, 60)
    return f"{m // 60}:{m % 60:02d}:{s:02d}" if m >= 60 else f"{m}:{s:02d}"


def progress_lines(st) -> list[str]:
    """One line per generation event of the last poll, each from its own event: one poll can
    hold the end of one module and the start of the next, and the job status (``st``) is the
    state after all of them, so only the last line carries the overall progress and times."""
    gens = [ev for ev in st.events if ev.get("type") == "generation"]
    lines = []
    for i, ev in enumerate(gens):
        best, fmax = ev.get("best"), ev.get("fitness_max")
        line = (f"training: {ev.get('module')} generation {int(ev.get('generation', 0)) + 1}/"
                f"{ev.get('generations')} best {best:.2f}{f' of {fmax:.0f}' if fmax else ''}")
        if i == len(gens) - 1:
            line += f"  {st.progress * 100:3.0f}%  elapsed {fmt_time(st.elapsed)}, left ~{fmt_time(st.remaining)}"
        lines.append(line)
    return lines


def train(pkg, args) -> str:
    """Start the worker through hierneat.train and follow it with poll_job; returns the controller path."""
    import bpy

    training = importlib.import_module(pkg.__name__ + ".ops.training")
    jobs = importlib.import_module(pkg.__name__ + ".sim.training.jobs")
    settings_path = os.path.abspath(args.settings) if args.settings else ""
    try:   # the one request builder (as the CLI's and the panel's): options not given come from --settings
        request = jobs.train_request(modules=args.modules, baseline=args.baseline or None,
                                     population=args.population, generations=args.generations, seed=args.seed,
                                     workers=args.workers, settings_path=settings_path)
        settings = request.train_settings()
    except ValueError as exc:
        raise HeadlessError(f"training: {exc}") from None
    tr = bpy.context.scene.hierneat.training
    for m in _addon_module("sim.physics.tasks").TASKS:        # the one list of modules
        setattr(tr, f"train_{m}", m in settings.modules)
    tr.mode = "BASELINE" if settings.baseline else "HIERARCHICAL"
    tr.population, tr.generations, tr.seed = settings.population, request.generations, settings.seed
    call(bpy.ops.hierneat.train, "training", workers=request.workers, interpreter=args.interpreter,
         settings_path=settings_path, folder=os.path.abspath(args.jobs_dir) if args.jobs_dir else "")
    job = training.active_job()
    print(f"training: worker pid {job.pid}, interpreter {job.command[0]}, job folder {job.folder}", flush=True)
    try:
        while True:
            st, outcome = training.check_active_job()
            for line in progress_lines(st):
                print(line, flush=True)
            if outcome is not None:
                level, message = outcome
                if "ERROR" in level:
                    raise HeadlessError(message)
                print(message, flush=True)
                if not st.controller:
                    raise HeadlessError(message)
                return st.controller
            time.sleep(0.5)
    except KeyboardInterrupt:
        from_jobs = importlib.import_module(pkg.__name__ + ".sim.training.jobs")
        from_jobs.cancel_job(job)
        raise HeadlessError("interrupted: training cancelled") from None


def bake(pkg, args, arm, controller) -> None:
    import bpy

    scene = bpy.context.scene
    pb = scene.hierneat.playback
    if args.trajectory:
        call(bpy.ops.hierneat.bake, "bake", filepath=os.path.abspath(args.trajectory))
        return
    if not controller:
        raise HeadlessError("--bake needs a controller: --train, --controller C.json or --trajectory T.json")
    ctl_mod = importlib.import_module(pkg.__name__ + ".ops.playback")
    try:
        ctl = ctl_mod.load_controller(controller)
    except (OSError, ValueError) as exc:
        raise HeadlessError(f"controller: {exc}") from None
    on = None if not args.modules_on else [m.strip() for m in args.modules_on.split(",") if m.strip()]
    try:       # the panel's toggles are per task: a module is on when the request names it or its task
        flags = ctl.enabled_flags(on)
    except ValueError as exc:
        raise HeadlessError(f"--modules-on: {exc}") from None
    for m, flag in zip(ctl.modules, flags):
        setattr(pb, f"use_{m.task.name}", flag)
    on = [m.name for m, flag in zip(ctl.modules, flags) if flag]
    pb.pushes, pb.reach, pb.seed = args.pushes, args.reach or bool(args.target_object), args.play_seed
    pb.reach_target = None
    if args.target_object:
        target = bpy.data.objects.get(args.target_object)
        if target is None:
            raise HeadlessError(f"--target-object: no object named {args.target_object!r}")
        pb.reach_target = target
    choose_armature(arm.name)
    call(bpy.ops.hierneat.bake, "bake", controller=controller)
    print(f"baked frames {scene.frame_start}-{scene.frame_end} at {scene.render.fps / scene.render.fps_base:g} fps "
          f"onto {arm.name!r} (modules on: {', '.join(on)})", flush=True)


def save(path: str) -> None:
    import bpy

    path = os.path.abspath(path)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    try:
        bpy.ops.wm.save_as_mainfile(filepath=path, check_existing=False)
    except RuntimeError as exc:
        raise HeadlessError(f"save {path}: {_clean(str(exc))}") from None
    print(f"saved {path}", flush=True)


def export(path: str, arm) -> None:
    import bpy

    ext = os.path.splitext(path)[1].lower()
    fmt = {".glb": "GLB", ".fbx": "FBX"}.get(ext)
    if fmt is None:
        raise HeadlessError(f"--export {path}: the file name must end in .glb or .fbx")
    choose_armature(arm.name)
    call(bpy.ops.hierneat.export_animation, f"export {path}", filepath=os.path.abspath(path), format=fmt)
    print(f"exported {os.path.abspath(path)} ({os.path.getsize(path)} bytes)", flush=True)


def main(argv=None) -> int:
    _fix_sys_path()
    try:
        importlib.import_module("bpy")
    except ImportError:
        print("headless: error: bpy is not importable: run this through Blender "
              "(blender -b --python headless.py -- ...) or pip install bpy", file=sys.stderr)
        return 1
    try:
        args = build_parser().parse_args(script_args(sys.argv if argv is None else argv))
    except SystemExit as exc:
        return int(exc.code or 0)
    try:
        return run(args)
    except HeadlessError as exc:
        print(f"headless: error: {exc}", file=sys.stderr, flush=True)
        return 1
    except Exception as exc:           # a bug: still one clear line, and the traceback above it
        import traceback

        traceback.print_exc()
        print(f"headless: error: {type(exc).__name__}: {exc}", file=sys.stderr, flush=True)
        return 1


def run(args) -> int:
    import bpy

    if args.blend:
        if not os.path.isfile(args.blend):
            raise HeadlessError(f"--blend: no file {args.blend}")
        bpy.ops.wm.open_mainfile(filepath=os.path.abspath(args.blend))
    elif args.add_humanoid and not bpy.data.filepath:
        bpy.ops.wm.read_homefile(use_empty=True)
    pkg = load_addon()
    if not hasattr(bpy.types.Scene, "hierneat"):           # a factory reset unregistered it
        pkg.register()
    print(f"headless: Blender {bpy.app.version_string}, add-on {pkg.__name__}", flush=True)
    scene = bpy.context.scene
    if args.frames:
        if args.frames[1] < args.frames[0]:
            raise HeadlessError(f"--frames {args.frames[0]} {args.frames[1]}: the end is before the start")
        scene.frame_start, scene.frame_end = args.frames
    if args.fps:
        scene.render.fps, scene.render.fps_base = args.fps, 1.0
    if args.add_humanoid:
        call(bpy.ops.hierneat.add_humanoid, "add humanoid",
             **({"filepath": os.path.abspath(args.rig_file)} if args.rig_file else {}))
    if args.add_target is not None:
        args.target_object = add_target(scene, args.add_target)
    needs_arm = args.export_rig or args.train or args.bake or args.export or args.render
    arm = choose_armature(args.armature) if needs_arm else None
    if args.export_rig:
        if not args.export_rig.lower().endswith((".json", ".xml")):
            raise HeadlessError(f"--export-rig {args.export_rig}: the file name must end in .json (RigSpec) "
                                f"or .xml (MuJoCo model)")
        call(bpy.ops.hierneat.export_mjcf, "export rig", filepath=os.path.abspath(args.export_rig))
        print(f"wrote {os.path.abspath(args.export_rig)}", flush=True)
        report = importlib.import_module(pkg.__name__ + ".ops.report_panel").current_report(bpy.context)
        if report is not None:
            print("\n".join(report.lines()), flush=True)
    controller = os.path.abspath(args.controller) if args.controller else ""
    if args.controller and not os.path.isfile(controller):
        raise HeadlessError(f"--controller: no file {controller}")
    if args.train:
        controller = train(pkg, args)
        arm = choose_armature(arm.name)
    if controller:
        scene.hierneat.playback.controller_path = controller
        scene.hierneat.playback.source = "CONTROLLER"
    if args.bake:
        bake(pkg, args, arm, controller)
    if args.save:
        save(args.save)
    for path in args.export:
        export(path, arm)
    if args.render:
        render = importlib.import_module(pkg.__name__ + ".ops.render")
        try:
            path = render.render_filmstrip(bpy.context, arm, os.path.abspath(args.render),
                                           frames=args.render_frames, size=tuple(args.render_size),
                                           target=scene.hierneat.playback.reach_target)
        except (RuntimeError, ValueError, OSError) as exc:
            raise HeadlessError(f"render: {_clean(str(exc))}") from None
        print(f"rendered {path}", flush=True)
    return 0


def leave(code: int) -> None:
    """End the process with ``code``.

    sys.exit, not a return: Debian's Blender 3.4.1 segfaults at exit after a script that imported
    multiprocessing unless the script ends this way. bpy 4.2 from PyPI (a module, not a Blender
    binary) segfaults in its own teardown after registering add-ons, so there every job is stopped
    and the streams flushed first, and the process leaves without the teardown."""
    try:
        import bpy
    except ImportError:
        sys.exit(code)
    if not getattr(bpy.app, "binary_path", "") and bpy.app.version < (4, 4, 0):
        jobs = [m for name, m in list(sys.modules.items()) if name.endswith(".sim.training.jobs")]
        for mod in jobs:
            mod.terminate_all()
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":
    leave(main())
