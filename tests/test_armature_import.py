"""Which bones become bodies, roles, DoFs and fallbacks: the plain-data half of export_mjcf (no bpy)."""

import numpy as np
import pytest

from blender_hierneat.sim.rig.armature import (ArmatureData, BoneMeta, ImportOptions, MeshPart, RawBone, RigMeta,
                                                  orthonormal_bone_frame, rigspec_from_armature)
from blender_hierneat.sim.rig.spec import RigError
from blender_hierneat.sim.rig.build import bone_frame

from biped import BIPED


def raw_bones(extra=None, deform=None):
    spec = dict(BIPED)
    spec.update(extra or {})
    out = []
    for name, (parent, head, tail) in spec.items():
        d = np.subtract(tail, head)
        up = (0, -1, 0) if abs(d[1]) < 0.9 * np.linalg.norm(d) and abs(d[2]) > 0.5 * np.linalg.norm(d) else (0, 0, 1)
        out.append(RawBone(name=name, parent=parent, head=np.array(head, float), rot=bone_frame(head, tail, up),
                           length=float(np.linalg.norm(d)), deform=(deform or {}).get(name, True)))
    return out


def blob(bone: RawBone, n=20, seed=0, radius=0.04):
    """Points around the bone, as a mesh would have."""
    rng = np.random.default_rng(seed)
    t = rng.uniform(0, 1, n)
    return bone.head + np.outer(t, bone.rot[:, 1] * bone.length) + rng.normal(scale=radius, size=(n, 3))


def data_with(bones, owners=None, skip=(), groups_extra=()):
    """One 'skinned' mesh: a blob per bone (except ``skip``), each vertex owned by its bone."""
    verts, owner = [], []
    for i, b in enumerate(bones):
        if b.name in skip:
            continue
        v = blob(b, seed=i)
        verts.append(v)
        owner += [i] * len(v)
    verts = np.concatenate(verts)
    tris = np.array([(k, k + 1, k + 2) for k in range(0, len(verts) - 2, 3)])
    groups = tuple(b.name for b in bones if b.name not in skip) + tuple(groups_extra)
    return ArmatureData("Armature", bones, [MeshPart("Body", verts, tris, np.array(owner), groups)])


def test_every_bone_with_geometry_becomes_a_body():
    spec, warnings = rigspec_from_armature(data_with(raw_bones()))
    assert [b.name for b in spec.bodies] == [b for b in BIPED if b]
    assert spec.roles.pelvis == "hips" and spec.roles.head == "head" and spec.roles.right_hand == "hand.R"
    assert spec.roles.left_toes == "toe.L" and spec.roles.right_shoulder == "upper_arm.R"
    assert warnings == []
    assert abs(spec.total_mass - 70.0) < 1e-9
    assert [c.type for c in spec.body("foot.L").colliders] == ["box"]
    assert [c.type for c in spec.body("shin.L").colliders] == ["capsule"]
    # DoFs: 1 hinge about X at knees, elbows, toes; 3 elsewhere; none at the root
    assert [d.axis for d in spec.body("shin.L").dofs] == [(1.0, 0.0, 0.0)]
    assert len(spec.body("forearm.R").dofs) == 1 and len(spec.body("toe.R").dofs) == 1
    assert len(spec.body("thigh.L").dofs) == 3 and spec.body("hips").dofs == []
    from blender_hierneat.sim.rig.build import GAIN_TABLE, REFERENCE_LOAD, joint_loads

    table, _ = rigspec_from_armature(data_with(raw_bones()), ImportOptions(gains="table"))
    assert table.body("shin.L").dofs[0].kp == GAIN_TABLE["knee"]
    assert table.body("thigh.L").dofs[0].kp == GAIN_TABLE["hip"]
    assert table.body("spine").dofs[0].kp == GAIN_TABLE["spine"]
    # by default the gains follow the load each joint carries
    load = joint_loads(spec)["shin.L"]
    assert spec.body("shin.L").dofs[0].kp == round(GAIN_TABLE["knee"] * load / REFERENCE_LOAD["knee"], 3)
    # knee flexes backwards: with this roll (bone Z forward) that is a negative angle
    assert spec.body("shin.L").dofs[0].range == (-2.4, 0.0)
    assert spec.body("forearm.R").dofs[0].range == (0.0, 2.5)          # elbows flex forwards
    assert spec.body("toe.L").dofs[0].stiffness == 30.0


