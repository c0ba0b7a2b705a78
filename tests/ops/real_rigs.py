"""Characters built the way users get them, in bpy (from PyPI): a generated Rigify rig, a
Mixamo-style FBX import, and the default humanoid scaled to another height.

Each rig gets a body mesh made from its skeleton with a Skin modifier and skinned with
Blender's automatic weights (bone heat), as a user's character mesh would be. Used by
tests/ops/test_real_rigs.py (each rig built once per session and saved to a .blend) and by
benchmarks/bench_rigs.py. Imported as a plain module (tests/ops on sys.path); needs bpy.
"""

from __future__ import annotations

import math
from typing import Callable, Optional

import bpy
import numpy as np

from blender_hierneat.sim.rig.bone_names import classify_bone

# Skin radius (m, for a 1.75 m character) per body part; a bone's tail gets TAPER x its radius
# unless a connected child gives it another.
SKIN_RADIUS = {
    "pelvis": 0.13, "spine": 0.12, "neck": 0.05, "head": 0.09, "shoulder": 0.045, "upper_arm": 0.045,
    "forearm": 0.038, "hand": 0.03, "finger": 0.009, "thigh": 0.075, "shin": 0.05, "foot": 0.04,
    "toes": 0.03, "other": 0.04,
}
TAPER = 0.8
RIGIFY_MODULE = "rigify"


def _link(obj: bpy.types.Object) -> bpy.types.Object:
    bpy.context.scene.collection.objects.link(obj)
    return obj


def _select_only(objs: list, active) -> None:
    layer = bpy.context.view_layer
    for o in layer.objects:
        o.select_set(False)
    for o in objs:
        o.select_set(True)
    layer.objects.active = active


def skin_body(arm_obj: bpy.types.Object, include: Callable[[str], bool], *, height: float = 1.75,
              name: str = "Body") -> bpy.types.Object:
    """A body mesh around the bones ``include`` accepts: a Skin-modifier mesh on the skeleton
    (radii from SKIN_RADIUS by body part, scaled to ``height``), applied, then parented to the
    armature with automatic weights (bone heat), as a user skins a character."""
    bpy.context.view_layer.update()
    mw = np.array(arm_obj.matrix_world)
    k = height / 1.75
    verts: list[np.ndarray] = []
    radii: list[float] = []
    edges: list[tuple[int, int]] = []

    def vertex(p: np.ndarray, r: float) -> int:
        for i, q in enumerate(verts):
            if np.linalg.norm(q - p) < 1e-4:
                radii[i] = max(radii[i], r)
                return i
        verts.append(p)
        radii.append(r)
        return len(verts) - 1

    for b in arm_obj.data.bones:
        if not include(b.name):
            continue
        part = classify_bone(b.name).part
        r = SKIN_RADIUS.get(part, SKIN_RADIUS["other"]) * k
        head = mw[:3, :3] @ np.array(b.head_local) + mw[:3, 3]
        tail = mw[:3, :3] @ np.array(b.tail_local) + mw[:3, 3]
        edges.append((vertex(head, r), vertex(tail, r * TAPER)))
    me = bpy.data.meshes.new(f"{name}_skeleton")
    me.from_pydata([tuple(v) for v in verts], edges, [])
    me.update()
    skel = _link(bpy.data.objects.new(f"{name}_skeleton", me))
    mod = skel.modifiers.new("Skin", "SKIN")
    mod.use_smooth_shade = True
    skin = me.skin_vertices[0].data
    for i, r in enumerate(radii):
        skin[i].radius = (r, r)
    component = list(range(len(verts)))     # the Skin modifier builds only pieces with a root vertex

    def find(i: int) -> int:
        while component[i] != i:
            i = component[i]
        return i

    for a, b in edges:
        component[find(a)] = find(b)
    for i in range(len(verts)):
        skin[i].use_root = find(i) == i
    # One watertight surface (bone heat fails on the skin's overlapping, self-intersecting pieces)
    remesh = skel.modifiers.new("Remesh", "REMESH")
    remesh.mode = "VOXEL"
    remesh.voxel_size = 0.018 * k
    bpy.context.view_layer.update()
    depsgraph = bpy.context.evaluated_depsgraph_get()
    body_mesh = bpy.data.meshes.new_from_object(skel.evaluated_get(depsgraph))
    bpy.data.objects.remove(skel)
    bpy.data.meshes.remove(me)
    body = _link(bpy.data.objects.new(name, body_mesh))
    bpy.context.view_layer.update()
    _select_only([body, arm_obj], arm_obj)
    if bpy.context.mode != "OBJECT":
        bpy.ops.object.mode_set(mode="OBJECT")
    result = bpy.ops.object.parent_set(type="ARMATURE_AUTO")
    assert result == {"FINISHED"}, result
    assert len(body.vertex_groups) > 0, "automatic weights made no vertex groups"
    return body


