"""Training from Blender: ``hierneat.train`` / ``hierneat.train_cancel`` / ``hierneat.train_poll``,
the add-on preferences (interpreter, workers) and the job's transient state on the WindowManager.

``hierneat.train`` exports the active armature's RigSpec into a job folder
(``//hierneat_jobs/<timestamp>`` next to a saved .blend, else a temporary
folder), starts the worker (:mod:`.jobs`) and returns at once. A
``bpy.app.timers`` function calls ``hierneat.train_poll`` twice a second:
:func:`.jobs.poll_job` reads the new events, the state on
``window_manager.hierneat_job`` is updated, the sidebar redrawn, and when the
job ends its controller becomes the panel's controller and the outcome is
reported (an error as an ERROR report, which lands in the status bar and the
Info log). Timers never fire in background mode: headless code calls
:func:`check_active_job` (or the operator) itself.

No process outlives Blender: the worker's stdin is a pipe only we hold (it
stops when that closes, however Blender ends); ``atexit`` and a ``load_pre``
handler cancel running jobs too.
"""

# No `from __future__ import annotations`: Blender reads the property annotations as objects.
import os
import tempfile
import time
import traceback
from typing import Optional

import bpy
from bpy.app.handlers import persistent
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, PointerProperty, StringProperty

from ..sim.neat.genome import ControllerError
from ..sim.training import jobs
from ..sim.training.events import target_summary
from ..sim.util.jsonio import USER_ERRORS
from . import deps, preview
from .props import BLEND_RELATIVE, import_options
from .rig_extract import extract_rigspec, find_armature

STATES = (("IDLE", "Idle", ""), ("RUNNING", "Running", ""), ("DONE", "Done", ""),
          ("CANCELLED", "Cancelled", ""), ("FAILED", "Failed", ""))

_active: Optional[jobs.Job] = None          # the job the panel follows
_active_scene: str = ""                     # the scene that started it (gets its controller)
# module -> [(generation, best, fitness max)] of the followed job, each entry from its own event
# (one poll can hold one module's last generation and the next one's first)
_history: dict = {}
# module -> (target met, its verdict in a few words) of the followed job's finished modules
_targets: dict = {}
_last_redraw = 0.0
_active_armature: str = ""                  # the armature the followed job was read from (live preview)
CANCELLING_MESSAGE = "cancelling: the worker saves the best controller so far"


# ------------------------------------------------------------------ preferences (in .deps)
def default_interpreter() -> str:
    return jobs.default_interpreter(blender_binary=getattr(bpy.app, "binary_path", "") or "")


def job_preferences(context: bpy.types.Context) -> tuple[str, int]:
    """(interpreter, worker threads) from the add-on preferences, defaults where unset
    (also when the add-on was registered by a script and has no preferences entry)."""
    prefs = deps.preferences(context)
    interpreter = (prefs.interpreter.strip() if prefs is not None else "") or default_interpreter()
    workers = int(prefs.workers) if prefs is not None else 0
    if workers <= 0:
        workers = max(1, (os.cpu_count() or 2) - 1)
    return (bpy.path.abspath(interpreter) if interpreter.startswith("//") else interpreter), workers


# ------------------------------------------------------------------ transient state
class HIERNEAT_PG_job(bpy.types.PropertyGroup):
    """The followed training job, as the panel shows it (on the WindowManager: not saved)."""

    state: EnumProperty(name="State", items=STATES, default="IDLE")
    module: StringProperty(name="Module")
    module_index: IntProperty(name="Module Index")
    module_count: IntProperty(name="Modules")
    generation: IntProperty(name="Generation")
    generations: IntProperty(name="Generations")
    best: FloatProperty(name="Best Fitness", default=float("nan"))
    fitness_max: FloatProperty(name="Fitness Max", default=float("nan"))
    progress: FloatProperty(name="Progress", subtype="FACTOR", min=0.0, max=1.0)
    percent: IntProperty(name="Progress", subtype="PERCENTAGE", min=0, max=100,
                         description="Generations done over all modules")
    elapsed: FloatProperty(name="Elapsed", unit="TIME_ABSOLUTE")
    remaining: FloatProperty(name="Remaining", default=-1.0)
    message: StringProperty(name="Message")
    folder: StringProperty(name="Job Folder", subtype="DIR_PATH")
    controller: StringProperty(name="Controller", subtype="FILE_PATH")
    pid: IntProperty(name="Worker PID")
    cancelling: BoolProperty(name="Cancelling", description="Cancel was asked; the worker has not gone yet")


