"""Role and joint-kind guessing from bone names (pure Python, no bpy)."""

import pytest

from blender_hierneat.sim.rig.bone_names import classify_bone, sanitise_name, split_side, unique_names
from blender_hierneat.sim.rig.armature import guess_roles


@pytest.mark.parametrize("name, part, side", [
    # Mixamo
    ("mixamorig:Hips", "pelvis", None), ("mixamorig:Spine2", "spine", None), ("mixamorig:Neck", "neck", None),
    ("mixamorig:Head", "head", None), ("mixamorig:HeadTop_End", "end", None),
    ("mixamorig:LeftShoulder", "shoulder", "L"), ("mixamorig:RightArm", "upper_arm", "R"),
    ("mixamorig:RightForeArm", "forearm", "R"), ("mixamorig:RightHand", "hand", "R"),
    ("mixamorig:RightHandIndex1", "finger", "R"), ("mixamorig:LeftUpLeg", "thigh", "L"),
    ("mixamorig:LeftLeg", "shin", "L"), ("mixamorig:LeftFoot", "foot", "L"), ("mixamorig:LeftToeBase", "toes", "L"),
    ("mixamorig:LeftToe_End", "end", "L"),
    # Rigify deform bones
    ("DEF-spine", "pelvis", None), ("spine", "spine", None), ("ORG-spine", "pelvis", None), ("DEF-spine.002", "spine", None), ("DEF-spine.004", "neck", None),
    ("DEF-spine.006", "head", None), ("DEF-thigh.L", "thigh", "L"), ("DEF-thigh.L.001", "thigh", "L"),
    ("DEF-shin.R", "shin", "R"), ("DEF-foot.R", "foot", "R"), ("DEF-toe.L", "toes", "L"),
    ("DEF-upper_arm.R", "upper_arm", "R"), ("DEF-forearm.R.001", "forearm", "R"), ("DEF-hand.R", "hand", "R"),
    ("DEF-f_index.01.L", "finger", "L"), ("DEF-shoulder.R", "shoulder", "R"),
    # Unreal, 3ds Max Biped, Character Creator, plain
    ("pelvis", "pelvis", None), ("thigh_l", "thigh", "L"), ("calf_r", "shin", "R"), ("ball_l", "toes", "L"),
    ("upperarm_r", "upper_arm", "R"), ("lowerarm_r", "forearm", "R"), ("clavicle_l", "shoulder", "L"),
    ("Bip01 L Thigh", "thigh", "L"), ("Bip01 R Calf", "shin", "R"), ("Bip01 L Toe0", "toes", "L"),
    ("CC_Base_L_Foot", "foot", "L"), ("CC_Base_R_Hand", "hand", "R"),
    ("foot.L", "foot", "L"), ("Foot_R", "foot", "R"), ("LeftFoot", "foot", "L"), ("HandRight", "hand", "R"),
    ("Left_Knee", "shin", "L"), ("chest", "spine", None), ("head", "head", None), ("tail", "other", None),
    # VRM (VRoid), MMD's standard Japanese names
    ("J_Bip_C_Hips", "pelvis", None), ("J_Bip_L_UpperLeg", "thigh", "L"), ("J_Bip_R_LowerArm", "forearm", "R"),
    ("J_Bip_L_Foot", "foot", "L"), ("下半身", "pelvis", None), ("上半身2", "spine", None), ("頭", "head", None),
    ("左ひざ", "shin", "L"), ("左足首", "foot", "L"), ("右腕", "upper_arm", "R"), ("右ひじ", "forearm", "R"),
    ("右手首", "hand", "R"), ("左つま先", "end", "L"), ("右人指１", "finger", "R"),
    # helper bones: no role of their own, merged into their parent body
    ("DEF-pelvis.L", "helper", "L"), ("DEF-breast.R", "helper", "R"), ("ORG-heel.02.L", "helper", "L"),
    ("ik_foot_l", "helper", "L"), ("calf_correctiveRoot_l", "helper", "L"), ("CC_Base_L_ElbowShareBone", "helper", "L"),
    ("J_Sec_L_Bust1", "helper", None), ("DEF-jaw", "helper", None), ("DEF-ear.L", "helper", "L"),
    ("左足ＩＫ", "helper", "L"), ("センター", "helper", None),
])
def test_classify_common_naming_schemes(name, part, side):
    c = classify_bone(name)
    assert (c.part, c.side) == (part, side), name


