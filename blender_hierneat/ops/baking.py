"""Bake Controller in a worker process: Blender stays responsive while the controller is simulated.

``hierneat.bake`` (a controller, in a window) starts the worker
(:func:`..sim.training.jobs.start_play_job`: ``python -m blender_hierneat.sim play``), a timer
polls it every 0.1 s (progress on ``window_manager.hierneat_bake``, the sidebar redrawn) and,
when the trajectory arrives, the keys are written (:func:`.bake.bake_trajectory`, tens of ms
for 16 bones x 1000 frames) and the outcome is reported in the status bar and the Info log.
``hierneat.bake_cancel`` stops the worker. In background mode (no timers) the bake simulates in
Blender's own process, as before.
"""

# No `from __future__ import annotations`: Blender reads the property annotations as objects.
import os
import tempfile
import traceback
from typing import Optional

import bpy
from bpy.props import EnumProperty, FloatProperty, StringProperty

from ..sim.training import jobs
from . import deps

POLL_SECONDS = 0.1
STATES = (("IDLE", "Idle", ""), ("RUNNING", "Running", ""), ("DONE", "Done", ""),
          ("CANCELLED", "Cancelled", ""), ("FAILED", "Failed", ""))


class HIERNEAT_PG_bake(bpy.types.PropertyGroup):
    """The running bake, as the panel shows it (on the WindowManager: not saved)."""

    state: EnumProperty(name="State", items=STATES, default="IDLE")
    progress: FloatProperty(name="Progress", subtype="FACTOR", min=0.0, max=1.0)
    message: StringProperty(name="Message")


class _Pending:
    """What the finished worker's trajectory is keyed onto, and how the report reads."""

    def __init__(self, job: jobs.PlayJob, scene: str, armature: str, describe: str, save_trajectory: str):
        self.job, self.scene, self.armature = job, scene, armature
        self.describe, self.save_trajectory = describe, save_trajectory
        self.loader = None              # the thread reading the finished trajectory (off the main thread)
        self.trajectory = None
        self.load_error = None

    def load_in_background(self) -> None:
        """Parse and check the worker's trajectory file in a thread (the main thread only keys it)."""
        import threading

        from ..sim.control.trajectory import Trajectory

        def load():
            try:
                self.trajectory = Trajectory.load(self.job.trajectory_path)
                if self.save_trajectory:
                    self.trajectory.save(self.save_trajectory)
            except Exception as exc:
                self.load_error = exc

        self.loader = threading.Thread(target=load, name="hierneat-bake-load", daemon=True)
        self.loader.start()


_pending: Optional[_Pending] = None


def running() -> bool:
    """A bake is under way: simulating, or its trajectory not yet keyed."""
    return _pending is not None


def start(context: bpy.types.Context, arm: bpy.types.Object, controller: str, request, describe: str,
          save_trajectory: str = "") -> jobs.PlayJob:
    """Start the bake worker: ``controller`` played as ``request`` (a complete PlaybackRequest,
    :func:`.playback.scene_request`) for ``arm``; the keys are written when its trajectory arrives."""
    global _pending
    from .training import job_preferences

    if running():
        raise ValueError("a bake is running; cancel it first")
    interpreter, _ = job_preferences(context)
    folder = tempfile.mkdtemp(prefix="hierneat_bake_")
    job = jobs.start_play_job(folder, controller, request, interpreter)
    _pending = _Pending(job, context.scene.name, arm.name, describe, save_trajectory)
    state = context.window_manager.hierneat_bake
    state.state, state.progress, state.message = "RUNNING", 0.0, f"simulating {request.seconds:.1f} s"
    if not bpy.app.timers.is_registered(_tick):
        bpy.app.timers.register(_tick, first_interval=POLL_SECONDS, persistent=True)
    return job


def _finish(p: _Pending, st: jobs.PlayStatus) -> tuple:
    """Key the trajectory (DONE) and return (level, message) for the report."""
    from . import bake as bake_mod

    if st.state != jobs.DONE:
        return ("WARNING", "bake cancelled") if st.state == jobs.CANCELLED else ("ERROR", f"bake failed: {st.message}")
    scene = bpy.data.scenes.get(p.scene)
    arm = bpy.data.objects.get(p.armature)
    if scene is None or arm is None:
        return "ERROR", f"bake failed: the armature {p.armature!r} or scene {p.scene!r} is gone"
    if p.load_error is not None:
        raise p.load_error
    traj = p.trajectory
    action = bake_mod.bake_trajectory(arm, traj, scene=scene)
    frames, _ = bake_mod.sample_frames(traj, scene.frame_start, scene.frame_end, bake_mod.scene_fps(scene))
    text = st.summary.get("description", "")
    return "INFO", (f"baked {len(frames)} frames of {len(traj.bodies)} bones into {action.name!r} "
                    f"({p.describe}: {text})")


def _tick() -> Optional[float]:
    global _pending
    p = _pending
    if p is None:
        return None
    changed = True
    try:
        st = jobs.poll_play_job(p.job)
        wm = bpy.context.window_manager
        state = wm.hierneat_bake
        changed = st.finished or abs(state.progress - st.progress) >= 0.01
        state.progress = st.progress
        if st.state == jobs.DONE and p.loader is None:
            p.load_in_background()
            state.message = "writing the keys"
        if st.finished and p.loader is not None and p.loader.is_alive():
            return POLL_SECONDS
        if st.finished:
            try:
                level, message = _finish(p, st)
            except Exception as exc:          # a bad trajectory, a bone gone: say so, keep Blender up
                traceback.print_exc()
                level, message = "ERROR", f"bake failed: {exc}"
            state.state = {"INFO": "DONE", "WARNING": "CANCELLED"}.get(level, "FAILED")
            state.message = message
            _pending = None
            _cleanup(p.job.folder)
            deps.report(level, message)
    except Exception:
        traceback.print_exc()
    if changed:                               # a redraw costs a window composite: only when the bar moves
        from .training import redraw_sidebars

        redraw_sidebars()
    jobs.forget_finished()
    return POLL_SECONDS if _pending is not None else None


def _cleanup(folder: str) -> None:
    import shutil

    if os.path.basename(folder).startswith("hierneat_bake_"):
        shutil.rmtree(folder, ignore_errors=True)


def cancel() -> None:
    if running():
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
            col.prop(state, "progress", text="Baking", slider=True)
        col.operator("hierneat.bake_cancel", icon="CANCEL")
        return True
    icon = {"DONE": "CHECKMARK", "CANCELLED": "CANCEL", "FAILED": "ERROR"}.get(state.state, "INFO")
    deps.draw_wrapped(box, context, state.message, icon=icon, limit=8)
    return False


def _stop() -> None:
    global _pending
    if running():
        jobs.cancel_job(_pending.job)
    _pending = None


CLASSES = (HIERNEAT_PG_bake, HIERNEAT_OT_bake_cancel)
_register_classes, _unregister_classes = bpy.utils.register_classes_factory(CLASSES)


def register() -> None:
    _register_classes()
    bpy.types.WindowManager.hierneat_bake = bpy.props.PointerProperty(type=HIERNEAT_PG_bake)


def unregister() -> None:
    _stop()
    if bpy.app.timers.is_registered(_tick):
        bpy.app.timers.unregister(_tick)
    del bpy.types.WindowManager.hierneat_bake
    _unregister_classes()
