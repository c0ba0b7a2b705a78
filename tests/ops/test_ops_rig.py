"""add_humanoid and export_mjcf: round trips, foreign armatures, bad scenes."""

import math

import numpy as np
import pytest

from ops_helpers import (BIPED, BPY_REASON, DEFAULT_RIG, activate, assert_same_spec, make_armature,
                         parent_meshes_to_bones, skin_mesh, small_spec)

bpy = pytest.importorskip("bpy", reason=BPY_REASON)
from ops_helpers import addon, fresh_blender_file  # noqa: E402,F401 - fixtures

from blender_hierneat.ops.rig_extract import extract_rigspec  # noqa: E402
from blender_hierneat.sim.rig.armature import ImportOptions  # noqa: E402
from blender_hierneat.sim.rig.spec import RigSpec  # noqa: E402


def _export_json(tmp_path, name="rig.json"):
    path = str(tmp_path / name)
    assert bpy.ops.hierneat.export_mjcf(filepath=path) == {"FINISHED"}
    return RigSpec.load(path)


def test_add_humanoid_then_export_gives_back_the_default_rig(tmp_path):
    assert bpy.ops.hierneat.add_humanoid() == {"FINISHED"}
    obj = bpy.context.active_object
    assert obj.type == "ARMATURE" and len(obj.data.bones) == 16
    meshes = [o for o in bpy.data.objects if o.type == "MESH"]
    assert len(meshes) == 16 and all(o.parent is obj and o.parent_type == "BONE" for o in meshes)
    ref = RigSpec.load(DEFAULT_RIG)
    # bone rest frames are the body world frames
    from blender_hierneat.ops.rig_create import world_frames

    frames = world_frames(ref)
    for body in ref.bodies:
        assert np.allclose(np.array(obj.data.bones[body.bone].matrix_local), frames[body.name], atol=1e-6)
    assert_same_spec(ref, _export_json(tmp_path))
    # the panel's role fields were filled
    assert bpy.context.scene.hierneat.rig.role_right_hand == ref.roles.right_hand


def test_round_trip_of_a_rig_with_meshless_bodies(tmp_path):
    spec = small_spec(meshless=("head", "hand.R"))
    src = tmp_path / "small.json"
    spec.save(str(src))
    assert bpy.ops.hierneat.add_humanoid(filepath=str(src)) == {"FINISHED"}
    back = _export_json(tmp_path)
    # meshless bodies get a mesh made from their collider, which exports to the same collider
    for name in ("head", "hand.R"):
        assert back.body(name).mesh is not None
        back.body(name).mesh = None
    assert_same_spec(spec, back)


def test_export_mjcf_equals_the_sim_model(tmp_path):
    mujoco = pytest.importorskip("mujoco")
    from blender_hierneat.sim.physics.mjcf import build_mjcf

    assert bpy.ops.hierneat.add_humanoid() == {"FINISHED"}
    path = tmp_path / "humanoid.xml"
    assert bpy.ops.hierneat.export_mjcf(filepath=str(path)) == {"FINISHED"}
    ours = mujoco.MjModel.from_xml_path(str(path))
    ref = mujoco.MjModel.from_xml_string(build_mjcf(RigSpec.load(DEFAULT_RIG)))
    for field in ("nbody", "njnt", "ngeom", "nu", "nq", "nmesh"):
        assert getattr(ours, field) == getattr(ref, field), field
    for field in ("body_pos", "body_mass", "body_inertia", "geom_size", "geom_pos", "jnt_range",
                  "jnt_axis", "actuator_gainprm", "dof_armature", "qpos0", "key_qpos"):
        assert np.allclose(getattr(ours, field), getattr(ref, field), atol=1e-5), field
    # q and -q are the same rotation: compare body rotations, not the sign of their quaternions
    dots = np.abs(np.sum(ours.body_quat * ref.body_quat, axis=1))
    assert np.allclose(dots, 1.0, atol=1e-5), dots
    data = mujoco.MjData(ours)
    mujoco.mj_step(ours, data)
    assert np.all(np.isfinite(data.qpos))


