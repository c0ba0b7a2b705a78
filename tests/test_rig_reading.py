"""Reading the rigs users have (plain data, no bpy): Rigify's DEF-under-ORG hierarchy, Mixamo's
_End leaves, twist/segment/helper merges listed in the RigSpec, and bad rigs refused naming the bone."""

import json

import numpy as np
import pytest

from blender_hierneat.sim.rig.armature import (MAX_BODIES, REASON_END, REASON_HELPER, REASON_TWIST,
                                                  REASON_UNWEIGHTED_LEAF, ArmatureData, ImportOptions, MeshPart,
                                                  RawBone, rigspec_from_armature)
from blender_hierneat.sim.rig.build import bone_frame
from blender_hierneat.sim.rig.spec import RigError, RigSpec

# Rigify's generated layout (the parents as a generated Basic Human rig has them), facing -Y:
# name -> (parent, head, tail, deform)
RIGIFY = {
    "root": (None, (0, 0, 0), (0, 0.3, 0), False),
    "ORG-spine": ("root", (0, 0, 1.0), (0, 0, 1.1), False),
    "DEF-spine": ("root", (0, 0, 1.0), (0, 0, 1.1), True),
    "ORG-spine.001": ("ORG-spine", (0, 0, 1.1), (0, 0, 1.4), False),
    "DEF-spine.001": ("DEF-spine", (0, 0, 1.1), (0, 0, 1.4), True),
    "DEF-spine.006": ("DEF-spine.001", (0, 0, 1.45), (0, 0, 1.7), True),
    "ORG-pelvis.L": ("ORG-spine", (0, 0, 1.0), (0.12, -0.05, 1.1), False),
    "DEF-pelvis.L": ("ORG-pelvis.L", (0, 0, 1.0), (0.12, -0.05, 1.1), True),
    "ORG-breast.R": ("ORG-spine.001", (-0.1, -0.05, 1.3), (-0.1, -0.15, 1.3), False),
    "DEF-breast.R": ("ORG-breast.R", (-0.1, -0.05, 1.3), (-0.1, -0.15, 1.3), True),
    "ORG-shoulder.R": ("ORG-spine.001", (-0.02, 0, 1.4), (-0.18, 0, 1.4), False),
    "DEF-shoulder.R": ("ORG-shoulder.R", (-0.02, 0, 1.4), (-0.18, 0, 1.4), True),
    "DEF-upper_arm.R": ("ORG-shoulder.R", (-0.2, 0, 1.4), (-0.32, 0, 1.3), True),
    "DEF-upper_arm.R.001": ("DEF-upper_arm.R", (-0.32, 0, 1.3), (-0.45, 0, 1.2), True),
    "DEF-forearm.R": ("DEF-upper_arm.R.001", (-0.45, 0, 1.2), (-0.65, 0, 1.0), True),
    "DEF-hand.R": ("DEF-forearm.R", (-0.65, 0, 1.0), (-0.72, 0, 0.92), True),
    "MCH-thigh_parent.L": ("ORG-spine", (0.1, 0, 1.0), (0.1, 0, 0.9), False),
    "ORG-heel.02.L": ("ORG-spine", (0.05, 0.05, 0.0), (0.15, 0.05, 0.0), False),
}
for side, x in (("L", 0.1), ("R", -0.1)):
    RIGIFY.update({
        f"DEF-thigh.{side}": ("ORG-spine", (x, 0, 1.0), (x, 0, 0.78), True),
        f"DEF-thigh.{side}.001": (f"DEF-thigh.{side}", (x, 0, 0.78), (x, 0, 0.55), True),
        f"DEF-shin.{side}": (f"DEF-thigh.{side}.001", (x, 0, 0.55), (x, 0, 0.1), True),
        f"DEF-foot.{side}": (f"DEF-shin.{side}", (x, 0, 0.1), (x, -0.12, 0.03), True),
        f"DEF-toe.{side}": (f"DEF-foot.{side}", (x, -0.12, 0.03), (x, -0.2, 0.03), True),
    })


