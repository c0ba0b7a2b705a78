"""Blender armature (+ its meshes) -> ArmatureData -> RigSpec.

Reads everything in WORLD space through world matrices, so scaled (Mixamo's
0.01) and rotated armatures give metres and true world frames. Meshes are read
from the EVALUATED depsgraph (modifiers applied) with the armature switched to
its rest position for the duration (restored in ``finally``). Which bones
become bodies, the roles and the DoFs are decided by
:func:`blender_hierneat.sim.rig.armature.rigspec_from_armature` (see its
module doc for the rules and fallbacks).
"""

from __future__ import annotations

import contextlib
from typing import Iterator, Optional

import bpy
import numpy as np

from ..sim.rig.armature import (ArmatureData, BoneMeta, ImportOptions, MeshPart, RawBone, RigMeta,
                                   NOT_FINITE_BONE, orthonormal_bone_frame, rigspec_from_armature)
from ..sim.rig.spec import RigError, RigSpec
from .rig_create import BONE_META_KEY, RIG_META_KEY

WEIGHT_EPSILON = 1e-6


def armature_of(obj: Optional[bpy.types.Object]) -> Optional[bpy.types.Object]:
    """The one armature lookup: ``obj`` itself if it is an armature, else the armature it is
    parented to, else (a mesh) the one its Armature modifier uses; None if there is none."""
    if obj is None:
        return None
    if obj.type == "ARMATURE":
        return obj
    if obj.parent is not None and obj.parent.type == "ARMATURE":
        return obj.parent
    if obj.type == "MESH":
        for mod in obj.modifiers:
            if mod.type == "ARMATURE" and mod.object is not None:
                return mod.object
    return None


def find_armature(context: bpy.types.Context) -> bpy.types.Object:
    """The armature of the active object (:func:`armature_of`).

    Raises RigError with a message for the user when there is none.
    """
    obj = context.active_object
    arm = armature_of(obj)
    if arm is not None:
        return arm
    what = f"the active object {obj.name!r} is a {obj.type.lower()}" if obj else "no object is active"
    raise RigError(f"no armature: {what}; select the character's armature (or one of its meshes)")


@contextlib.contextmanager
def rest_position(context: bpy.types.Context, arm_obj: bpy.types.Object) -> Iterator[None]:
    """Show the armature in its rest position while reading meshes; restore afterwards."""
    arm = arm_obj.data
    old = arm.pose_position
    arm.pose_position = "REST"
    context.view_layer.update()
    try:
        yield
    finally:
        arm.pose_position = old
        context.view_layer.update()


def _parent_first(arm: bpy.types.Armature) -> list[bpy.types.Bone]:
    out: list[bpy.types.Bone] = []
    stack = [b for b in arm.bones if b.parent is None][::-1]
    while stack:
        b = stack.pop()
        out.append(b)
        stack.extend(list(b.children)[::-1])
    return out


def _skins(obj: bpy.types.Object, arm_obj: bpy.types.Object) -> bool:
    if obj.parent is arm_obj and obj.parent_type == "ARMATURE":
        return True
    return any(m.type == "ARMATURE" and m.object is arm_obj and m.show_viewport and m.use_vertex_groups
               for m in obj.modifiers)


def _evaluated_mesh(obj: bpy.types.Object, depsgraph) -> tuple[np.ndarray, np.ndarray, np.ndarray, list]:
    """World vertices (N, 3), triangles (M, 3) and weights (K, 3: vertex, group index, weight; a
    vertex's groups in Blender's order) of the evaluated mesh, and its vertex group names."""
    ob_eval = obj.evaluated_get(depsgraph)
    me = ob_eval.to_mesh(preserve_all_data_layers=True, depsgraph=depsgraph)
    try:
        n = len(me.vertices)
        co = np.empty(n * 3, dtype=np.float64)
        me.vertices.foreach_get("co", co)
        mw = np.array(ob_eval.matrix_world, dtype=np.float64)
        world = co.reshape(n, 3) @ mw[:3, :3].T + mw[:3, 3]
        me.calc_loop_triangles()
        tris = np.empty(len(me.loop_triangles) * 3, dtype=np.int64)
        me.loop_triangles.foreach_get("vertices", tris)
        # no bulk read of vertex groups exists in bpy: one comprehension is the cheapest walk
        weights = np.array([(i, g.group, g.weight) for i, v in enumerate(me.vertices) for g in v.groups],
                           dtype=np.float64).reshape(-1, 3)
        group_names = [g.name for g in ob_eval.vertex_groups]
    finally:
        ob_eval.to_mesh_clear()
    return world, tris.reshape(-1, 3), weights, group_names