def _biped_frames_equal(spec, tol=1e-5):
    from ops_helpers import bone_rot

    world = {}
    for name, (parent, head, tail) in BIPED.items():
        world[name] = (np.asarray(head, float), bone_rot(head, tail))
    from blender_hierneat.ops.rig_create import world_frames

    frames = world_frames(spec)
    for body in spec.bodies:
        head, rot = world[body.bone]
        assert np.allclose(frames[body.name][:3, 3], head, atol=tol), body.name
        assert np.allclose(frames[body.name][:3, :3], rot, atol=tol), body.name
        assert abs(body.length - np.linalg.norm(np.subtract(BIPED[body.bone][2], head))) < tol


@pytest.mark.parametrize("scale, rot_x, rot_z", [(1.0, 0.0, 0.0), (0.01, 0.0, 0.0), (0.01, 0.0, math.pi / 2),
                                                 (0.01, math.pi / 2, 0.0),   # as Blender imports Mixamo FBX
                                                 (2.5, 0.3, -0.7)])
def test_export_from_a_skinned_mesh(tmp_path, scale, rot_x, rot_z):
    arm = make_armature(scale=scale, rot_x=rot_x, rot_z=rot_z, location=(0.3, -0.2, 0.0))
    skin_mesh(arm)
    activate(arm)
    spec = _export_json(tmp_path)
    assert [b.bone for b in spec.bodies] == list(BIPED)
    _biped_frames_equal(spec)
    # colliders come from the boxes around the bones (r = 0.04), whatever the object scale
    shin = spec.body("shin.L")
    assert shin.colliders[0].type == "capsule" and abs(shin.colliders[0].size[0] - 0.04) < 1e-5
    assert spec.roles.left_foot == "foot.L" and spec.roles.pelvis == "hips"
    assert len(spec.body("shin.L").mesh.vertices) == 8 and len(spec.body("shin.L").mesh.faces) == 12
    # a posed armature exports its rest pose
    arm.pose.bones["thigh.L"].rotation_quaternion = (0.8, 0.6, 0.0, 0.0)
    arm.pose.bones["hips"].location = (0.5, 0.0, 0.0)
    bpy.context.view_layer.update()
    again = _export_json(tmp_path, "posed.json")
    assert_same_spec(spec, again, tol=1e-6)
    assert arm.data.pose_position == "POSE"


def test_export_from_bone_parented_meshes(tmp_path):
    arm = make_armature(scale=0.01)
    parent_meshes_to_bones(arm, skip=("toe.L", "toe.R"))
    activate(arm)
    spec = _export_json(tmp_path)
    names = [b.name for b in spec.bodies]
    assert "toe.L" not in names and "toe.R" not in names    # no geometry: merged into the foot
    assert spec.roles.left_toes == "foot.L"                 # documented fallback role
    _biped_frames_equal(spec)
    assert spec.body("thigh.R").colliders[0].type == "capsule"
    assert abs(spec.body("thigh.R").colliders[0].size[0] - 0.04) < 1e-5


def test_an_active_mesh_selects_its_armature(tmp_path):
    arm = make_armature()
    body = skin_mesh(arm)
    activate(body)
    assert len(_export_json(tmp_path).bodies) == len(BIPED)


def test_mixamo_names_and_scale(tmp_path):
    names = {"hips": "mixamorig:Hips", "spine": "mixamorig:Spine", "head": "mixamorig:Head",
             "upper_arm.R": "mixamorig:RightArm", "forearm.R": "mixamorig:RightForeArm",
             "hand.R": "mixamorig:RightHand", "thigh.L": "mixamorig:LeftUpLeg", "shin.L": "mixamorig:LeftLeg",
             "foot.L": "mixamorig:LeftFoot", "toe.L": "mixamorig:LeftToeBase",
             "thigh.R": "mixamorig:RightUpLeg", "shin.R": "mixamorig:RightLeg", "foot.R": "mixamorig:RightFoot",
             "toe.R": "mixamorig:RightToeBase"}
    bones = {names[k]: (names[p] if p else None, h, t) for k, (p, h, t) in BIPED.items()}
    bones["mixamorig:HeadTop_End"] = ("mixamorig:Head", (0, 0, 1.7), (0, 0, 1.8))
    arm = make_armature(bones, scale=0.01)
    skin_mesh(arm, bones, skip=("mixamorig:HeadTop_End",))   # an end bone without weights, as Mixamo's
    activate(arm)
    spec = _export_json(tmp_path)
    assert "HeadTop_End" not in [b.name for b in spec.bodies]
    assert spec.roles.right_hand == "RightHand" and spec.body("RightHand").bone == "mixamorig:RightHand"
    assert spec.roles.left_toes == "LeftToeBase" and spec.roles.head == "Head"
    from blender_hierneat.sim.rig.build import GAIN_TABLE, REFERENCE_LOAD, joint_loads

    knee = GAIN_TABLE["knee"] * joint_loads(spec)["LeftLeg"] / REFERENCE_LOAD["knee"]   # a knee's gain, to its load
    assert len(spec.body("LeftLeg").dofs) == 1 and spec.body("LeftLeg").dofs[0].kp == round(knee, 3)


