"""Bake Controller without blocking Blender: the controller is read in a thread, the reach target
sampled, the motion simulated in a worker process, the trajectory read in a thread; only the keys
are written on the main thread.

``hierneat.bake`` (a controller, in a window) calls :func:`start` and returns. A timer (every
0.1 s) takes the bake through its phases, each tick short:

1. ``load``: a thread reads and checks the controller (``playback.load_controller``) and the worker's
   interpreter; the tick then checks the armature against the controller's rig;
2. ``sample``: the reach target's world position on the scene frames
   (:class:`.playback.TargetSampler`: from F-curves at once, else ``frame_set`` a few frames a tick
   with the current frame restored);
3. ``simulate``: the worker (:func:`..sim.training.jobs.start_play_job`,
   ``python -m blender_hierneat.sim play``) with progress on ``window_manager.hierneat_bake``;
4. ``read``: a thread parses the trajectory; then the keys are written a few F-curves a tick
   (:func:`.bake.bake_steps`, tens of ms in all for 16 bones x 1000 frames) and the outcome is
   reported in the status bar and the Info log.

``hierneat.bake_cancel`` stops it in any phase. In background mode (no timers) the bake runs in
Blender's own process, as before (``HIERNEAT_OT_bake``).
"""

# No `from __future__ import annotations`: Blender reads the property annotations as objects.
import os
import tempfile
import threading
import traceback
from typing import Optional

import bpy
from bpy.app.handlers import persistent
from bpy.props import EnumProperty, FloatProperty, IntProperty, StringProperty

from ..sim.training import jobs
from ..sim.util.jsonio import USER_ERRORS
from . import deps


POLL_SECONDS = 0.1
SAMPLE_BUDGET_S = 0.03          # frame_set sampling of a reach target: at most this much a tick
KEY_BUDGET_S = 0.03             # writing the keys: F-curves for this long a tick (16 bones x 1000 frames: ~3 ticks)
STATES = (("IDLE", "Idle", ""), ("RUNNING", "Running", ""), ("DONE", "Done", ""),
          ("CANCELLED", "Cancelled", ""), ("FAILED", "Failed", ""))


class HIERNEAT_PG_bake(bpy.types.PropertyGroup):
    """The running bake, as the panel shows it (on the WindowManager: not saved)."""

    state: EnumProperty(name="State", items=STATES, default="IDLE")
    progress: FloatProperty(name="Progress", subtype="FACTOR", min=0.0, max=1.0)
    # Blender < 4.0 draws this as the bar (a read-only one would be greyed out); the timer sets it
    percent: IntProperty(name="Progress", subtype="PERCENTAGE", min=0, max=100, description="Simulated so far")
    message: StringProperty(name="Message")


class _Pending:
    """One bake under way: what it plays, on what, and how far it got (``phase``)."""

    def __init__(self, scene: str, armature: str, controller: str, request, target: str, save_trajectory: str,
                 interpreter: str):
        self.scene, self.armature, self.controller = scene, armature, controller
        self.request, self.target, self.save_trajectory = request, target, save_trajectory
        self.interpreter = interpreter
        self.phase = "load"
        self.ctl = None
        self.describe = ""
        self.full_request = None       # the request completed by the scene (target positions, pushes)
        self.sampler = None            # the reach target's TargetSampler; its positions go to frames ``at``
        self.at = None
        self.timing = None             # (frame_start, fps, seconds, steps)
        self.job: Optional[jobs.PlayJob] = None
        self.keyer = None              # the bake_steps generator writing the keys, a few F-curves a tick
        self.frame_range = (1, 1, 24.0)  # (first, last frame, fps) when Bake was clicked
        self.thread: Optional[threading.Thread] = None
        self.trajectory = None
        self.error: Optional[BaseException] = None
        self.cancelled = False

    def in_thread(self, fn) -> None:
        """Run ``fn()`` in a daemon thread; an exception lands in ``self.error``."""
        def run():
            try:
                fn()
            except BaseException as exc:       # reported by the tick, whatever it is
                self.error = exc

        self.thread = threading.Thread(target=run, name=f"hierneat-bake-{self.phase}", daemon=True)
        self.thread.start()

    @property
    def busy(self) -> bool:
        return self.thread is not None and self.thread.is_alive()