# ------------------------------------------------------------------ Rigify
def rigify_available() -> Optional[str]:
    """None when Rigify can be enabled in this bpy, else why not."""
    try:
        result = bpy.ops.preferences.addon_enable(module=RIGIFY_MODULE)
    except Exception as exc:             # bpy raises RuntimeError for a missing add-on
        return f"enabling the bundled rigify add-on failed: {exc}"
    if result != {"FINISHED"} or not hasattr(bpy.ops.pose, "rigify_generate"):
        return f"enabling rigify returned {result}"
    return None


def rigify_rig() -> bpy.types.Object:
    """Rigify's Basic Human metarig, generated (222 bones, 35 DEF-), with a skinned body."""
    why = rigify_available()
    if why:
        raise RuntimeError(why)
    bpy.ops.object.armature_basic_human_metarig_add()
    meta = bpy.context.active_object
    bpy.ops.pose.rigify_generate()
    rig = bpy.context.active_object
    assert rig is not meta and rig.type == "ARMATURE", "Rigify did not generate a rig"
    meta.hide_set(True)
    skin_body(rig, lambda n: n.startswith("DEF-") and classify_bone(n).part != "helper", height=1.98)
    _select_only([rig], rig)
    return rig


# ------------------------------------------------------------------ Mixamo-style import
def mixamo_bones() -> dict[str, tuple[Optional[str], tuple, tuple]]:
    """Mixamo's skeleton (65 bones: ``mixamorig:`` names, ``_End`` leaves, four-bone finger chains),
    WORLD metres, Z up, facing -Y, A-pose: name -> (parent, head, tail)."""
    n = "mixamorig:"
    b: dict[str, tuple[Optional[str], tuple, tuple]] = {
        f"{n}Hips": (None, (0, 0, 1.00), (0, 0, 1.10)),
        f"{n}Spine": (f"{n}Hips", (0, 0, 1.10), (0, 0, 1.22)),
        f"{n}Spine1": (f"{n}Spine", (0, 0, 1.22), (0, 0, 1.36)),
        f"{n}Spine2": (f"{n}Spine1", (0, 0, 1.36), (0, 0, 1.50)),
        f"{n}Neck": (f"{n}Spine2", (0, 0, 1.50), (0, -0.01, 1.60)),
        f"{n}Head": (f"{n}Neck", (0, -0.01, 1.60), (0, -0.01, 1.78)),
        f"{n}HeadTop_End": (f"{n}Head", (0, -0.01, 1.78), (0, -0.01, 1.86)),
    }
    a = math.radians(35.0)
    down = np.array([math.cos(a), 0.0, -math.sin(a)])
    for side, s in (("Left", 1.0), ("Right", -1.0)):
        sx = np.array([s, 1.0, 1.0])
        shoulder = np.array([0.03, 0.0, 1.46])
        arm = np.array([0.17, 0.0, 1.47])
        elbow = arm + 0.27 * down
        wrist = elbow + 0.25 * down
        knuckle = wrist + 0.08 * down
        b[f"{n}{side}Shoulder"] = (f"{n}Spine2", tuple(shoulder * sx), tuple(arm * sx))
        b[f"{n}{side}Arm"] = (f"{n}{side}Shoulder", tuple(arm * sx), tuple(elbow * sx))
        b[f"{n}{side}ForeArm"] = (f"{n}{side}Arm", tuple(elbow * sx), tuple(wrist * sx))
        b[f"{n}{side}Hand"] = (f"{n}{side}ForeArm", tuple(wrist * sx), tuple(knuckle * sx))
        for finger, dy in (("Thumb", -0.035), ("Index", -0.018), ("Middle", 0.0), ("Ring", 0.016),
                           ("Pinky", 0.03)):
            start = (wrist + 0.03 * down if finger == "Thumb" else knuckle) + np.array([0.0, dy, 0.0])
            parent = f"{n}{side}Hand"
            for i in range(1, 5):
                end = start + 0.028 * down
                name = f"{n}{side}Hand{finger}{i}"
                b[name] = (parent, tuple(start * sx), tuple(end * sx))
                parent, start = name, end
        hip = np.array([0.09, 0.0, 0.99])
        knee = np.array([0.09, -0.01, 0.54])
        ankle = np.array([0.09, 0.02, 0.10])
        ball = np.array([0.09, -0.11, 0.025])
        tip = np.array([0.09, -0.18, 0.025])
        b[f"{n}{side}UpLeg"] = (f"{n}Hips", tuple(hip * sx), tuple(knee * sx))
        b[f"{n}{side}Leg"] = (f"{n}{side}UpLeg", tuple(knee * sx), tuple(ankle * sx))
        b[f"{n}{side}Foot"] = (f"{n}{side}Leg", tuple(ankle * sx), tuple(ball * sx))
        b[f"{n}{side}ToeBase"] = (f"{n}{side}Foot", tuple(ball * sx), tuple(tip * sx))
        b[f"{n}{side}Toe_End"] = (f"{n}{side}ToeBase", tuple(tip * sx), tuple((tip + [0, -0.05, 0]) * sx))
    return b