def active_job() -> Optional[jobs.Job]:
    return _active


def module_history() -> dict:
    """``{module: [(generation, best, fitness max)]}`` of the followed job so far."""
    return _history


def module_targets() -> dict:
    """``{module: (met, verdict)}`` of the followed job's finished modules whose targets were checked."""
    return _targets


def _record(st: jobs.JobStatus) -> None:
    for ev in st.events:
        if ev.get("type") == "generation" and ev.get("module"):
            _history.setdefault(ev["module"], []).append(
                (int(ev.get("generation", 0)) + 1, ev.get("best"), ev.get("fitness_max")))
        elif ev.get("type") == "module_done" and ev.get("module") and "target_met" in ev:
            _targets[ev["module"]] = (bool(ev["target_met"]), target_summary(ev))


def _sync(wm: bpy.types.WindowManager, job: jobs.Job, st: jobs.JobStatus) -> None:
    s = wm.hierneat_job
    s.state = st.state
    s.module = st.module
    s.module_index = st.module_index
    s.module_count = len(st.modules)
    s.generation = st.generation
    s.generations = st.generations
    s.best = float("nan") if st.best is None else float(st.best)
    s.fitness_max = float("nan") if st.fitness_max is None else float(st.fitness_max)
    s.progress = float(st.progress)
    s.percent = int(round(100 * st.progress))
    s.elapsed = float(st.elapsed)
    s.remaining = -1.0 if st.remaining is None else float(st.remaining)
    s.cancelling = job.cancel_time is not None and not st.finished
    s.message = CANCELLING_MESSAGE if s.cancelling else st.message
    s.folder = job.folder
    s.controller = st.controller or ""
    s.pid = job.pid


def blend_relative(path: str) -> str:
    """``//...`` for a path next to a saved .blend (it moves with the file), else the path as it is."""
    if bpy.data.filepath and path and not path.startswith("//"):
        try:
            return bpy.path.relpath(path)
        except ValueError:                     # another drive (Windows)
            return path
    return path


def _offer_controller(path: str) -> bool:
    """A finished job's controller becomes the scene's playback controller only if the user had
    none, or had the one an earlier job of this session set; otherwise the panel offers it
    (Use Trained Controller). Returns whether it was set."""
    scene = bpy.data.scenes.get(_active_scene) if _active_scene else None
    scene = scene or bpy.context.scene
    if scene is None or not hasattr(scene, "hierneat"):
        return False
    pb = scene.hierneat.playback
    current = bpy.path.abspath(pb.controller_path) if pb.controller_path else ""
    if current and os.path.abspath(current) not in _set_by_training:
        return False
    use_controller(scene, path)
    return True


_set_by_training: set = set()       # controller files this session's jobs put into a scene


def use_controller(scene: bpy.types.Scene, path: str) -> None:
    """Make ``path`` the scene's playback controller (kept relative to a saved .blend)."""
    _set_by_training.add(os.path.abspath(path))
    scene.hierneat.playback.controller_path = blend_relative(path)
    scene.hierneat.playback.source = "CONTROLLER"


def check_active_job(wm: Optional[bpy.types.WindowManager] = None) -> tuple[Optional[jobs.JobStatus], Optional[tuple]]:
    """Poll the followed job (:func:`.jobs.poll_job`) and update the panel state.

    Returns ``(status or None if there is no job, (report level, message) when it
    has just ended, else None)``. A finished job's controller becomes the scene's
    playback controller."""
    job = _active
    if job is None:
        return None, None
    was_finished = job.status.finished
    st = jobs.poll_job(job)
    wm = wm or bpy.context.window_manager
    _record(st)
    if wm is not None:
        _sync(wm, job, st)
    if not st.finished or was_finished:
        return st, None
    if bpy.data.filepath and _in_temp_base(job.folder):       # saved while it ran: it moves now
        move_jobs_next_to(bpy.data.filepath)
    used = _offer_controller(st.controller) if st.controller else False
    offer = "" if used or not st.controller else "; Use Trained Controller in the panel to play it"
    if st.state == jobs.DONE:
        return st, ({"INFO"}, f"training finished: {', '.join(st.modules)} -> {st.controller}{offer}")
    if st.state == jobs.CANCELLED:
        return st, ({"WARNING"}, f"training {st.message}" + (f" ({st.controller})" if st.controller else "") + offer)
    return st, ({"ERROR"}, f"training failed: {st.message}")