def test_bones_without_geometry_merge_into_their_parent():
    bones = raw_bones({"neck": ("spine", (0, 0, 1.38), (0, 0, 1.42))})
    # re-parent head under the geometry-less neck
    for b in bones:
        if b.name == "head":
            b.parent = "neck"
    bones.sort(key=lambda b: list(BIPED).index(b.name) if b.name in BIPED else 1.5)
    spec, _ = rigspec_from_armature(data_with(bones, skip=("neck",)))
    names = [b.name for b in spec.bodies]
    assert "neck" not in names and spec.body("head").parent == "spine"


def test_non_deform_bones_are_merged_by_default():
    bones = raw_bones(deform={"hand.R": False})
    spec, _ = rigspec_from_armature(data_with(bones))
    assert "hand.R" not in [b.name for b in spec.bodies]
    assert spec.roles.right_hand == "forearm.R"         # fallback role
    spec2, _ = rigspec_from_armature(data_with(bones), ImportOptions(deform_only=False))
    assert "hand.R" in [b.name for b in spec2.bodies]


def test_fingers_merge_into_the_hand():
    bones = raw_bones({"f_index.01.R": ("hand.R", (-0.72, 0, 0.92), (-0.75, 0, 0.88))})
    spec, _ = rigspec_from_armature(data_with(bones))
    assert "f_index.01.R" not in [b.name for b in spec.bodies]
    hand_verts = len(spec.body("hand.R").mesh.vertices)
    spec2, _ = rigspec_from_armature(data_with(bones), ImportOptions(merge_fingers=False))
    assert "f_index.01.R" in [b.name for b in spec2.bodies]
    assert len(spec2.body("hand.R").mesh.vertices) < hand_verts


def test_empty_group_gets_a_fallback_capsule_with_a_warning():
    bones = raw_bones()
    spec, warnings = rigspec_from_armature(data_with(bones, skip=("head",), groups_extra=("head",)))
    head = spec.body("head")
    assert head.colliders[0].type == "capsule" and head.mesh is None
    assert abs(head.colliders[0].size[0] - 0.25 * head.length) < 1e-9
    assert any("'head'" in w and "capsule along the bone" in w for w in warnings)


def test_zero_size_bounding_box_gets_a_fallback_capsule():
    bones = raw_bones()
    d = data_with(bones)
    i = [b.name for b in bones].index("head")
    d.meshes[0].vertices[d.meshes[0].owner == i] = bones[i].head + 0.1
    spec, warnings = rigspec_from_armature(d)
    assert spec.body("head").colliders[0].type == "capsule"
    assert any("zero-size bounding box" in w for w in warnings)


def test_no_geometry_is_a_clear_error():
    with pytest.raises(RigError, match="has no geometry: parent meshes to its bones"):
        rigspec_from_armature(ArmatureData("Armature", raw_bones(), []))
    bones = raw_bones(deform={b: False for b in BIPED})
    with pytest.raises(RigError, match="Deform bones only"):
        rigspec_from_armature(data_with(bones))


def test_separate_trees_are_a_clear_error():
    bones = raw_bones()
    for b in bones:
        if b.name in ("thigh.L", "thigh.R"):
            b.parent = None
    with pytest.raises(RigError, match="3 separate trees"):
        rigspec_from_armature(data_with(bones))


def test_role_override_and_missing_roles():
    bones = raw_bones()
    spec, _ = rigspec_from_armature(data_with(bones), ImportOptions(roles={"head": "spine"}))
    assert spec.roles.head == "spine"
    with pytest.raises(RigError, match="names bone 'nope', which is not in the armature"):
        rigspec_from_armature(data_with(bones), ImportOptions(roles={"head": "nope"}))
    no_feet = [b for b in raw_bones() if not b.name.startswith(("foot", "toe"))]
    with pytest.raises(RigError, match=r"could not guess role\(s\) left_foot, right_foot"):
        rigspec_from_armature(data_with(no_feet))


def test_colliding_names_are_made_unique_and_bone_names_kept():
    bones = raw_bones({"Head Top": ("head", (0, 0, 1.7), (0, 0, 1.8)), "Head_Top": ("head", (0, 0.05, 1.7), (0, 0.05, 1.8))})
    spec, warnings = rigspec_from_armature(data_with(bones))
    assert spec.body("Head_Top").bone == "Head Top" and spec.body("Head_Top_2").bone == "Head_Top"
    assert any("both sanitise to 'Head_Top'" in w for w in warnings)