_pending: Optional[_Pending] = None


def running() -> bool:
    """A bake is under way: reading, sampling, simulating, or its trajectory not yet keyed."""
    return _pending is not None


def start(context: bpy.types.Context, arm: bpy.types.Object, controller: str, request, target, save_trajectory=""):
    """Start baking ``controller`` (a file) as ``request`` (the panel's PlaybackRequest) onto ``arm``
    over the scene's frame range, ``target`` the reach target object (or None). Returns at once;
    what can be checked without reading the controller (frame range, placed pushes) raises here."""
    global _pending
    from . import playback
    from .training import job_preferences

    if running():
        raise ValueError("a bake is running; cancel it first")
    scene = context.scene
    if scene.frame_end < scene.frame_start:
        raise ValueError(f"the frame range {scene.frame_start}..{scene.frame_end} is empty")
    playback.scene_pushes(scene, scene.frame_start, playback.scene_fps(scene))    # a bad placed push: say so now
    interpreter, _ = job_preferences(context)
    if not interpreter:
        raise OSError("no Python interpreter found for the bake worker; set one in the add-on preferences")
    p = _Pending(scene.name, arm.name, controller, request, target.name if target is not None else "",
                 save_trajectory, interpreter)
    p.frame_range = (scene.frame_start, scene.frame_end, playback.scene_fps(scene))   # as it was clicked

    def load():
        p.ctl = playback.load_controller(controller)
        jobs.check_interpreter(interpreter)

    p.in_thread(load)
    _pending = p
    state = context.window_manager.hierneat_bake
    state.state, state.progress, state.message = "RUNNING", 0.0, "reading the controller"
    if not bpy.app.timers.is_registered(_tick):
        bpy.app.timers.register(_tick, first_interval=POLL_SECONDS, persistent=True)


def _objects(p: _Pending):
    scene = bpy.data.scenes.get(p.scene)
    arm = bpy.data.objects.get(p.armature)
    if scene is None or arm is None:
        raise ValueError(f"the armature {p.armature!r} or scene {p.scene!r} is gone")
    return scene, arm


def _loaded(p: _Pending, state) -> None:
    """The controller is read: check the armature, set up the target's sampling."""
    from . import bake as bake_mod
    from . import playback

    scene, arm = _objects(p)
    ctl = p.ctl
    bake_mod.check_bake_target(arm, [b.bone for b in ctl.spec.bodies],
                               f"the controller (trained on rig {ctl.spec.name!r})")
    target = bpy.data.objects.get(p.target) if p.target else None
    if p.target and target is None:
        raise ValueError(f"the reach target {p.target!r} is gone")
    p.describe = playback.describe_request(ctl, p.request, target)
    p.timing = playback.scene_timing(scene, ctl, *p.frame_range)
    frame_start, fps, _, steps = p.timing
    if p.request.reach and target is not None:
        p.at, frames = playback.target_frames(frame_start, fps, steps, ctl.sim.control_hz)
        p.sampler = playback.TargetSampler(scene, target, frames)
    p.phase = "sample"
    state.message = "sampling target"


def _sampled(p: _Pending, state) -> None:
    """The target is sampled: start the worker."""
    from . import playback

    scene, arm = _objects(p)
    positions = playback.positions_at(p.at, p.sampler.frames, p.sampler.positions) if p.sampler else None
    p.full_request = playback.scene_request(scene, arm, p.ctl, p.request, target_positions=positions,
                                            frame_start=p.frame_range[0], frame_end=p.frame_range[1],
                                            fps=p.frame_range[2])
    folder = tempfile.mkdtemp(prefix="hierneat_bake_")
    p.job = jobs.start_play_job(folder, p.controller, p.full_request, p.interpreter)
    p.phase = "simulate"
    state.message = f"simulating {p.full_request.seconds:.1f} s"