def _tick() -> Optional[float]:
    """The panel's timer: poll the job, report its outcome where the user sees it (status bar,
    Info log: :func:`.deps.report`; an operator called from here would keep its reports), redraw."""
    job = _active
    if job is None:
        return None
    global _last_redraw
    changed = True
    try:
        st, outcome = check_active_job()
        changed = bool(st is None or st.events or st.finished)
        if st is not None and _active is not None:
            preview.follow(bpy.context, _active, st, _active_armature)
        if outcome is not None:
            deps.report(next(iter(outcome[0])), outcome[1])
    except Exception:
        traceback.print_exc()
    # A redraw costs Blender a window composite: redraw when an event came, else once a second (elapsed time)
    now = time.monotonic()
    if changed or now - _last_redraw >= 1.0:
        _last_redraw = now
        deps.redraw_sidebars()
    jobs.forget_finished()
    if _active is not None and (not _active.status.finished or preview.busy()):   # the last preview too
        return jobs.POLL_SECONDS
    return None


def _start_timer() -> None:
    if not bpy.app.timers.is_registered(_tick):
        bpy.app.timers.register(_tick, first_interval=jobs.POLL_SECONDS, persistent=True)


# ------------------------------------------------------------------ operators
_temp_bases: list = []         # temporary job folders of unsaved files (this session's)


def _job_base_folder() -> str:
    if bpy.data.filepath:
        return bpy.path.abspath("//hierneat_jobs")
    base = tempfile.mkdtemp(prefix="hierneat_jobs_")
    _temp_bases.append(base)
    return base


def _in_temp_base(folder: str) -> bool:
    return any(os.path.dirname(os.path.abspath(folder)) == b for b in _temp_bases)


def move_jobs_next_to(blend_path: str) -> list:
    """The finished jobs of an unsaved file, moved into ``hierneat_jobs/`` next to ``blend_path``
    (the file is being saved there); scene controller paths into them follow, relative to the
    .blend. A running job moves when it ends. Returns the new folders."""
    import shutil

    dest_base = os.path.join(os.path.dirname(os.path.abspath(blend_path)), "hierneat_jobs")
    moved = []
    for base in list(_temp_bases):
        for name in sorted(os.listdir(base)) if os.path.isdir(base) else []:
            old = os.path.join(base, name)
            if any(j.folder == old and j.process.poll() is None for j in jobs.running_jobs()):
                continue
            os.makedirs(dest_base, exist_ok=True)
            new = os.path.join(dest_base, name)
            if os.path.exists(new):
                continue
            shutil.move(old, new)
            moved.append(new)
            _retarget(old, new, blend_path)
        if os.path.isdir(base) and not os.listdir(base):
            os.rmdir(base)
            _temp_bases.remove(base)
    return moved


def _retarget(old: str, new: str, blend_path: str) -> None:
    """Paths into the moved job folder ``old`` now point into ``new`` (relative to the .blend)."""
    blend_dir = os.path.dirname(os.path.abspath(blend_path))

    def follow(path: str) -> str:
        full = os.path.abspath(bpy.path.abspath(path)) if path else ""
        if full and os.path.commonpath([full, old]) == old:
            moved = os.path.join(new, os.path.relpath(full, old))
            try:
                return "//" + os.path.relpath(moved, blend_dir).replace(os.sep, "/")
            except ValueError:
                return moved
        return path

    for scene in bpy.data.scenes:
        if hasattr(scene, "hierneat"):
            pb = scene.hierneat.playback
            pb.controller_path = follow(pb.controller_path)
    for wm in bpy.data.window_managers:
        s = wm.hierneat_job
        if s.folder and os.path.abspath(s.folder) == old:
            s.folder = new
            if s.controller:
                s.controller = os.path.join(new, os.path.relpath(s.controller, old))
    for job in jobs.running_jobs() + ([_active] if _active is not None else []):
        if job.folder == old:
            job.folder = new
            job.controller_path = os.path.join(new, "controller.json")
            job.status.controller = job.controller_path if job.status.controller else None
    global _set_by_training
    _set_by_training = {os.path.join(new, os.path.relpath(p, old)) if os.path.commonpath([p, old]) == old else p
                        for p in _set_by_training}


@persistent
def _on_save_pre(filepath=None, *_args) -> None:
    """Saving an unsaved file: its finished jobs move next to it before it is written (Blender 4.0+
    names the path here; 3.4 does not, and save_post moves them after)."""
    if isinstance(filepath, str) and filepath and _temp_bases:
        move_jobs_next_to(filepath)