def armature_data(context: bpy.types.Context, arm_obj: bpy.types.Object,
                  options: ImportOptions) -> tuple[ArmatureData, list[str]]:
    """Read ``arm_obj`` and the meshes bound to it into plain world-space data."""
    warnings: list[str] = []
    arm = arm_obj.data
    if len(arm.bones) == 0:
        raise RigError(f"armature {arm_obj.name!r} has no bones")
    with rest_position(context, arm_obj):
        depsgraph = context.evaluated_depsgraph_get()
        mw = np.array(arm_obj.evaluated_get(depsgraph).matrix_world, dtype=np.float64)
        bones_in_order = _parent_first(arm)
        index = {b.name: i for i, b in enumerate(bones_in_order)}
        raw = _raw_bones(arm_obj, mw, bones_in_order, warnings)
        eligible = {b.name for b in bones_in_order if b.use_deform or not options.deform_only}
        meshes: list[MeshPart] = []
        for obj in context.view_layer.objects:
            part = _mesh_part(obj, arm_obj, depsgraph, index, eligible, warnings)
            if part is not None:
                meshes.append(part)

    meta = _stored_meta(RigMeta, arm_obj, RIG_META_KEY, f"armature {arm_obj.name!r}", warnings)
    scale = float(np.cbrt(abs(np.linalg.det(mw[:3, :3]))))
    return ArmatureData(name=arm_obj.name, bones=raw, meshes=meshes, meta=meta, world_scale=scale), warnings


def _raw_bones(arm_obj: bpy.types.Object, mw: np.ndarray, bones_in_order: list[bpy.types.Bone],
               warnings: list[str]) -> list[RawBone]:
    """Each bone (parent first) in world space: head, orthonormal frame, length, IK limits and
    locks, its BoneMeta; RigError naming a bone whose matrix is not finite."""
    raw: list[RawBone] = []
    nonuniform = False
    for b in bones_in_order:
        ml = np.array(b.matrix_local, dtype=np.float64)
        m = mw @ ml
        try:
            if not np.all(np.isfinite(m)):
                raise RigError(NOT_FINITE_BONE)
            rot, uniform = orthonormal_bone_frame(m[:3, :3])
        except RigError as exc:
            raise RigError(f"armature {arm_obj.name!r}, bone {b.name!r}: {exc}") from None
        nonuniform |= not uniform
        head = mw[:3, :3] @ np.array(b.head_local) + mw[:3, 3]
        tail = mw[:3, :3] @ np.array(b.tail_local) + mw[:3, 3]
        pb = arm_obj.pose.bones[b.name]
        limits = {a: (float(getattr(pb, f"ik_min_{a}")), float(getattr(pb, f"ik_max_{a}")))
                  for a in "xyz" if getattr(pb, f"use_ik_limit_{a}")}
        locked = tuple(a for a in "xyz" if getattr(pb, f"lock_ik_{a}"))
        raw.append(RawBone(name=b.name, parent=b.parent.name if b.parent else None, head=head, rot=rot,
                           length=float(np.linalg.norm(tail - head)), deform=b.use_deform,
                           ik_limits=limits, ik_locked=locked,
                           meta=_stored_meta(BoneMeta, pb, BONE_META_KEY, f"bone {b.name!r}", warnings)))
    if nonuniform:
        warnings.append(f"armature {arm_obj.name!r} is scaled non-uniformly (or its bones are sheared); "
                        f"bone frames were made orthonormal, keeping each bone's direction and roll")
    return raw