def armature(layout, *, weighted=None, groups_only=(), nan_in=None, name="Armature"):
    """ArmatureData of ``layout`` (parent-first order made here), one skinned mesh with a blob of
    vertices per weighted bone (default: every deform bone) and an empty group for ``groups_only``."""
    order, placed = [], set()
    while len(order) < len(layout):
        for n, (p, *_rest) in layout.items():
            if n not in placed and (p is None or p in placed):
                order.append(n)
                placed.add(n)
    bones = []
    for n in order:
        p, head, tail, deform = layout[n]
        d = np.subtract(tail, head)
        up = (0, -1, 0) if abs(d[2]) > 0.5 * np.linalg.norm(d) else (0, 0, 1)
        bones.append(RawBone(name=n, parent=p, head=np.array(head, float), rot=bone_frame(head, tail, up),
                             length=float(np.linalg.norm(d)), deform=deform))
    weighted = [n for n in order if layout[n][3]] if weighted is None else weighted
    verts, owner = [], []
    rng = np.random.default_rng(0)
    for i, b in enumerate(bones):
        if b.name not in weighted:
            continue
        t = rng.uniform(0, 1, 12)
        v = b.head + np.outer(t, b.rot[:, 1] * b.length) + rng.normal(scale=0.03, size=(12, 3))
        verts.append(v)
        owner += [i] * 12
    verts = np.concatenate(verts)
    if nan_in is not None:
        verts[owner.index(order.index(nan_in))] = np.nan
    tris = np.array([(k, k + 1, k + 2) for k in range(0, len(verts) - 2, 3)])
    groups = tuple(weighted) + tuple(groups_only)
    return ArmatureData(name, bones, [MeshPart("Body", verts, tris, np.array(owner), groups)])


def merged(spec):
    return {m.bone: (m.body, m.reason) for m in spec.merged_bones}


def test_rigify_deform_hierarchy_resolves_through_org_parents():
    spec, warnings = rigspec_from_armature(armature(RIGIFY))
    parent = {b.name: b.parent for b in spec.bodies}
    assert spec.bodies[0].name == "DEF-spine" and spec.roles.pelvis == "DEF-spine"
    assert parent["DEF-thigh.L"] == "DEF-spine"           # DEF-thigh.L -> ORG-spine -> DEF-spine
    assert parent["DEF-shoulder.R"] == "DEF-spine.001"    # its ORG twin is skipped: ORG-spine.001's DEF twin
    assert parent["DEF-upper_arm.R"] == "DEF-shoulder.R"  # ORG-shoulder.R -> DEF-shoulder.R
    assert parent["DEF-shin.L"] == "DEF-thigh.L"          # through the merged segment
    assert spec.roles.head == "DEF-spine.006" and spec.roles.right_hand == "DEF-hand.R"
    assert spec.roles.left_toes == "DEF-toe.L"
    assert not any("separate trees" in w for w in warnings)


def test_segment_and_helper_bones_merge_and_are_listed():
    spec, _ = rigspec_from_armature(armature(RIGIFY))
    names = {b.name for b in spec.bodies}
    assert not names & {"DEF-thigh.L.001", "DEF-upper_arm.R.001", "DEF-pelvis.L", "DEF-breast.R"}
    m = merged(spec)
    assert m["DEF-thigh.L.001"] == ("DEF-thigh.L", "segment of 'DEF-thigh.L'")
    assert m["DEF-upper_arm.R.001"] == ("DEF-upper_arm.R", "segment of 'DEF-upper_arm.R'")
    assert m["DEF-pelvis.L"] == ("DEF-spine", REASON_HELPER)
    assert m["DEF-breast.R"] == ("DEF-spine.001", REASON_HELPER)
    assert not any(b.startswith(("ORG-", "MCH-", "root")) for b in m)   # controls without vertices: not merges
    thigh = spec.body("DEF-thigh.L")
    assert abs(thigh.length - 0.45) < 1e-9                     # main + segment, head to the segment's tail
    assert len(thigh.mesh.vertices) == 24                      # its 12 vertices and the segment's 12
    # the merge list survives the JSON file
    again = RigSpec.from_json(spec.to_json())
    assert again.merged_bones == spec.merged_bones