@persistent
def _on_save_post(*_args) -> None:
    if bpy.data.filepath and _temp_bases:
        if move_jobs_next_to(bpy.data.filepath):
            # the file on disk still names the old folder (Blender 3.4): the next save writes the new paths
            for scene in bpy.data.scenes:
                if hasattr(scene, "hierneat"):
                    scene.hierneat.playback.controller_path = scene.hierneat.playback.controller_path


def _remove_temp_bases() -> None:
    """At exit: the unsaved files' job folders go (their workers stopped first)."""
    import shutil

    jobs.terminate_all()
    for base in _temp_bases:
        shutil.rmtree(base, ignore_errors=True)
    _temp_bases.clear()


def _follow(context: bpy.types.Context, job: jobs.Job) -> None:
    """Make ``job`` the one the panel follows (its history starts from the events it has)."""
    global _active, _active_scene
    _active, _active_scene = job, context.scene.name
    _history.clear()
    _targets.clear()
    for stage, seconds in job.stage_seconds.items():      # a resumed job: generations before the resume
        for i, _ in enumerate(seconds):
            _history.setdefault(stage, []).append((i + 1, None, None))
    _sync(context.window_manager, job, job.status)
    _start_timer()


class HIERNEAT_OT_train(bpy.types.Operator):
    """Evolve a controller for the active armature in a background process (Blender stays responsive)"""

    bl_idname = "hierneat.train"
    bl_label = "Start Training"
    bl_options = {"REGISTER"}

    interpreter: StringProperty(name="Interpreter", default="", options={"HIDDEN", "SKIP_SAVE"},
                                description="Python for the worker; empty: the add-on preference")
    workers: IntProperty(name="Workers", default=0, min=0, options={"HIDDEN", "SKIP_SAVE"},
                         description="Simulation threads; 0: the add-on preference")
    settings_path: StringProperty(name="Settings", default="", subtype="FILE_PATH",
                                  options={"HIDDEN", "SKIP_SAVE"} | BLEND_RELATIVE,
                                  description="JSON file of TrainSettings overrides (tasks, NEAT, budgets)")
    folder: StringProperty(name="Job Folder", default="", subtype="DIR_PATH", options={"HIDDEN", "SKIP_SAVE"},
                           description="Parent folder of the job folder; empty: //hierneat_jobs, or a temporary "
                                       "folder for an unsaved file")
    resume: StringProperty(name="Resume", default="", subtype="DIR_PATH", options={"HIDDEN", "SKIP_SAVE"},
                           description="Continue this stopped job (its folder) from its checkpoint, "
                                       "with its own rig and settings")

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        if _active is not None and not _active.status.finished:
            cls.poll_message_set("a training job is running; cancel it first")
            return False
        return True

    def execute(self, context: bpy.types.Context) -> set:
        if self.resume:
            return self._resume(context)
        try:
            tr = context.scene.hierneat.training
            modules = tr.modules()
            if not modules:
                raise ValueError("no module to evolve: tick posing, standing or reaching")
            interpreter, workers = job_preferences(context)
            request = jobs.train_request(              # checks everything before anything starts
                modules=modules, baseline=tr.mode == "BASELINE", population=tr.population,
                generations=tr.generations, seed=tr.seed, workers=self.workers or workers,
                settings_path=os.path.abspath(bpy.path.abspath(self.settings_path)) if self.settings_path else "")
            arm_obj = find_armature(context)
            spec, warnings = extract_rigspec(context, arm_obj, import_options(context.scene.hierneat.rig))
            for w in warnings:
                self.report({"WARNING"}, w)
            base = os.path.abspath(bpy.path.abspath(self.folder)) if self.folder else _job_base_folder()
            folder = jobs.new_job_folder(base)
            spec.save(os.path.join(folder, "rig.json"), indent=None, durable=False)   # main thread: the fast form
            job = jobs.start_job(folder, request, self.interpreter or interpreter)
        except USER_ERRORS as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        except Exception as exc:
            traceback.print_exc()
            self.report({"ERROR"}, f"HierNEAT internal error ({type(exc).__name__}: {exc}); see the console")
            return {"CANCELLED"}
        global _active_armature
        _active_armature = arm_obj.name
        _follow(context, job)
        mode = "baseline" if request.baseline else "hierarchical"
        deps.report("INFO", f"training started: {', '.join(modules)} ({mode}, population {request.population}) "
                            f"in {folder}, worker pid {job.pid}")
        return {"FINISHED"}

    def _resume(self, context: bpy.types.Context) -> set:
        try:
            interpreter, workers = job_preferences(context)
            folder = os.path.abspath(bpy.path.abspath(self.resume))
            job = jobs.resume_job(folder, self.interpreter or interpreter, self.workers or workers)
        except (ControllerError, ValueError, OSError, KeyError, TypeError) as exc:
            self.report({"ERROR"}, f"cannot resume: {exc}")
            return {"CANCELLED"}
        _follow(context, job)
        deps.report("INFO", f"training resumed: {folder} at {job.status.module} generation "
                            f"{job.status.generation}, worker pid {job.pid}")
        return {"FINISHED"}


