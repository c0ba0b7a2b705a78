"""Placed pushes: a list in the Playback section (frame, direction, force, duration), applied by Bake
Controller (:func:`.playback.scene_pushes`), drawn in the 3D viewport as arrows at the pelvis while
the current frame is inside a push.
"""

# No `from __future__ import annotations`: Blender reads the property annotations as objects.
import math

import bpy

from .bake import scene_fps

_handle = None


class HIERNEAT_UL_pushes(bpy.types.UIList):
    """One row per placed push: ``frame: force`` (one label: at the default sidebar width a row holds
    about 13 characters; two labels split it in halves and cut "Frame 61" to "Fra…"; the editor
    below the list names the fields)."""

    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index=0):
        layout.label(text=push_row_text(item), icon="FORCE_FORCE")


def push_row_text(item) -> str:
    return f"{item.frame}: {item.force:.0f} N"


class HIERNEAT_OT_push_add(bpy.types.Operator):
    """Place a push at the current frame (edit its direction, force and duration below)"""

    bl_idname = "hierneat.push_add"
    bl_label = "Add Push"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        pb = context.scene.hierneat.playback
        item = pb.scene_pushes.add()
        item.frame = context.scene.frame_current
        pb.push_index = len(pb.scene_pushes) - 1
        return {"FINISHED"}


class HIERNEAT_OT_push_remove(bpy.types.Operator):
    """Remove the selected placed push"""

    bl_idname = "hierneat.push_remove"
    bl_label = "Remove Push"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return len(context.scene.hierneat.playback.scene_pushes) > 0

    def execute(self, context):
        pb = context.scene.hierneat.playback
        pb.scene_pushes.remove(min(pb.push_index, len(pb.scene_pushes) - 1))
        pb.push_index = max(0, min(pb.push_index, len(pb.scene_pushes) - 1))
        return {"FINISHED"}


def draw_pushes(layout, context) -> None:
    """The placed-push list with Add/Remove and the selected push's fields."""
    pb = context.scene.hierneat.playback
    header = layout.row(align=True)
    header.label(text="Placed pushes", icon="FORCE_FORCE")
    header.prop(pb, "show_pushes", text="", icon="HIDE_OFF" if pb.show_pushes else "HIDE_ON")
    row = layout.row()
    row.template_list("HIERNEAT_UL_pushes", "", pb, "scene_pushes", pb, "push_index", rows=2)
    col = row.column(align=True)
    col.operator("hierneat.push_add", text="", icon="ADD")
    col.operator("hierneat.push_remove", text="", icon="REMOVE")
    if 0 <= pb.push_index < len(pb.scene_pushes):
        item = pb.scene_pushes[pb.push_index]
        col = layout.column(align=True)
        col.prop(item, "frame")
        col.prop(item, "force")
        col.prop(item, "duration")
        col.prop(item, "direction", text="")


def active_pushes(scene) -> list:
    """(direction unit vector, force N) of the placed pushes acting at the scene's current frame."""
    fps = scene_fps(scene)
    now = scene.frame_current
    out = []
    for p in scene.hierneat.playback.scene_pushes:
        if p.frame <= now < p.frame + max(1.0, p.duration * fps):
            d = list(p.direction)
            n = math.sqrt(sum(v * v for v in d))
            if n > 1e-9:
                out.append(([v / n for v in d], p.force))
    return out


def pelvis_position(context):
    """World position of the active (or first) armature's pelvis role bone, as posed now; None if none."""
    scene = context.scene
    obj = context.active_object
    if obj is None or obj.type != "ARMATURE":
        obj = next((o for o in scene.objects if o.type == "ARMATURE"), None)
    if obj is None:
        return None
    name = scene.hierneat.rig.role_pelvis or (obj.pose.bones[0].name if obj.pose.bones else "")
    pbone = obj.pose.bones.get(name)
    return None if pbone is None else obj.matrix_world @ pbone.head


def arrow_lines(tip, direction, force) -> list:
    """Line-segment end points of an arrow pointing at ``tip`` along ``direction``: 1 m per 200 N."""
    length = max(0.1, force / 200.0)
    tail = [tip[i] - direction[i] * length for i in range(3)]
    # two barbs in the plane of the direction and world Z (or X for a vertical push)
    up = (0.0, 0.0, 1.0) if abs(direction[2]) < 0.9 else (1.0, 0.0, 0.0)
    side = [direction[1] * up[2] - direction[2] * up[1], direction[2] * up[0] - direction[0] * up[2],
            direction[0] * up[1] - direction[1] * up[0]]
    n = math.sqrt(sum(v * v for v in side)) or 1.0
    side = [v / n for v in side]
    barb = 0.25 * min(length, 0.6)
    back = [tip[i] - direction[i] * barb for i in range(3)]
    b1 = [back[i] + side[i] * barb * 0.5 for i in range(3)]
    b2 = [back[i] - side[i] * barb * 0.5 for i in range(3)]
    return [tail, list(tip), list(tip), b1, list(tip), b2]


def _draw() -> None:
    context = bpy.context
    scene = context.scene
    if scene is None or not hasattr(scene, "hierneat") or not scene.hierneat.playback.show_pushes:
        return
    pushes = active_pushes(scene)
    if not pushes:
        return
    tip = pelvis_position(context)
    if tip is None:
        return
    import gpu
    from gpu_extras.batch import batch_for_shader

    coords = []
    for direction, force in pushes:
        coords += arrow_lines(list(tip), direction, force)
    name = "UNIFORM_COLOR" if bpy.app.version >= (4, 0, 0) else "3D_UNIFORM_COLOR"
    shader = gpu.shader.from_builtin(name)
    batch = batch_for_shader(shader, "LINES", {"pos": coords})
    gpu.state.line_width_set(4.0)
    gpu.state.depth_test_set("NONE")
    shader.bind()
    shader.uniform_float("color", (1.0, 0.35, 0.1, 1.0))
    batch.draw(shader)
    gpu.state.line_width_set(1.0)


CLASSES = (HIERNEAT_UL_pushes, HIERNEAT_OT_push_add, HIERNEAT_OT_push_remove)
_register_classes, _unregister_classes = bpy.utils.register_classes_factory(CLASSES)


def register() -> None:
    global _handle
    _register_classes()
    if not bpy.app.background:
        _handle = bpy.types.SpaceView3D.draw_handler_add(_draw, (), "WINDOW", "POST_VIEW")


def unregister() -> None:
    global _handle
    if _handle is not None:
        bpy.types.SpaceView3D.draw_handler_remove(_handle, "WINDOW")
        _handle = None
    _unregister_classes()