def test_keep_twist_bones_keeps_segments_as_bodies():
    spec, _ = rigspec_from_armature(armature(RIGIFY), ImportOptions(keep_twist_bones=True))
    assert spec.body("DEF-thigh.L.001").parent == "DEF-thigh.L"
    assert spec.body("DEF-shin.L").parent == "DEF-thigh.L.001"
    assert "DEF-thigh.L.001" not in merged(spec)
    assert merged(spec)["DEF-pelvis.L"][1] == REASON_HELPER      # helpers still merge


def _mixamo():
    """Mixamo names with _End leaves (weighted a little, as automatic weights does) and fingers."""
    n = "mixamorig:"
    rig = {
        f"{n}Hips": (None, (0, 0, 1.0), (0, 0, 1.1), True),
        f"{n}Spine": (f"{n}Hips", (0, 0, 1.1), (0, 0, 1.4), True),
        f"{n}Head": (f"{n}Spine", (0, 0, 1.45), (0, 0, 1.65), True),
        f"{n}HeadTop_End": (f"{n}Head", (0, 0, 1.65), (0, 0, 1.75), True),
        f"{n}RightArm": (f"{n}Spine", (-0.2, 0, 1.4), (-0.45, 0, 1.2), True),
        f"{n}RightForeArm": (f"{n}RightArm", (-0.45, 0, 1.2), (-0.65, 0, 1.0), True),
        f"{n}RightHand": (f"{n}RightForeArm", (-0.65, 0, 1.0), (-0.72, 0, 0.92), True),
        f"{n}RightHandIndex1": (f"{n}RightHand", (-0.72, 0, 0.92), (-0.75, 0, 0.88), True),
        f"{n}RightHandIndex4": (f"{n}RightHandIndex1", (-0.75, 0, 0.88), (-0.77, 0, 0.86), True),
    }
    for side, x in (("Left", 0.1), ("Right", -0.1)):
        rig.update({
            f"{n}{side}UpLeg": (f"{n}Hips", (x, 0, 1.0), (x, 0, 0.55), True),
            f"{n}{side}Leg": (f"{n}{side}UpLeg", (x, 0, 0.55), (x, 0, 0.1), True),
            f"{n}{side}Foot": (f"{n}{side}Leg", (x, 0, 0.1), (x, -0.12, 0.03), True),
            f"{n}{side}ToeBase": (f"{n}{side}Foot", (x, -0.12, 0.03), (x, -0.2, 0.03), True),
            f"{n}{side}Toe_End": (f"{n}{side}ToeBase", (x, -0.2, 0.03), (x, -0.25, 0.03), True),
        })
    return rig


def test_mixamo_end_leaves_and_fingers_merge():
    spec, _ = rigspec_from_armature(armature(_mixamo()))
    names = [b.name for b in spec.bodies]
    assert not any(n.endswith("_End") or "Index" in n for n in names)
    assert len(names) == 14
    m = merged(spec)
    assert m["mixamorig:HeadTop_End"] == ("Head", REASON_END)
    assert m["mixamorig:LeftToe_End"] == ("LeftToeBase", REASON_END)
    assert m["mixamorig:RightHandIndex4"][0] == "RightHand"
    assert spec.roles.left_toes == "LeftToeBase"


def test_unweighted_leaves_merge_but_unweighted_role_leaves_keep_a_capsule():
    rig = _mixamo()
    rig["mixamorig:Spine_Tail"] = ("mixamorig:Spine", (0, 0.1, 1.3), (0, 0.2, 1.3), True)
    weighted = [n for n in rig if n not in ("mixamorig:Spine_Tail", "mixamorig:Head", "mixamorig:HeadTop_End")]
    spec, warnings = rigspec_from_armature(armature(rig, weighted=weighted,
                                                    groups_only=("mixamorig:Spine_Tail", "mixamorig:Head")))
    assert merged(spec)["mixamorig:Spine_Tail"] == ("Spine", REASON_UNWEIGHTED_LEAF)
    assert spec.body("Head").mesh is None and spec.body("Head").colliders[0].type == "capsule"
    assert any("'mixamorig:Head'" in w and "capsule along the bone" in w for w in warnings)
    assert not any("Spine_Tail" in w for w in warnings)


