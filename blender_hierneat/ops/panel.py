"""The sidebar panel: View3D > Sidebar > HierNEAT.

One parent panel and one sub-panel per section; each sub-panel's ``draw``
calls a plain ``draw_<section>(layout, context)`` function. To add a section
(e.g. training): write its draw function, a small sub-panel class with
``bl_parent_id = HIERNEAT_PT_main.bl_idname`` and a ``bl_order``, and add it
to CLASSES.
"""

from __future__ import annotations

import bpy

from ..sim.rig import ROLE_NAMES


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
    col.prop(rig, "visual_meshes")
    col.prop(rig, "total_mass")
    col = layout.column(align=True)
    col.prop(rig, "mjcf_path", text="")
    op = col.operator("hierneat.export_mjcf", icon="EXPORT")
    op.filepath = _browser_path(rig.mjcf_path)
    if arm is None:
        layout.label(text="Select an armature to export", icon="INFO")


def draw_playback(layout: bpy.types.UILayout, context: bpy.types.Context) -> None:
    pb = context.scene.hierneat.playback
    col = layout.column(align=True)
    col.prop(pb, "trajectory_path", text="")
    op = col.operator("hierneat.bake", icon="REC")
    op.filepath = pb.trajectory_path
    scene = context.scene
    col.label(text=f"Frames {scene.frame_start}-{scene.frame_end} at {scene.render.fps / scene.render.fps_base:g} fps")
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


class HIERNEAT_PT_playback(_Section):
    bl_idname = "HIERNEAT_PT_playback"
    bl_label = "Playback"
    bl_order = 20

    def draw(self, context: bpy.types.Context) -> None:
        draw_playback(self.layout, context)


CLASSES = (HIERNEAT_PT_main, HIERNEAT_PT_rig, HIERNEAT_PT_playback)
register, unregister = bpy.utils.register_classes_factory(CLASSES)