def _stored_meta(cls, holder, key: str, what: str, warnings: list[str]):
    """``cls.from_json`` of the JSON that Add Humanoid stored on ``holder[key]`` (a pose bone or
    the armature object); None when there is none, or (with a warning naming ``what``) a bad one."""
    if key not in holder.keys():
        return None
    try:
        return cls.from_json(str(holder[key]))
    except RigError as exc:
        warnings.append(f"{what}: {exc}; ignored")
        return None


def _mesh_part(obj: bpy.types.Object, arm_obj: bpy.types.Object, depsgraph, index: dict[str, int],
               eligible: set[str], warnings: list[str]) -> Optional[MeshPart]:
    """A mesh skinned to the armature or parented to one of its bones as a MeshPart (its world
    vertices, each owned by the bone of its largest eligible weight, -1 none); None for any other object."""
    if obj.type != "MESH":
        return None
    skinned = _skins(obj, arm_obj)
    bone_parented = obj.parent is arm_obj and obj.parent_type == "BONE" and obj.parent_bone in index
    if not (skinned or bone_parented):
        if obj.parent is arm_obj:
            warnings.append(f"mesh {obj.name!r} is a child of the armature but neither parented to "
                            f"a bone nor skinned (Armature modifier); ignored")
        return None
    world, tris, weights, group_names = _evaluated_mesh(obj, depsgraph)
    owner = np.full(len(world), -1, dtype=np.int64)
    if skinned:
        bone_of_group = [index[g] if g in index and g in eligible else -1 for g in group_names]
        owner = _owners(len(world), weights, np.array(bone_of_group, dtype=np.int64))
        declared = tuple(g for g in group_names if g in index)
        if bone_parented:
            owner[owner < 0] = index[obj.parent_bone]
            declared += (obj.parent_bone,)
    else:
        owner[:] = index[obj.parent_bone]
        declared = (obj.parent_bone,)
    return MeshPart(name=obj.name, vertices=world, triangles=tris, owner=owner, groups=declared)


def _owners(n: int, weights: np.ndarray, bone_of_group: np.ndarray) -> np.ndarray:
    """Each of ``n`` vertices' bone: that of its largest weight (above WEIGHT_EPSILON) among groups
    naming an eligible bone (``bone_of_group`` >= 0), the first such group on a tie; -1 none."""
    owner = np.full(n, -1, dtype=np.int64)
    vert, group, w = weights[:, 0].astype(np.int64), weights[:, 1].astype(np.int64), weights[:, 2]
    known = (group >= 0) & (group < len(bone_of_group))
    bone = np.full(len(w), -1, dtype=np.int64)
    bone[known] = bone_of_group[group[known]]
    keep = (bone >= 0) & (w > WEIGHT_EPSILON)
    vert, bone, w, order = vert[keep], bone[keep], w[keep], np.arange(len(keep))[keep]
    ranked = np.lexsort((order, -w, vert))            # per vertex: largest weight first, then Blender's order
    first = ranked[np.r_[True, vert[ranked][1:] != vert[ranked][:-1]]] if len(ranked) else ranked
    owner[vert[first]] = bone[first]
    return owner


def extract_rigspec(context: bpy.types.Context, arm_obj: Optional[bpy.types.Object] = None,
                    options: Optional[ImportOptions] = None) -> tuple[RigSpec, list[str]]:
    """The RigSpec of an armature (default: the active one) and the warnings to show the user."""
    arm_obj = arm_obj or find_armature(context)
    if arm_obj.type != "ARMATURE":
        raise RigError(f"{arm_obj.name!r} is not an armature")
    options = options or ImportOptions()
    if context.mode != "OBJECT" and bpy.ops.object.mode_set.poll():
        bpy.ops.object.mode_set(mode="OBJECT")   # edit-mode changes reach the bones only in object mode
    data, warnings = armature_data(context, arm_obj, options)
    spec, more = rigspec_from_armature(data, options)
    return spec, warnings + more