def _unreal():
    rig = {
        "root": (None, (0, 0, 0), (0, 0.2, 0), True),
        "pelvis": ("root", (0, 0, 1.0), (0, 0, 1.1), True),
        "spine_01": ("pelvis", (0, 0, 1.1), (0, 0, 1.4), True),
        "head": ("spine_01", (0, 0, 1.45), (0, 0, 1.7), True),
        "upperarm_r": ("spine_01", (-0.2, 0, 1.4), (-0.45, 0, 1.2), True),
        "upperarm_twist_01_r": ("upperarm_r", (-0.3, 0, 1.32), (-0.4, 0, 1.24), True),
        "lowerarm_r": ("upperarm_r", (-0.45, 0, 1.2), (-0.65, 0, 1.0), True),
        "hand_r": ("lowerarm_r", (-0.65, 0, 1.0), (-0.72, 0, 0.92), True),
        "ik_foot_root": ("root", (0, 0, 0), (0, 0.1, 0), True),
        "ik_foot_l": ("ik_foot_root", (0.1, 0, 0.1), (0.1, -0.1, 0.1), True),
    }
    for s, x in (("l", 0.1), ("r", -0.1)):
        rig.update({
            f"thigh_{s}": ("pelvis", (x, 0, 1.0), (x, 0, 0.55), True),
            f"thigh_twist_01_{s}": (f"thigh_{s}", (x, 0, 0.9), (x, 0, 0.7), True),
            f"calf_{s}": (f"thigh_{s}", (x, 0, 0.55), (x, 0, 0.1), True),
            f"foot_{s}": (f"calf_{s}", (x, 0, 0.1), (x, -0.12, 0.03), True),
            f"ball_{s}": (f"foot_{s}", (x, -0.12, 0.03), (x, -0.2, 0.03), True),
        })
    return rig


def test_unreal_twist_bones_merge_and_ik_bones_are_no_bodies():
    rig = _unreal()
    weighted = [n for n in rig if n not in ("root", "ik_foot_root", "ik_foot_l")]
    spec, _ = rigspec_from_armature(armature(rig, weighted=weighted, groups_only=("ik_foot_l", "root")))
    names = {b.name for b in spec.bodies}
    assert spec.bodies[0].name == "pelvis" and not names & {"root", "ik_foot_l", "upperarm_twist_01_r"}
    m = merged(spec)
    assert m["upperarm_twist_01_r"] == ("upperarm_r", REASON_TWIST)
    assert m["thigh_twist_01_l"] == ("thigh_l", REASON_TWIST)
    assert spec.roles.left_foot == "foot_l" and spec.roles.left_toes == "ball_l"
    kept, _ = rigspec_from_armature(armature(rig, weighted=weighted), ImportOptions(keep_twist_bones=True))
    assert kept.body("upperarm_twist_01_r").parent == "upperarm_r"


