"""Export the armature, its meshes and its action through Blender's own exporters.

Settings chosen so the file imports back into Blender with the same bones and
the same keys: every frame of the scene range sampled (no simplification, no
leaf bones added), bone axes kept (FBX primary Y / secondary X), the current
action only. The selection is restored afterwards.
"""

from __future__ import annotations

import contextlib
import os
from typing import Iterator

import bpy

from ..sim.rig.spec import RigError
from ..sim.util.jsonio import atomic_path

FORMATS = {"GLB": ".glb", "FBX": ".fbx"}

GLTF_SETTINGS = dict(
    export_format="GLB",
    use_selection=True,
    export_yup=True,
    export_apply=False,
    export_animations=True,
    export_animation_mode="ACTIVE_ACTIONS",
    export_frame_range=True,
    export_frame_step=1,
    export_force_sampling=True,
    export_optimize_animation_size=False,
    export_optimize_animation_keep_anim_armature=True,
    export_anim_single_armature=True,
    export_reset_pose_bones=True,
    export_rest_position_armature=True,
    export_def_bones=False,
    export_leaf_bone=False,
    export_skins=True,
)

FBX_SETTINGS = dict(
    use_selection=True,
    object_types={"ARMATURE", "MESH"},
    apply_unit_scale=True,
    apply_scale_options="FBX_SCALE_NONE",
    axis_forward="-Z",
    axis_up="Y",
    add_leaf_bones=False,
    primary_bone_axis="Y",
    secondary_bone_axis="X",
    armature_nodetype="NULL",
    bake_anim=True,
    bake_anim_use_all_bones=True,
    bake_anim_use_nla_strips=False,
    bake_anim_use_all_actions=False,
    bake_anim_force_startend_keying=True,
    bake_anim_step=1.0,
    bake_anim_simplify_factor=0.0,
)

# What older glTF exporters (Blender < 3.6: no export_animation_mode) call "the current action only".
GLTF_LEGACY_SETTINGS = dict(export_nla_strips=False)


def supported_settings(op, settings: dict, legacy: dict = {}) -> dict:
    """The settings this Blender's exporter knows (Blender 3.4's glTF exporter lacks several);
    ``legacy`` ones are added where the exporter has them instead."""
    known = set(op.get_rna_type().properties.keys())
    out = {k: v for k, v in settings.items() if k in known}
    out.update({k: v for k, v in legacy.items() if k in known and "export_animation_mode" not in known})
    return out


# The matching import settings (used by the tests, and by users who want the file back).
FBX_IMPORT_SETTINGS = dict(anim_offset=0.0, automatic_bone_orientation=False, primary_bone_axis="Y",
                           secondary_bone_axis="X", ignore_leaf_bones=False, use_anim=True)
GLTF_IMPORT_SETTINGS = dict(bone_heuristic="BLENDER", guess_original_bind_pose=False)


@contextlib.contextmanager
def selected_only(context: bpy.types.Context, objects: list[bpy.types.Object]) -> Iterator[None]:
    """Select exactly ``objects`` (the first one active); restore the selection afterwards."""
    layer = context.view_layer
    before = [o for o in layer.objects if o.select_get()]
    active = layer.objects.active
    try:
        for o in before:
            o.select_set(False)
        for o in objects:
            o.select_set(True)
        layer.objects.active = objects[0]
        yield
    finally:
        for o in layer.objects:
            o.select_set(o in before)
        layer.objects.active = active


def character_objects(context: bpy.types.Context, arm_obj: bpy.types.Object) -> list[bpy.types.Object]:
    """The armature and the meshes parented or skinned to it."""
    objs = [arm_obj]
    for o in context.view_layer.objects:
        if o is arm_obj or o.type != "MESH":
            continue
        if o.parent is arm_obj or any(m.type == "ARMATURE" and m.object is arm_obj for m in o.modifiers):
            objs.append(o)
    return objs


def export_animation(context: bpy.types.Context, arm_obj: bpy.types.Object, filepath: str, fmt: str) -> str:
    """Write the armature, its meshes and its current action to ``filepath`` (GLB or FBX).

    The file is written to a temporary name beside the target and renamed, so a
    failed export never leaves half a file. Returns the absolute path written.
    """
    if fmt not in FORMATS:
        raise RigError(f"unknown export format {fmt!r}; use one of {', '.join(FORMATS)}")
    if arm_obj is None or arm_obj.type != "ARMATURE":
        raise RigError("export needs an armature")
    path = bpy.path.abspath(filepath)
    if not path:
        raise RigError("no file path given")
    if not path.lower().endswith(FORMATS[fmt]):
        path += FORMATS[fmt]
    with atomic_path(path, f".tmp{FORMATS[fmt]}") as tmp:
        if context.mode != "OBJECT" and bpy.ops.object.mode_set.poll():
            bpy.ops.object.mode_set(mode="OBJECT")
        with selected_only(context, character_objects(context, arm_obj)):
            if fmt == "GLB":
                op = bpy.ops.export_scene.gltf
                result = op(filepath=tmp, **supported_settings(op, GLTF_SETTINGS, GLTF_LEGACY_SETTINGS))
            else:
                op = bpy.ops.export_scene.fbx
                result = op(filepath=tmp, **supported_settings(op, FBX_SETTINGS))
        if "FINISHED" not in result or not os.path.isfile(tmp):
            raise RigError(f"Blender's {fmt} exporter did not finish (see the console)")
    return os.path.abspath(path)