# ------------------------------------------------------------------ bad scenes
def test_no_active_armature_is_a_clear_error(tmp_path):
    with pytest.raises(RuntimeError, match="no armature: no object is active"):
        bpy.ops.hierneat.export_mjcf(filepath=str(tmp_path / "x.json"))
    me = bpy.data.meshes.new("Cube")
    cube = bpy.data.objects.new("Cube", me)
    bpy.context.scene.collection.objects.link(cube)
    activate(cube)
    with pytest.raises(RuntimeError, match="the active object 'Cube' is a mesh"):
        bpy.ops.hierneat.export_mjcf(filepath=str(tmp_path / "x.json"))
    assert not (tmp_path / "x.json").exists()


def test_armature_without_geometry_is_a_clear_error(tmp_path):
    activate(make_armature())
    with pytest.raises(RuntimeError, match="has no geometry"):
        bpy.ops.hierneat.export_mjcf(filepath=str(tmp_path / "x.json"))
    assert not (tmp_path / "x.json").exists()


@pytest.mark.parametrize("how", ["empty_groups", "zero_weight"])
def test_empty_or_zero_weight_group_falls_back_to_a_capsule(tmp_path, how):
    arm = make_armature()
    skin_mesh(arm, **{how: ("head",)})
    activate(arm)
    spec, warnings = extract_rigspec(bpy.context, arm, ImportOptions())
    head = spec.body("head")
    assert head.colliders[0].type == "capsule" and abs(head.colliders[0].size[0] - 0.25 * 0.3) < 1e-5
    assert any("'head'" in w and "capsule along the bone" in w for w in warnings)
    assert bpy.ops.hierneat.export_mjcf(filepath=str(tmp_path / "fallback.json")) == {"FINISHED"}


def test_zero_size_bounding_box_falls_back_to_a_capsule():
    arm = make_armature()
    parent_meshes_to_bones(arm, skip=("head",))
    me = bpy.data.meshes.new("dot")
    me.from_pydata([(0, 0, 1.5)] * 3, [], [(0, 1, 2)])
    dot = bpy.data.objects.new("dot", me)
    bpy.context.scene.collection.objects.link(dot)
    dot.parent, dot.parent_type, dot.parent_bone = arm, "BONE", "head"
    bpy.context.view_layer.update()
    spec, warnings = extract_rigspec(bpy.context, arm, ImportOptions())
    assert spec.body("head").colliders[0].type == "capsule" and spec.body("head").mesh is None
    assert any("zero-size bounding box" in w for w in warnings)


def test_negative_scale_is_a_clear_error(tmp_path):
    arm = make_armature()
    skin_mesh(arm)
    arm.scale = (-1.0, 1.0, 1.0)
    activate(arm)
    with pytest.raises(RuntimeError, match="mirrored \\(negative scale\\); apply the scale"):
        bpy.ops.hierneat.export_mjcf(filepath=str(tmp_path / "x.json"))


def test_colliding_bone_names_are_made_unique(tmp_path):
    bones = dict(BIPED)
    bones["horn L"] = ("head", (0.05, 0, 1.6), (0.1, 0, 1.6))      # (not "ear": face bones merge into the head)
    bones["horn_L"] = ("head", (-0.05, 0, 1.6), (-0.1, 0, 1.6))
    arm = make_armature(bones)
    skin_mesh(arm, bones)
    activate(arm)
    spec, warnings = extract_rigspec(bpy.context, arm, ImportOptions())
    assert {spec.body("horn_L").bone, spec.body("horn_L_2").bone} == {"horn L", "horn_L"}
    assert any("both sanitise to 'horn_L'" in w for w in warnings)