def test_kinds_follow_the_gain_table():
    from blender_hierneat.sim.rig.build import GAIN_TABLE

    assert classify_bone("DEF-shin.L").kind == "knee"
    assert classify_bone("mixamorig:RightForeArm").kind == "elbow"
    assert classify_bone("foot_r").kind == "ankle"
    assert classify_bone("toes_l").kind == "toes"
    assert classify_bone("LeftUpLeg").kind == "hip"
    assert classify_bone("mixamorig:Spine1").kind == "spine"
    assert classify_bone("neck_01").kind == "neck"
    assert classify_bone("upperarm_l").kind == "shoulder"
    for name in ("x", "pelvis", "hand.R", "thigh.L", "spine"):
        assert classify_bone(name).kind in GAIN_TABLE


def test_split_side_keeps_the_stem():
    assert split_side("mixamorig:LeftUpLeg") == ("L", "UpLeg")
    assert split_side("DEF-thigh.L.001") == ("L", "thigh.001")
    assert split_side("spine") == (None, "spine")


def test_sanitise_and_unique():
    assert sanitise_name("mixamorig:LeftFoot") == "LeftFoot"
    assert sanitise_name("Left Foot") == "Left_Foot"
    assert sanitise_name("a/b\\c") == "a_b_c"
    names, warnings = unique_names(["Left Foot", "Left_Foot", "Left:Foot", "hips"])
    assert names == ["Left_Foot", "Left_Foot_2", "Foot", "hips"]
    assert len(warnings) == 1 and "Left_Foot_2" in warnings[0] and "'Left Foot'" in warnings[0]


MIXAMO = [("mixamorig:Hips", None), ("mixamorig:Spine", "mixamorig:Hips"), ("mixamorig:Spine1", "mixamorig:Spine"),
          ("mixamorig:Neck", "mixamorig:Spine1"), ("mixamorig:Head", "mixamorig:Neck"),
          ("mixamorig:RightShoulder", "mixamorig:Spine1"), ("mixamorig:RightArm", "mixamorig:RightShoulder"),
          ("mixamorig:RightForeArm", "mixamorig:RightArm"), ("mixamorig:RightHand", "mixamorig:RightForeArm"),
          ("mixamorig:LeftUpLeg", "mixamorig:Hips"), ("mixamorig:LeftLeg", "mixamorig:LeftUpLeg"),
          ("mixamorig:LeftFoot", "mixamorig:LeftLeg"), ("mixamorig:LeftToeBase", "mixamorig:LeftFoot"),
          ("mixamorig:RightUpLeg", "mixamorig:Hips"), ("mixamorig:RightLeg", "mixamorig:RightUpLeg"),
          ("mixamorig:RightFoot", "mixamorig:RightLeg"), ("mixamorig:RightToeBase", "mixamorig:RightFoot")]


def test_guess_roles_mixamo():
    roles = guess_roles(MIXAMO)
    assert roles == {"pelvis": "mixamorig:Hips", "head": "mixamorig:Head", "left_foot": "mixamorig:LeftFoot",
                     "right_foot": "mixamorig:RightFoot", "left_toes": "mixamorig:LeftToeBase",
                     "right_toes": "mixamorig:RightToeBase", "right_hand": "mixamorig:RightHand",
                     "right_shoulder": "mixamorig:RightArm"}


def test_guess_roles_fallbacks():
    bones = [("root", None), ("body", "root"), ("top", "body"), ("foot.L", "root"), ("tip.L", "foot.L"),
             ("foot.R", "root"), ("forearm.R", "body")]
    roles = guess_roles(bones, heights={"root": 1.0, "body": 1.3, "top": 1.7})
    assert roles["head"] == "top"               # the highest centre bone
    assert roles["left_toes"] == "tip.L"        # a child of the foot
    assert roles["right_toes"] is None          # nothing to guess: the caller decides
    assert roles["right_hand"] == "forearm.R"   # no hand: the forearm
    assert roles["right_shoulder"] is None


def test_twist_and_segment_bones():
    from blender_hierneat.sim.rig.bone_names import is_twist_bone, segment_base

    for name in ("upperarm_twist_01_l", "CC_Base_L_ForearmTwist01", "forearm_roll.L", "左腕捩", "Bip01 L UpperArmTwist"):
        assert is_twist_bone(name), name
    for name in ("mixamorig:LeftForeArm", "DEF-forearm.L.001", "CC_Base_L_Forearm", "controller"):
        assert not is_twist_bone(name), name
    names = {"DEF-thigh.L", "DEF-thigh.L.001", "DEF-spine", "DEF-spine.001"}
    assert segment_base("DEF-thigh.L.001", names) == "DEF-thigh.L"
    assert segment_base("DEF-thigh.L.002", names) == "DEF-thigh.L"
    assert segment_base("DEF-spine.001", names) == "DEF-spine"       # the reader also checks the part matches
    assert segment_base("DEF-shin.L.001", names) is None and segment_base("spine_01", names) is None
