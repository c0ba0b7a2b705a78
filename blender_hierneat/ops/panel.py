"""The sidebar panel: View3D > Sidebar > HierNEAT.

One parent panel and one sub-panel per section; each sub-panel's ``draw``
calls a plain ``draw_<section>(layout, context)`` function: Rig, Training,
Playback. To add a section: write its draw function, a small sub-panel class with
``bl_parent_id = HIERNEAT_PT_main.bl_idname`` and a ``bl_order``, and add it
to CLASSES.
"""

from __future__ import annotations

import os

import bpy

from ..sim.rig.spec import ROLE_NAMES
from ..sim.training.jobs import can_resume
from .bake import scene_fps
from .baking import draw_bake
from .preview import shown as preview_shown
from .pushes import draw_pushes
from .deps import draw_wrapped, wrap_width  # noqa: F401 - wrap_width: the tests measure labels with it
from .props import MODULES
from .rig_extract import armature_of
from .training import module_history, module_targets


def _browser_path(path: str) -> str:
    """Where a file browser should start: the path made absolute, or empty for a '//' path in an unsaved file."""
    if path.startswith("//") and not bpy.data.filepath:
        return ""
    return bpy.path.abspath(path)


# Role -> the short label the panel shows at the default sidebar width (the tooltip has the full name).
ROLE_SHORT = {"pelvis": "Pelvis", "head": "Head", "left_foot": "Foot L", "right_foot": "Foot R",
              "left_toes": "Toes L", "right_toes": "Toes R", "right_hand": "Hand R",
              "right_shoulder": "Shoulder R"}
# Functions (layout, context) drawn at the end of the Rig section, e.g. the rig export report.
RIG_REPORT_DRAWERS: list = []


def draw_rig(layout: bpy.types.UILayout, context: bpy.types.Context) -> None:
    rig = context.scene.hierneat.rig
    col = layout.column(align=True)
    col.prop(rig, "rig_file", text="")
    col.operator("hierneat.add_humanoid", icon="ARMATURE_DATA")
    arm = armature_of(context.active_object)
    box = layout.box()
    header = box.row()
    header.label(text="Roles", icon="BONE_DATA")
    header.operator("hierneat.guess_roles", text="Guess", icon="VIEWZOOM")
    grid = box.column(align=True)
    for role in ROLE_NAMES:
        row = grid.split(factor=0.36, align=True)
        row.label(text=ROLE_SHORT.get(role, role))
        if arm is not None:
            row.prop_search(rig, f"role_{role}", arm.data, "bones", text="")
        else:
            row.prop(rig, f"role_{role}", text="")
    col = layout.column(align=True)
    col.prop(rig, "deform_only")
    col.prop(rig, "merge_fingers")
    col.prop(rig, "visual_meshes")
    col.prop(rig, "total_mass")
    col.prop(rig, "masses")
    col = layout.column(align=True)
    col.prop(rig, "mjcf_path", text="")
    op = col.operator("hierneat.export_mjcf", icon="EXPORT")
    op.filepath = _browser_path(rig.mjcf_path)
    if arm is None:
        layout.label(text="Select an armature", icon="INFO")
    for drawer in RIG_REPORT_DRAWERS:
        drawer(layout, context)


