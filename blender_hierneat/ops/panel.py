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
from .props import MODULES


def _armature(context: bpy.types.Context):
    obj = context.active_object
    if obj is not None and obj.type == "ARMATURE":
        return obj
    if obj is not None and obj.parent is not None and obj.parent.type == "ARMATURE":
        return obj.parent
    return None


def _browser_path(path: str) -> str:
    """Where a file browser should start: the path made absolute, or empty for a '//' path in an unsaved file."""
    if path.startswith("//") and not bpy.data.filepath:
        return ""
    return bpy.path.abspath(path)


def draw_rig(layout: bpy.types.UILayout, context: bpy.types.Context) -> None:
    rig = context.scene.hierneat.rig
    col = layout.column(align=True)
    col.prop(rig, "rig_file")
    col.operator("hierneat.add_humanoid", icon="ARMATURE_DATA")
    arm = _armature(context)
    box = layout.box()
    header = box.row()
    header.label(text="Roles", icon="BONE_DATA")
    header.operator("hierneat.guess_roles", text="Guess", icon="VIEWZOOM")
    for role in ROLE_NAMES:
        if arm is not None:
            box.prop_search(rig, f"role_{role}", arm.data, "bones")
        else:
            box.prop(rig, f"role_{role}")
    col = layout.column(align=True)
    col.prop(rig, "deform_only")
    col.prop(rig, "merge_fingers")
    col.prop(rig, "keep_twist_bones")
    col.prop(rig, "visual_meshes")
    col.prop(rig, "total_mass")
    col = layout.column(align=True)
    col.prop(rig, "mjcf_path", text="")
    op = col.operator("hierneat.export_mjcf", icon="EXPORT")
    op.filepath = _browser_path(rig.mjcf_path)
    if arm is None:
        layout.label(text="Select an armature to export", icon="INFO")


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
    col.label(text="Modules to evolve")
    row = col.row(align=True)
    for m in MODULES:
        row.prop(tr, f"train_{m}", toggle=True)
    col.prop(tr, "mode", expand=True)
    col = layout.column(align=True)
    col.enabled = not running
    col.prop(tr, "population")
    col.prop(tr, "generations", text="Generations (0: default)")
    col.prop(tr, "seed")
    if running:
        layout.operator("hierneat.train_cancel", icon="CANCEL")
    else:
        row = layout.row(align=True)
        row.operator("hierneat.train", icon="PLAY")
        if job.state in ("CANCELLED", "FAILED") and can_resume(job.folder):
            op = row.operator("hierneat.train", text="Resume", icon="FILE_REFRESH")
            op.resume = job.folder
    if job.state == "IDLE":
        return
    box = layout.box()
    if job.module:
        box.label(text=f"Module {job.module} ({job.module_index + 1}/{max(job.module_count, 1)})", icon="NETWORK_DRIVE")
        box.label(text=f"Generation {job.generation}/{job.generations}")
        best = f"Best fitness {_number(job.best)}"
        if job.fitness_max == job.fitness_max:
            best += f" of {job.fitness_max:.0f}"
        box.label(text=best)
    text = f"{job.progress * 100:.0f}%"
    if hasattr(box, "progress"):                       # Blender 4.0+
        box.progress(factor=job.progress, type="BAR", text=text)
    else:
        box.prop(job, "progress", text=text, slider=True)
    times = f"Elapsed {format_seconds(job.elapsed)}"
    if running:
        times += f", about {format_seconds(job.remaining)} left" if job.remaining >= 0 else ", estimating..."
    box.label(text=times, icon="TIME")
    icon = {"DONE": "CHECKMARK", "CANCELLED": "CANCEL", "FAILED": "ERROR"}.get(job.state, "INFO")
    if job.message:
        for i, line in enumerate(_wrap(job.message, 48)[:6]):
            box.label(text=line, icon=icon if i == 0 else "BLANK1")
    elif job.state == "DONE":
        box.label(text="Finished; the controller is set below", icon=icon)
    if job.controller:
        box.label(text=f"Controller: {os.path.basename(job.controller)}", icon="FILE")


def _wrap(text: str, width: int) -> list[str]:
    import textwrap

    return textwrap.wrap(text, width) or [""]


def _controller_modules(path: str) -> tuple[list[str], str]:
    """The modules of the controller file (cached by the loader), or ([], why not)."""
    if not path:
        return [], "no controller yet: train one or choose a file"
    if path.startswith("//") and not bpy.data.filepath:
        return [], "the path is relative to an unsaved .blend"
    full = bpy.path.abspath(path)
    if not os.path.isfile(full):
        return [], "controller file not found"
    try:
        from .playback import load_controller

        return load_controller(full).module_names(), ""
    except Exception as exc:                 # the panel must draw whatever the file holds
        return [], f"unreadable controller: {exc}"


def draw_playback(layout: bpy.types.UILayout, context: bpy.types.Context) -> None:
    pb = context.scene.hierneat.playback
    layout.prop(pb, "source", expand=True)
    col = layout.column(align=True)
    if pb.source == "CONTROLLER":
        col.prop(pb, "controller_path", text="")
        path = pb.controller_path or context.window_manager.hierneat_job.controller
        names, why = _controller_modules(path)
        if why:
            col.label(text=why, icon="INFO")
        else:
            row = col.row(align=True)
            bases = [n[len("baseline_"):] if n.startswith("baseline_") else n for n in names]
            for m in MODULES:
                if m in bases:
                    row.prop(pb, f"use_{m}", toggle=True)
            if any(n.startswith("baseline_") for n in names):
                col.label(text="Baseline controller: one network", icon="INFO")
        col = layout.column(align=True)
        col.prop(pb, "pushes")
        col.prop(pb, "reach")
        sub = col.column(align=True)
        sub.enabled = pb.reach
        sub.prop(pb, "reach_target")
        col.prop(pb, "seed")
        layout.operator("hierneat.bake", text="Bake Controller", icon="REC")
    else:
        col.prop(pb, "trajectory_path", text="")
        op = layout.operator("hierneat.bake", text="Bake Trajectory", icon="REC")
        op.filepath = pb.trajectory_path
    scene = context.scene
    layout.label(text=f"Frames {scene.frame_start}-{scene.frame_end} at "
                      f"{scene.render.fps / scene.render.fps_base:g} fps")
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
        arm = _armature(context)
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
