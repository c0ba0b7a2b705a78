"""RigSpec -> Blender armature with one mesh object per body (``hierneat.add_humanoid``).

The armature object sits at the world origin, unrotated and unscaled, so every
bone's rest frame (``bone.matrix_local``) is its body's world frame: the head at
the body origin, +Y along the bone, the roll set through ``EditBone.matrix``.
Each body's mesh (given in the body frame) becomes an object parented to its
bone (parent type BONE) whose world matrix is the bone's. A body without a
mesh gets one made from its collider, so exporting the armature again finds
the same collider.

What Blender cannot hold (DoF names, gains, springs, masses, the hand site)
is stored as JSON custom properties (``pose_bone["hierneat"]``,
``object["hierneat_rig"]``); DoF ranges also go to the bone IK limits, which
win on export if the user edits them.
"""

from __future__ import annotations

import math

import bpy
import numpy as np
from mathutils import Matrix

from ..sim.rig.armature import BoneMeta, DofMeta, RigMeta
from ..sim.rig.bone_names import classify_bone
from ..sim.rig.spec import Body, Collider, RigSpec
from ..sim.util.geometry import forward_kinematics, quat_to_mat

BONE_META_KEY = "hierneat"
RIG_META_KEY = "hierneat_rig"
_AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}


def world_frames(spec: RigSpec) -> dict[str, np.ndarray]:
    """Rest frames of every body in world space, as 4x4 matrices."""
    xpos, xquat = forward_kinematics(spec.bodies)
    out: dict[str, np.ndarray] = {}
    for body, pos, q in zip(spec.bodies, xpos, xquat):
        m = np.eye(4)
        m[:3, :3] = quat_to_mat(q)
        m[:3, 3] = pos
        out[body.name] = m
    return out


def collider_mesh(c: Collider, segments: int = 8, rings: int = 3) -> tuple[np.ndarray, list[tuple[int, ...]]]:
    """A closed mesh of a collider in its body frame whose bounding box is the collider's box.

    Capsule: rings of ``segments`` vertices (angles multiples of 360/segments,
    so the extremes lie on the axes) and two poles.
    """
    if c.type == "box":
        hx, hy, hz = c.size
        verts = np.array([(x, y, z) for x in (-hx, hx) for y in (-hy, hy) for z in (-hz, hz)], float)
        faces = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    else:
        r, h = c.size
        step = (math.pi / 2) / rings
        profile = [(r * math.cos(-math.pi / 2 + k * step), -h + r * math.sin(-math.pi / 2 + k * step))
                   for k in range(1, rings + 1)]                      # lower hemisphere, ends at the equator
        first_upper = 1 if h < 1e-9 else 0                             # no second equator for a sphere
        profile += [(r * math.cos(k * step), h + r * math.sin(k * step)) for k in range(first_upper, rings)]
        verts_l = [(0.0, 0.0, -h - r)]
        for rr, zz in profile:
            for s in range(segments):
                t = 2 * math.pi * s / segments
                verts_l.append((rr * math.cos(t), rr * math.sin(t), zz))
        verts_l.append((0.0, 0.0, h + r))
        verts = np.array(verts_l, float)
        top = len(verts_l) - 1
        faces = [(0, 1 + (s + 1) % segments, 1 + s) for s in range(segments)]
        for k in range(len(profile) - 1):
            b0, b1 = 1 + k * segments, 1 + (k + 1) * segments
            faces += [(b0 + s, b0 + (s + 1) % segments, b1 + (s + 1) % segments, b1 + s) for s in range(segments)]
        last = 1 + (len(profile) - 1) * segments
        faces += [(last + s, last + (s + 1) % segments, top) for s in range(segments)]
    rot = quat_to_mat(c.quat)
    verts = verts @ rot.T + np.asarray(c.pos, float)
    return verts, faces


def _ensure_object_mode(context: bpy.types.Context) -> None:
    if context.mode != "OBJECT" and bpy.ops.object.mode_set.poll():
        bpy.ops.object.mode_set(mode="OBJECT")


def _set_ik_limits(pb: bpy.types.PoseBone, body: Body) -> None:
    """Put the DoF ranges on the bone's IK limits (axes X/Y/Z only); lock axes without a DoF."""
    found = set()
    for d in body.dofs:
        for a, vec in _AXES.items():
            if np.allclose(d.axis, vec, atol=1e-6):
                found.add(a)
                lo, hi = d.range
                if lo <= 0.0 <= hi and hi - lo > 0 and -math.pi <= lo and hi <= math.pi:
                    setattr(pb, f"use_ik_limit_{a}", True)
                    setattr(pb, f"ik_min_{a}", lo)
                    setattr(pb, f"ik_max_{a}", hi)
    if body.parent is not None and len(found) == len(body.dofs):
        for a in _AXES:
            setattr(pb, f"lock_ik_{a}", a not in found)


def build_armature(context: bpy.types.Context, spec: RigSpec, *, name: str | None = None) -> bpy.types.Object:
    """Create the armature object and the body meshes of ``spec`` in the active collection.

    Returns the armature object (made active and selected).
    """
    _ensure_object_mode(context)
    collection = context.collection or context.scene.collection
    frames = world_frames(spec)
    arm = bpy.data.armatures.new(name or spec.name)
    obj = bpy.data.objects.new(name or spec.name, arm)
    collection.objects.link(obj)
    for o in context.view_layer.objects:
        o.select_set(False)
    context.view_layer.objects.active = obj
    obj.select_set(True)

    bone_name = {b.name: b.bone for b in spec.bodies}
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        for body in spec.bodies:
            eb = arm.edit_bones.new(body.bone)
            eb.head = (0.0, 0.0, 0.0)
            eb.tail = (0.0, body.length, 0.0)
            eb.matrix = Matrix(frames[body.name].tolist())
            eb.use_deform = True
            if body.parent is not None:
                eb.parent = arm.edit_bones[bone_name[body.parent]]
                eb.use_connect = False
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")

    obj[RIG_META_KEY] = RigMeta(name=spec.name, hand_site=tuple(spec.hand_site), notes=spec.notes).to_json()
    for body in spec.bodies:
        pb = obj.pose.bones[body.bone]
        pb.rotation_mode = "QUATERNION"
        pb[BONE_META_KEY] = BoneMeta(
            body=body.name, mass=body.mass, kind=classify_bone(body.bone).kind,
            dofs=[DofMeta(name=d.name, axis=tuple(d.axis), range=tuple(d.range), kp=d.kp, stiffness=d.stiffness,
                          damping=d.damping, armature=d.armature) for d in body.dofs]).to_json()
        _set_ik_limits(pb, body)

    for body in spec.bodies:
        if body.mesh is not None:
            verts = np.asarray(body.mesh.vertices, float)
            faces = [tuple(f) for f in body.mesh.faces]
        else:
            verts, faces = collider_mesh(body.colliders[0])
        me = bpy.data.meshes.new(f"{body.name}_mesh")
        me.from_pydata(verts.tolist(), [], faces)
        me.update()
        mo = bpy.data.objects.new(f"{body.name}_mesh", me)
        collection.objects.link(mo)
        mo.parent = obj
        mo.parent_type = "BONE"
        mo.parent_bone = body.bone
        # Bone parenting puts the child at the bone's tail; undo that so the mesh's
        # object frame is the bone frame.
        mo.matrix_parent_inverse = Matrix.Translation((0.0, -arm.bones[body.bone].length, 0.0))
    context.view_layer.update()
    return obj