def _key_some(p: _Pending, st: jobs.PlayStatus) -> Optional[tuple]:
    """Write F-curves for about KEY_BUDGET_S (:func:`.bake.bake_steps`); when all are written,
    (report level, message)."""
    import time

    from . import bake as bake_mod

    scene, arm = _objects(p)
    first, last, fps = p.frame_range
    if p.keyer is None:                            # new, or restarted after an undo (_on_undo)
        p.phase = "key"
        p.keyer = bake_mod.bake_steps(arm, p.trajectory, frame_start=first, frame_end=last, fps=fps, scene=scene)
    t0 = time.monotonic()
    while True:                                    # at least one F-curve a tick
        try:
            next(p.keyer)
        except StopIteration as done:
            action, traj = done.value, p.trajectory
            frames, _ = bake_mod.sample_frames(traj, first, last, fps)
            return "INFO", (f"baked {len(frames)} frames of {len(traj.bodies)} bones into {action.name!r} "
                            f"({p.describe}: {st.summary.get('description', '')})")
        if time.monotonic() - t0 >= KEY_BUDGET_S:
            return None


def _advance(p: _Pending, state) -> Optional[tuple]:
    """One tick of the bake: returns (report level, message) when it has ended, else None.
    Every step here is short: the long ones run in a thread or the worker."""
    if p.cancelled:
        if p.job is not None and p.job.process.poll() is None:
            return None                                  # the worker is stopping
        return "WARNING", "bake cancelled"
    if p.busy:
        return None
    if p.phase == "load":
        if p.error is not None:
            if not isinstance(p.error, USER_ERRORS):
                traceback.print_exception(p.error)
            return "ERROR", f"bake failed: {p.error}"
        _loaded(p, state)
        return None                        # the sampling (or the worker's start) next tick
    if p.phase == "sample":
        if p.sampler is not None and not p.sampler.done:
            p.sampler.step(SAMPLE_BUDGET_S)
            if not p.sampler.done:
                state.message = f"sampling target: {int(100 * p.sampler.progress)}%"
                return None
        _sampled(p, state)
        return None
    st = jobs.poll_play_job(p.job)
    state.progress = st.progress
    if st.state == jobs.DONE and p.phase == "simulate":
        p.phase = "read"
        state.message = "writing the keys"

        def read():
            from ..sim.control.trajectory import Trajectory

            p.trajectory = Trajectory.load(p.job.trajectory_path)
            if p.save_trajectory:
                p.trajectory.save(p.save_trajectory)

        p.in_thread(read)
        return None
    if not st.finished:
        return None
    if st.state != jobs.DONE:
        return ("WARNING", "bake cancelled") if st.state == jobs.CANCELLED else ("ERROR", f"bake failed: {st.message}")
    if p.error is not None:                        # the trajectory could not be read
        raise p.error
    return _key_some(p, st)


def _tick() -> Optional[float]:
    global _pending
    p = _pending
    if p is None:
        return None
    wm = bpy.context.window_manager
    state = wm.hierneat_bake
    before = (state.progress, state.message)
    try:
        try:
            outcome = _advance(p, state)
        except Exception as exc:          # a bad trajectory, a bone gone, a wrong rig: say so, keep Blender up
            if not isinstance(exc, USER_ERRORS):
                traceback.print_exc()
            outcome = "ERROR", f"bake failed: {exc}"
        if outcome is not None:
            level, message = outcome
            state.state = {"INFO": "DONE", "WARNING": "CANCELLED"}.get(level, "FAILED")
            state.message = message
            _pending = None
            if p.job is not None:
                jobs.cancel_job(p.job)                 # a failure before it ended: do not leave it running
                _cleanup(p.job.folder)
            deps.report(level, message)
    except Exception:
        traceback.print_exc()
    state.percent = int(round(100 * state.progress))
    if _pending is None or abs(state.progress - before[0]) >= 0.01 or state.message != before[1]:
        deps.redraw_sidebars()          # a redraw costs a window composite: only when it changed
    jobs.forget_finished()
    return POLL_SECONDS if _pending is not None else None


