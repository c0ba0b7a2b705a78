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