def mixamo_rig(name: str = "Armature") -> bpy.types.Object:
    """A Mixamo FBX import as Blender makes it: the armature object rotated 90 degrees about X and
    scaled 0.01, its bones in centimetres in armature space (Y up), with a skinned body."""
    arm = bpy.data.armatures.new(name)
    obj = _link(bpy.data.objects.new(name, arm))
    obj.rotation_euler = (math.pi / 2, 0.0, 0.0)
    bpy.context.view_layer.update()
    _select_only([obj], obj)
    bpy.ops.object.mode_set(mode="EDIT")
    for bname, (parent, head, tail) in mixamo_bones().items():
        eb = arm.edit_bones.new(bname)
        # world (X, Y, Z) = (x, -z, y) after the 90 degree turn about X; x 100 for centimetres
        eb.head = (100 * head[0], 100 * head[2], -100 * head[1])
        eb.tail = (100 * tail[0], 100 * tail[2], -100 * tail[1])
        if parent:
            eb.parent = arm.edit_bones[parent]
            eb.use_connect = bool(np.linalg.norm(np.subtract(eb.head, eb.parent.tail)) < 1e-3)
    bpy.ops.object.mode_set(mode="OBJECT")
    # Skinned at scale 1 (centimetres: Blender's bone heat fails on a 0.01-scale armature), then
    # scaled to 0.01 with its mesh: what an FBX import with Mixamo's own weights gives.
    skin_body(obj, lambda n: not n.endswith("_End"), height=175.0)
    obj.scale = (0.01, 0.01, 0.01)
    bpy.context.view_layer.update()
    _select_only([obj], obj)
    return obj


# ------------------------------------------------------------------ the default humanoid, rescaled
def scaled_humanoid(height: float) -> bpy.types.Object:
    """The default humanoid (Add Humanoid) with its object scaled to ``height`` metres."""
    assert bpy.ops.hierneat.add_humanoid() == {"FINISHED"}
    obj = bpy.context.active_object
    k = height / 1.75
    obj.scale = (k, k, k)
    bpy.context.view_layer.update()
    _select_only([obj], obj)
    return obj


BUILDERS = {
    "rigify": rigify_rig,
    "mixamo": mixamo_rig,
    "humanoid_150cm": lambda: scaled_humanoid(1.5),
    "humanoid_210cm": lambda: scaled_humanoid(2.1),
}


def build_blend(name: str, path: str) -> str:
    """Build rig ``name`` (a key of BUILDERS) in an empty file and save it to ``path``."""
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    obj = BUILDERS[name]()
    obj.name = obj.name if name != "rigify" else "rig"
    bpy.ops.wm.save_as_mainfile(filepath=path)
    return path