def _cleanup(folder: str) -> None:
    import shutil

    if os.path.basename(folder).startswith("hierneat_bake_"):
        shutil.rmtree(folder, ignore_errors=True)


def cancel() -> None:
    """Stop the running bake in whatever phase it is (a reading thread is left to finish unused)."""
    if running():
        _pending.cancelled = True
        if _pending.job is not None:
            jobs.cancel_job(_pending.job)
        bpy.context.window_manager.hierneat_bake.message = "cancelling"


class HIERNEAT_OT_bake_cancel(bpy.types.Operator):
    """Stop the running bake (nothing is keyed)"""

    bl_idname = "hierneat.bake_cancel"
    bl_label = "Cancel Bake"
    bl_options = {"REGISTER"}

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return running()

    def execute(self, context: bpy.types.Context) -> set:
        cancel()
        return {"FINISHED"}


def draw_bake(layout: bpy.types.UILayout, context: bpy.types.Context) -> bool:
    """The running or last bake: progress and Cancel, or its outcome. Returns whether one is running."""
    state = context.window_manager.hierneat_bake
    if state.state == "IDLE":
        return False
    box = layout.box()
    if state.state == "RUNNING":
        col = box.column(align=True)
        if hasattr(col, "progress"):
            col.progress(factor=state.progress, type="BAR", text=f"Baking {int(round(state.progress * 100))}%")
        else:
            col.prop(state, "percent", text="Baking", slider=True)      # "Baking 21 %", not "0.21"
        if state.message:
            deps.draw_wrapped(col, context, state.message, icon="BLANK1", limit=3)    # which phase it is in
        col.operator("hierneat.bake_cancel", icon="CANCEL")
        return True
    icon = {"DONE": "CHECKMARK", "CANCELLED": "CANCEL", "FAILED": "ERROR"}.get(state.state, "INFO")
    deps.draw_wrapped(box, context, state.message, icon=icon, limit=8)
    return False


def _stop() -> None:
    global _pending
    if running():
        _pending.cancelled = True
        if _pending.job is not None:
            jobs.cancel_job(_pending.job)
    _pending = None


@persistent
def _on_undo(*_args) -> None:
    """An undo or redo replaces Blender's objects: the key writer (it holds the armature and its
    F-curves) starts again on the next tick (the target sampler holds only names)."""
    if _pending is not None:
        _pending.keyer = None


_UNDO_HANDLERS = ("undo_pre", "redo_pre")
CLASSES = (HIERNEAT_PG_bake, HIERNEAT_OT_bake_cancel)
_register_classes, _unregister_classes = bpy.utils.register_classes_factory(CLASSES)


def register() -> None:
    _register_classes()
    bpy.types.WindowManager.hierneat_bake = bpy.props.PointerProperty(type=HIERNEAT_PG_bake)
    for name in _UNDO_HANDLERS:
        handlers = getattr(bpy.app.handlers, name)
        if _on_undo not in handlers:
            handlers.append(_on_undo)


def unregister() -> None:
    _stop()
    for name in _UNDO_HANDLERS:
        handlers = getattr(bpy.app.handlers, name)
        while _on_undo in handlers:
            handlers.remove(_on_undo)
    if bpy.app.timers.is_registered(_tick):
        bpy.app.timers.unregister(_tick)
    del bpy.types.WindowManager.hierneat_bake
    _unregister_classes()