def test_ik_limits_and_locks_set_the_dofs():
    bones = raw_bones()
    thigh = next(b for b in bones if b.name == "thigh.L")
    thigh.ik_limits = {"x": (-0.3, 1.7)}
    thigh.ik_locked = ("y",)
    spec, _ = rigspec_from_armature(data_with(bones))
    dofs = spec.body("thigh.L").dofs
    assert [d.axis for d in dofs] == [(1.0, 0.0, 0.0), (0.0, 0.0, 1.0)]
    assert dofs[0].range == (-0.3, 1.7)


def test_bone_meta_restores_names_gains_and_masses():
    bones = raw_bones()
    shin = next(b for b in bones if b.name == "shin.L")
    shin.meta = BoneMeta.from_json(BoneMeta(body="knee_body", mass=3.5, kind="knee", dofs=[]).to_json())
    spec, _ = rigspec_from_armature(data_with(bones))
    assert spec.body("knee_body").bone == "shin.L" and spec.body("knee_body").mass == 3.5
    with pytest.raises(RigError, match="bone metadata is unreadable"):
        BoneMeta.from_json('{"format": "hierneat-bone-meta/1"}')


@pytest.mark.parametrize("text, problem", [("[1]", "must be a JSON object"), ('"x"', "must be a JSON object"),
                                           ('{"format": "x"}', "unsupported metadata format 'x'")])
def test_stored_metadata_of_another_shape_is_a_rig_error(text, problem):
    """A custom property that is JSON but not our object (a list, a string, another format) is a
    RigError (the export warns and ignores it), never an AttributeError."""
    for cls, what in ((BoneMeta, "bone"), (RigMeta, "rig")):
        with pytest.raises(RigError, match=f"{what} metadata is unreadable .*{problem}"):
            cls.from_json(text)


def test_orthonormal_bone_frame_handles_scale_and_rejects_mirrors():
    rot = bone_frame((0, 0, 0), (0, 1, 1), (0, 0, 1))
    r, uniform = orthonormal_bone_frame(rot * 0.01)
    assert uniform and np.allclose(r, rot)
    r, uniform = orthonormal_bone_frame(np.diag([1.0, 2.0, 1.0]) @ rot)
    assert not uniform and np.allclose(r.T @ r, np.eye(3))
    with pytest.raises(RigError, match="mirrored"):
        orthonormal_bone_frame(np.diag([-1.0, 1.0, 1.0]) @ rot)


def test_big_visual_meshes_are_left_out_but_colliders_use_every_vertex():
    d = data_with(raw_bones())
    small, _ = rigspec_from_armature(d)
    big, warnings = rigspec_from_armature(d, ImportOptions(max_mesh_vertices=10))
    assert all(b.mesh is None for b in big.bodies)
    assert any("more than 10" in w for w in warnings)
    for a, b in zip(small.bodies, big.bodies):
        assert a.colliders == b.colliders


def test_a_heel_bone_extends_the_sole_back_to_it():
    """A (non-deform) heel bone below the ankle, as Rigify's ORG-heel.02.L: the foot's box
    reaches back to it; without it the box ends where the foot's own vertices do."""
    heel = {"heel.L": ("shin.L", (0.13, 0.15, 0.0), (0.07, 0.15, 0.0))}
    plain, _ = rigspec_from_armature(data_with(raw_bones()))
    bones = raw_bones(heel, deform={"heel.L": False})
    with_heel, _ = rigspec_from_armature(data_with(bones, skip=("heel.L",)))

    def back_edge(spec):      # world y of the foot box's back (the character faces -y)
        from blender_hierneat.sim.physics.mjcf import compile_model
        import mujoco

        cm = compile_model(spec)
        d = mujoco.MjData(cm.model)
        mujoco.mj_resetDataKeyframe(cm.model, d, 0)
        mujoco.mj_forward(cm.model, d)
        g = mujoco.mj_name2id(cm.model, mujoco.mjtObj.mjOBJ_GEOM, "foot.L_col0")
        signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)])
        corners = d.geom_xpos[g] + (signs * cm.model.geom_size[g]) @ d.geom_xmat[g].reshape(3, 3).T
        return corners[:, 1].max()

    assert back_edge(with_heel) == pytest.approx(0.15, abs=1e-6)
    assert back_edge(plain) < 0.12          # the blob of vertices around the foot bone
    assert [b.name for b in with_heel.bodies] == [b.name for b in plain.bodies]   # no heel body