class HIERNEAT_OT_train_cancel(bpy.types.Operator):
    """Stop training; the best controller so far is kept"""

    bl_idname = "hierneat.train_cancel"
    bl_label = "Cancel Training"
    bl_options = {"REGISTER"}

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return _active is not None and not _active.status.finished

    def execute(self, context: bpy.types.Context) -> set:
        jobs.cancel_job(_active)
        state = context.window_manager.hierneat_job
        state.cancelling, state.message = True, CANCELLING_MESSAGE
        deps.redraw_sidebars()
        deps.report("INFO", "cancelling training; the best controller so far is kept")
        return {"FINISHED"}


class HIERNEAT_OT_use_trained_controller(bpy.types.Operator):
    """Play the controller the last training job wrote (instead of the file chosen in Playback)"""

    bl_idname = "hierneat.use_trained_controller"
    bl_label = "Use Trained Controller"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        path = context.window_manager.hierneat_job.controller
        return bool(path) and os.path.isfile(path)

    def execute(self, context: bpy.types.Context) -> set:
        path = context.window_manager.hierneat_job.controller
        use_controller(context.scene, path)
        self.report({"INFO"}, f"playback controller: {path}")
        return {"FINISHED"}


class HIERNEAT_OT_train_poll(bpy.types.Operator):
    """Read the training job's progress (the panel's timer runs this; scripts in background mode may too)"""

    bl_idname = "hierneat.train_poll"
    bl_label = "Refresh Training Progress"
    bl_options = {"INTERNAL"}

    def execute(self, context: bpy.types.Context) -> set:
        st, outcome = check_active_job(context.window_manager)
        if st is None:
            return {"CANCELLED"}
        if outcome is not None:
            self.report(*outcome)
        return {"FINISHED"}


# ------------------------------------------------------------------ lifetime
def _stop_all_without_waiting() -> None:
    preview.stop()
    for job in jobs.running_jobs():
        jobs.cancel_job(job)


@persistent
def _on_load_pre(*_args) -> None:
    """Another file is loaded: its panel cannot follow this job, so stop it (it keeps its controller)."""
    global _active
    _stop_all_without_waiting()
    _active = None


CLASSES = (HIERNEAT_PG_job, HIERNEAT_OT_train, HIERNEAT_OT_train_cancel,
           HIERNEAT_OT_use_trained_controller, HIERNEAT_OT_train_poll)
_register_classes, _unregister_classes = bpy.utils.register_classes_factory(CLASSES)


def register() -> None:
    _register_classes()
    bpy.types.WindowManager.hierneat_job = PointerProperty(type=HIERNEAT_PG_job)
    if _on_load_pre not in bpy.app.handlers.load_pre:
        bpy.app.handlers.load_pre.append(_on_load_pre)
    for handlers, fn in ((bpy.app.handlers.save_pre, _on_save_pre), (bpy.app.handlers.save_post, _on_save_post)):
        if fn not in handlers:
            handlers.append(fn)
    import atexit

    atexit.register(_remove_temp_bases)


def unregister() -> None:
    global _active
    _stop_all_without_waiting()          # atexit reaps them; disabling must not hang the UI
    _active = None
    if bpy.app.timers.is_registered(_tick):
        bpy.app.timers.unregister(_tick)
    while _on_load_pre in bpy.app.handlers.load_pre:
        bpy.app.handlers.load_pre.remove(_on_load_pre)
    for handlers, fn in ((bpy.app.handlers.save_pre, _on_save_pre), (bpy.app.handlers.save_post, _on_save_post)):
        while fn in handlers:
            handlers.remove(fn)
    import atexit

    atexit.unregister(_remove_temp_bases)
    del bpy.types.WindowManager.hierneat_job
    _unregister_classes()