def format_seconds(seconds: float) -> str:
    """``m:ss`` or ``h:mm:ss``."""
    seconds = max(0, int(round(seconds)))
    h, rest = divmod(seconds, 3600)
    m, s = divmod(rest, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


def _number(value: float) -> str:
    return "-" if value != value else f"{value:.1f}"      # NaN: not known yet


def draw_training(layout: bpy.types.UILayout, context: bpy.types.Context) -> None:
    tr = context.scene.hierneat.training
    job = context.window_manager.hierneat_job
    running = job.state == "RUNNING"
    col = layout.column(align=True)
    col.enabled = not running
    row = col.row(align=True)
    for m in MODULES:
        row.prop(tr, f"train_{m}", toggle=True)
    col.prop(tr, "mode", expand=True)
    col = layout.column(align=True)
    col.enabled = not running
    col.prop(tr, "population")
    col.prop(tr, "generations")
    col.prop(tr, "seed")
    layout.prop(tr, "preview")
    if running:
        row = layout.row()
        row.enabled = not job.cancelling
        row.operator("hierneat.train_cancel", text="Cancelling..." if job.cancelling else "Cancel Training",
                     icon="CANCEL")
    else:
        row = layout.row(align=True)
        row.operator("hierneat.train", icon="PLAY")
        if job.state in ("CANCELLED", "FAILED") and can_resume(job.folder):
            op = row.operator("hierneat.train", text="Resume", icon="FILE_REFRESH")
            op.resume = job.folder
    if job.state != "IDLE":
        draw_job(layout.box(), context, job)
    if tr.preview and preview_shown():
        s = preview_shown()
        draw_wrapped(layout, context, f"Preview: {s.get('module')} gen {s.get('generations')}, "
                                      f"{s.get('description', '')}", icon="GHOST_ENABLED")


def draw_job(box: bpy.types.UILayout, context: bpy.types.Context, job) -> None:
    """The followed job: module, generation, best fitness, progress (once), times, finished modules,
    message (wrapped, whole) and the trained controller."""
    running = job.state == "RUNNING"
    col = box.column(align=True)
    if job.module and (running or not module_history()):          # finished: the module list below says it
        col.label(text=f"{job.module} ({job.module_index + 1}/{max(job.module_count, 1)})", icon="NETWORK_DRIVE")
        col.label(text=f"Generation {job.generation}/{job.generations}")
        best = f"Best {_number(job.best)}"
        if job.fitness_max == job.fitness_max:
            best += f" of {job.fitness_max:.0f}"
        col.label(text=best)
    if hasattr(col, "progress"):                       # Blender 4.0+
        col.progress(factor=job.progress, type="BAR", text=f"{int(round(job.progress * 100))}%")
    else:
        col.prop(job, "percent", text="", slider=True)
    col.label(text=f"Elapsed {format_seconds(job.elapsed)}", icon="TIME")
    if running:
        col.label(text=f"About {format_seconds(job.remaining)} left" if job.remaining >= 0 else "Estimating time left",
                  icon="BLANK1")
    history = module_history()
    line = sparkline([b for _, b, _ in history[job.module]], wrap_width(context) - 4) \
        if running and job.module in history else ""
    if len(line) >= 2:                                 # one bar is no curve
        col.label(text=line, icon="GRAPH")
    done = _finished_modules(job)
    if done:
        sub = box.column(align=True)
        targets = module_targets()
        for name, gens, best in done:
            met, verdict = targets.get(name, (True, ""))
            sub.label(text=f"{name}: {gens} gen, {_number(best)}", icon="CHECKMARK" if met else "INFO")
            if verdict:
                draw_wrapped(sub, context, verdict, icon="BLANK1")
            line = sparkline([b for _, b, _ in history.get(name, [])], wrap_width(context) - 4)
            if len(line) >= 2:
                sub.label(text=line, icon="BLANK1")
    icon = {"DONE": "CHECKMARK", "CANCELLED": "CANCEL", "FAILED": "ERROR"}.get(job.state, "INFO")
    if job.message:
        draw_wrapped(box, context, job.message, icon=icon)
    elif job.state == "DONE":
        draw_wrapped(box, context, "Finished", icon=icon)
    if job.controller:
        draw_wrapped(box, context, f"Controller: {os.path.basename(job.controller)}", icon="FILE")
        pb = context.scene.hierneat.playback
        current = os.path.abspath(bpy.path.abspath(pb.controller_path)) if pb.controller_path else ""
        if current != os.path.abspath(job.controller):
            box.operator("hierneat.use_trained_controller", icon="IMPORT")


BARS = "▁▂▃▄▅▆▇█"


def sparkline(values: list, width: int) -> str:
    """Best fitness per generation as a line of bars, the last ``width`` generations, scaled from the
    lowest to the highest shown (the module's fitness curve at a glance)."""
    vals = [float(v) for v in values if v is not None and v == v][-max(1, width):]
    if not vals:
        return ""
    lo, hi = min(vals), max(vals)
    span = hi - lo
    return "".join(BARS[int(round((v - lo) / span * (len(BARS) - 1))) if span > 0 else len(BARS) // 2]
                   for v in vals)


def _finished_modules(job) -> list:
    """(module, generations, best) of the modules before the current one, each from its own events."""
    out = []
    for name, rows in module_history().items():
        if name == job.module and job.state == "RUNNING":
            continue
        best = next((b for _, b, _ in reversed(rows) if b is not None), None)
        out.append((name, rows[-1][0], float("nan") if best is None else float(best)))
    return out


_SUMMARIES: dict = {}


def _controller(path: str) -> tuple[object, str]:
    """What the panel needs of the controller file (its modules' tasks, baseline or not), read from
    its JSON without building the model (the full check runs when baking), cached by size and
    modification time; or (None, why not)."""
    if not path:
        return None, "no controller yet: train one or choose a file"
    if path.startswith("//") and not bpy.data.filepath:
        return None, "the path is relative to an unsaved .blend"
    full = bpy.path.abspath(path)
    try:
        st = os.stat(full)
    except OSError:
        return None, "controller file not found"
    key = (full, st.st_size, st.st_mtime_ns)
    if key not in _SUMMARIES:
        _SUMMARIES.clear()
        _SUMMARIES[key] = _read_summary(full)
    return _SUMMARIES[key]


class _Summary:
    def __init__(self, tasks: set, baseline: bool):
        self.tasks, self.baseline = tasks, baseline


def _read_summary(path: str) -> tuple[object, str]:
    import json

    try:
        if os.path.getsize(path) > 256 << 20:
            return None, "unreadable controller: larger than 256 MB"
        with open(path, encoding="utf-8") as fh:
            data = json.load(fh)
        tasks = set()
        for m in data["modules"]:
            task = m["task"]
            tasks.add(task["name"] if isinstance(task, dict) else str(task))
        return _Summary(tasks, bool(data.get("baseline", False))), ""
    except (OSError, ValueError, KeyError, TypeError) as exc:      # the panel draws whatever the file holds
        return None, f"unreadable controller: {type(exc).__name__}: {exc}"


def draw_playback(layout: bpy.types.UILayout, context: bpy.types.Context) -> None:
    pb = context.scene.hierneat.playback
    layout.prop(pb, "source", expand=True)
    col = layout.column(align=True)
    if pb.source == "CONTROLLER":
        col.prop(pb, "controller_path", text="")
        path = pb.controller_path or context.window_manager.hierneat_job.controller
        ctl, why = _controller(path)
        if why:
            draw_wrapped(col, context, why, icon="INFO")
        else:
            row = col.row(align=True)
            tasks = ctl.tasks
            for m in MODULES:
                if m in tasks:
                    row.prop(pb, f"use_{m}", toggle=True)
            if ctl.baseline:
                col.label(text="Baseline: one network", icon="INFO")
        col = layout.column(align=True)
        col.prop(pb, "pushes")
        col.prop(pb, "reach")
        sub = col.column(align=True)
        sub.enabled = pb.reach
        sub.prop(pb, "reach_target")
        col.prop(pb, "seed")
        draw_pushes(layout.box(), context)
        if not draw_bake(layout, context):
            layout.operator("hierneat.bake", text="Bake Controller", icon="REC")
    else:
        col.prop(pb, "trajectory_path", text="")
        op = layout.operator("hierneat.bake", text="Bake Trajectory", icon="REC")
        op.filepath = pb.trajectory_path
    scene = context.scene
    layout.label(text=f"Frames {scene.frame_start}-{scene.frame_end} at "
                      f"{scene_fps(scene):g} fps")
    col = layout.column(align=True)
    col.prop(pb, "export_format", text="")
    col.prop(pb, "export_path", text="")
    op = col.operator("hierneat.export_animation", icon="EXPORT")
    op.filepath = _browser_path(pb.export_path)
    op.format = pb.export_format


class HIERNEAT_PT_main(bpy.types.Panel):
    bl_idname = "HIERNEAT_PT_main"
    bl_label = "HierNEAT"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "HierNEAT"

    def draw(self, context: bpy.types.Context) -> None:
        arm = armature_of(context.active_object)
        self.layout.label(text=f"Armature: {arm.name}" if arm else "No armature selected",
                          icon="OUTLINER_OB_ARMATURE" if arm else "ERROR")


class _Section(bpy.types.Panel):
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "HierNEAT"
    bl_parent_id = "HIERNEAT_PT_main"


class HIERNEAT_PT_rig(_Section):
    bl_idname = "HIERNEAT_PT_rig"
    bl_label = "Rig"
    bl_order = 0

    def draw(self, context: bpy.types.Context) -> None:
        draw_rig(self.layout, context)


class HIERNEAT_PT_training(_Section):
    bl_idname = "HIERNEAT_PT_training"
    bl_label = "Training"
    bl_order = 10

    def draw(self, context: bpy.types.Context) -> None:
        draw_training(self.layout, context)


class HIERNEAT_PT_playback(_Section):
    bl_idname = "HIERNEAT_PT_playback"
    bl_label = "Playback"
    bl_order = 20

    def draw(self, context: bpy.types.Context) -> None:
        draw_playback(self.layout, context)


CLASSES = (HIERNEAT_PT_main, HIERNEAT_PT_rig, HIERNEAT_PT_training, HIERNEAT_PT_playback)
register, unregister = bpy.utils.register_classes_factory(CLASSES)