def test_role_fields_override_and_unknown_bone_is_an_error(tmp_path):
    arm = make_armature()
    skin_mesh(arm)
    activate(arm)
    bpy.context.scene.hierneat.rig.role_head = "spine"
    assert _export_json(tmp_path).roles.head == "spine"
    bpy.context.scene.hierneat.rig.role_head = "nope"
    with pytest.raises(RuntimeError, match="role 'head' names bone 'nope'"):
        bpy.ops.hierneat.export_mjcf(filepath=str(tmp_path / "y.json"))
    bpy.context.scene.hierneat.rig.role_head = ""
    assert bpy.ops.hierneat.guess_roles() == {"FINISHED"}
    assert bpy.context.scene.hierneat.rig.role_head == "head"


def test_add_humanoid_with_a_bad_file_changes_nothing(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "hierneat-rig/1", "bodies": [')
    with pytest.raises(RuntimeError, match="truncated"):
        bpy.ops.hierneat.add_humanoid(filepath=str(bad))
    with pytest.raises(RuntimeError, match="not found"):
        bpy.ops.hierneat.add_humanoid(filepath=str(tmp_path / "missing.json"))
    assert len(bpy.data.objects) == 0


def test_export_from_edit_mode_sees_the_edits(tmp_path):
    arm = make_armature()
    skin_mesh(arm)
    activate(arm)
    bpy.ops.object.mode_set(mode="EDIT")
    arm.data.edit_bones["head"].tail = (0.0, 0.0, 1.9)
    spec = _export_json(tmp_path)
    assert bpy.context.mode == "OBJECT"
    assert abs(spec.body("head").length - 0.5) < 1e-5


def test_relative_path_in_an_unsaved_file_is_a_clear_error():
    arm = make_armature()
    skin_mesh(arm)
    activate(arm)
    assert bpy.context.scene.hierneat.rig.mjcf_path == "//character.xml"    # the panel's default
    with pytest.raises(RuntimeError, match="relative to the .blend file, which is not saved yet"):
        bpy.ops.hierneat.export_mjcf()


def test_masses_setting_reaches_the_export(tmp_path):
    """Masses: Human (the default) gives Winter's shares; Volume shares by collider volume."""
    arm = make_armature()
    skin_mesh(arm)
    activate(arm)
    human = _export_json(tmp_path, "human.json")
    assert "Winter" in human.notes
    bpy.context.scene.hierneat.rig.masses = "volume"
    volume = _export_json(tmp_path, "volume.json")
    assert "collider volume" in volume.notes and "Winter" not in volume.notes
    assert abs(human.body("thigh.L").mass - volume.body("thigh.L").mass) > 0.1


def test_each_vertex_goes_to_its_largest_eligible_weight_first_group_on_a_tie():
    """rig_extract._owners (numpy) against the per-vertex loop it replaced."""
    from blender_hierneat.ops.rig_extract import WEIGHT_EPSILON, _owners

    def reference(n, weights, bone_of_group):
        owner = [-1] * n
        for v in range(n):
            best, best_w = -1, WEIGHT_EPSILON
            for vi, gi, w in weights:
                if int(vi) == v and 0 <= int(gi) < len(bone_of_group) and bone_of_group[int(gi)] >= 0 and w > best_w:
                    best, best_w = bone_of_group[int(gi)], w
            owner[v] = best
        return owner

    rng = np.random.default_rng(3)
    bone_of_group = np.array([0, -1, 2, 1, 3, -1, 4], dtype=np.int64)    # groups 1 and 5 name no eligible bone
    rows = []
    for v in range(300):
        for g in rng.choice(9, size=rng.integers(0, 5), replace=False):  # groups 7, 8: past the names' list
            rows.append((v, g, rng.choice([0.0, 1e-7, 0.25, 0.5, 0.5, 1.0])))   # ties, weights under epsilon
    weights = np.array(rows, dtype=np.float64)
    assert _owners(300, weights, bone_of_group).tolist() == reference(300, rows, bone_of_group)
    assert _owners(4, np.zeros((0, 3)), bone_of_group).tolist() == [-1] * 4