def test_character_creator_trees_under_an_unweighted_hip_are_joined_at_the_pelvis():
    p = "CC_Base_"
    rig = {
        f"{p}BoneRoot": (None, (0, 0, 0), (0, 0.2, 0), True),
        f"{p}Hip": (f"{p}BoneRoot", (0, 0, 1.02), (0, 0, 1.06), True),
        f"{p}Pelvis": (f"{p}Hip", (0, 0, 1.02), (0, 0, 0.95), True),
        f"{p}Waist": (f"{p}Hip", (0, 0, 1.06), (0, 0, 1.2), True),
        f"{p}Spine01": (f"{p}Waist", (0, 0, 1.2), (0, 0, 1.4), True),
        f"{p}NeckTwist01": (f"{p}Spine01", (0, 0, 1.4), (0, 0, 1.45), True),
        f"{p}Head": (f"{p}NeckTwist01", (0, 0, 1.45), (0, 0, 1.7), True),
        f"{p}R_Upperarm": (f"{p}Spine01", (-0.2, 0, 1.4), (-0.45, 0, 1.2), True),
        f"{p}R_UpperarmTwist01": (f"{p}R_Upperarm", (-0.25, 0, 1.36), (-0.35, 0, 1.28), True),
        f"{p}R_Forearm": (f"{p}R_Upperarm", (-0.45, 0, 1.2), (-0.65, 0, 1.0), True),
        f"{p}R_Hand": (f"{p}R_Forearm", (-0.65, 0, 1.0), (-0.72, 0, 0.92), True),
        f"{p}R_ElbowShareBone": (f"{p}R_Forearm", (-0.45, 0, 1.2), (-0.47, 0, 1.18), True),
    }
    for s, x in (("L", 0.1), ("R", -0.1)):
        rig.update({
            f"{p}{s}_Thigh": (f"{p}Pelvis", (x, 0, 1.0), (x, 0, 0.55), True),
            f"{p}{s}_Calf": (f"{p}{s}_Thigh", (x, 0, 0.55), (x, 0, 0.1), True),
            f"{p}{s}_Foot": (f"{p}{s}_Calf", (x, 0, 0.1), (x, -0.12, 0.03), True),
            f"{p}{s}_ToeBase": (f"{p}{s}_Foot", (x, -0.12, 0.03), (x, -0.2, 0.03), True),
        })
    weighted = [n for n in rig if n not in (f"{p}BoneRoot", f"{p}Hip")]
    spec, warnings = rigspec_from_armature(armature(rig, weighted=weighted))
    assert spec.bodies[0].name == f"{p}Pelvis" and spec.body(f"{p}Waist").parent == f"{p}Pelvis"
    assert any("'CC_Base_Hip' has no geometry" in w and "'CC_Base_Waist'" in w for w in warnings)
    assert spec.body(f"{p}NeckTwist01").parent == f"{p}Spine01"      # the neck: a twist bone of another part
    m = merged(spec)
    assert m[f"{p}R_UpperarmTwist01"] == (f"{p}R_Upperarm", REASON_TWIST)
    assert m[f"{p}R_ElbowShareBone"] == (f"{p}R_Forearm", REASON_HELPER)


# ------------------------------------------------------------------ bad rigs: one clear line naming the bone
def test_one_bone_armature():
    rig = {"Bone": (None, (0, 0, 0), (0, 0, 1), True)}
    with pytest.raises(RigError, match=r"armature 'Armature' has one bone \('Bone'\)"):
        rigspec_from_armature(armature(rig))


def test_no_legs_names_the_missing_roles():
    rig = {n: v for n, v in _mixamo().items() if "Leg" not in n and "Foot" not in n and "Toe" not in n}
    with pytest.raises(RigError, match=r"could not guess role\(s\) left_foot, right_foot, left_toes, "
                                       r"right_toes .*no bone reads as a leg"):
        rigspec_from_armature(armature(rig))


def test_quadruped_is_refused():
    # a dog-like rig: horizontal spine, four legs, the head in front of the pelvis
    rig = {"hips": (None, (0, 0.3, 0.6), (0, 0.2, 0.6), True),
           "spine": ("hips", (0, 0.2, 0.6), (0, -0.3, 0.62), True),
           "head": ("spine", (0, -0.3, 0.62), (0, -0.55, 0.7), True)}
    for s, x in (("L", 0.1), ("R", -0.1)):
        for leg, y, parent in (("", 0.3, "hips"), ("front_", -0.25, "spine")):
            rig.update({f"{leg}thigh.{s}": (parent, (x, y, 0.6), (x, y, 0.35), True),
                        f"{leg}shin.{s}": (f"{leg}thigh.{s}", (x, y, 0.35), (x, y, 0.08), True),
                        f"{leg}foot.{s}": (f"{leg}shin.{s}", (x, y, 0.08), (x, y - 0.08, 0.02), True)})
    rig["hand.R"] = ("front_foot.R", (-0.1, -0.33, 0.02), (-0.1, -0.38, 0.02), True)
    with pytest.raises(RigError, match=r"4 bones read as feet \('front_foot.L', 'front_foot.R', 'foot.L'"):
        rigspec_from_armature(armature(rig))
    two_feet = {n: v for n, v in rig.items() if not n.startswith("front_") and n != "hand.R"}
    two_feet["upper_arm.R"] = ("spine", (-0.1, -0.2, 0.6), (-0.1, -0.2, 0.55), True)
    two_feet["hand.R"] = ("upper_arm.R", (-0.1, -0.2, 0.55), (-0.1, -0.25, 0.5), True)
    with pytest.raises(RigError, match=r"not upright: the head 'head' is 0.10 m above the pelvis 'hips'"):
        rigspec_from_armature(armature(two_feet))


def test_nan_vertex_names_the_mesh_and_the_bone():
    with pytest.raises(RigError, match=r"mesh 'Body': vertex \d+ is not a finite number .*weighted to bone "
                                       r"'DEF-shin.L'"):
        rigspec_from_armature(armature(RIGIFY, nan_in="DEF-shin.L"))


def test_zero_length_body_bone():
    d = armature(RIGIFY)
    next(b for b in d.bones if b.name == "DEF-forearm.R").length = 0.0
    with pytest.raises(RigError, match=r"bone 'DEF-forearm.R' has zero length"):
        rigspec_from_armature(d)


def test_more_bodies_than_the_limit():
    rig = dict(_mixamo())
    parent = "mixamorig:Spine"
    for i in range(300):                           # a 300-bone weighted chain (a long tail)
        rig[f"tail.{i:03d}x"] = (parent, (0, 0.1 + 0.002 * i, 1.1), (0, 0.102 + 0.002 * i, 1.1), True)
        parent = f"tail.{i:03d}x"
    with pytest.raises(RigError, match=rf"\d+ bones would become bodies, more than {MAX_BODIES} "
                                       rf"\(the first beyond the limit: 'tail.\d+x'\)"):
        rigspec_from_armature(armature(rig))


def test_rigs_without_merges_keep_their_file_form():
    from blender_hierneat.sim.rig.files import find_rig

    spec = RigSpec.load(find_rig())
    assert spec.merged_bones == [] and "merged_bones" not in json.loads(spec.to_json())
    with pytest.raises(RigError, match=r"merged_bones\[0\]: bone 'x' is merged into unknown body 'nope'"):
        RigSpec.from_dict({**spec.to_dict(), "merged_bones": [{"bone": "x", "body": "nope", "reason": "?"}]})


def test_a_rescaled_rig_recomputes_the_masses_and_gains_stored_on_its_bones():
    from blender_hierneat.sim.rig.armature import BoneMeta, DofMeta

    def with_meta(scale):
        d = armature(_mixamo())
        d.world_scale = scale
        for b in d.bones:
            if b.parent is not None and b.name.endswith(("Leg", "Spine")):
                b.meta = BoneMeta(body=b.name.split(":")[1], mass=9.0, kind="knee",
                                  dofs=[DofMeta(name=f"{b.name}_x", axis=(1.0, 0.0, 0.0), range=(-1.0, 1.0),
                                                kp=555.0)])
        return d

    same, warnings = rigspec_from_armature(with_meta(1.0))
    assert same.body("LeftLeg").mass == 9.0 and same.body("LeftLeg").dofs[0].kp == 555.0
    assert not any("scaled" in w for w in warnings)
    big, warnings = rigspec_from_armature(with_meta(1.2))
    assert big.body("LeftLeg").mass != 9.0 and big.body("LeftLeg").dofs[0].kp != 555.0
    assert big.body("LeftLeg").dofs[0].name == "mixamorig:LeftLeg_x"          # names and axes are kept
    assert abs(big.total_mass - 70.0) < 1e-9
    assert any("scaled x1.2: the masses and gains stored on its bones" in w for w in warnings)
