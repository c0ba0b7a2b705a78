"""Real rigs built in bpy the way users get them (tests/ops/real_rigs.py): a generated Rigify rig,
a Mixamo-style FBX import (rotated 90 degrees about X, scale 0.01, centimetres, _End leaves,
finger chains), each with a Skin-modifier body skinned by automatic weights, and the default
humanoid scaled to 1.5 m and 2.1 m. Each exports with default options to a model that compiles,
steps without MuJoCo warnings, whose home keyframe has only foot/toe-floor contacts, and whose
rest pose stands 20 s under PD alone with zero MuJoCo warnings.

Each rig is built once per session and saved to a .blend that every test opens."""

import json
import os

import numpy as np
import pytest

bpy = pytest.importorskip("bpy", reason="bpy is not importable here (install it: pip install bpy==5.0.1)")
mujoco = pytest.importorskip("mujoco")

from ops_helpers import activate, addon, fresh_blender_file  # noqa: E402,F401

import real_rigs  # noqa: E402
from blender_hierneat.sim.physics.mjcf import compile_model  # noqa: E402
from blender_hierneat.sim.rig.spec import RigSpec  # noqa: E402

RIGS = ("rigify", "mixamo", "humanoid_150cm", "humanoid_210cm")
ARMATURE = {"rigify": "rig", "mixamo": "Armature", "humanoid_150cm": "humanoid16", "humanoid_210cm": "humanoid16"}


@pytest.fixture(scope="session")
def rig_blends(tmp_path_factory, addon):
    """name -> .blend path, each rig built on first use (once per session)."""
    folder = tmp_path_factory.mktemp("real_rigs")
    built = {}

    def get(name):
        if name not in built:
            built[name] = real_rigs.build_blend(name, str(folder / f"{name}.blend"))
        return built[name]

    yield get
    if real_rigs.RIGIFY_MODULE in bpy.context.preferences.addons:
        bpy.ops.preferences.addon_disable(module=real_rigs.RIGIFY_MODULE)


@pytest.fixture(scope="session")
def exported(rig_blends, tmp_path_factory):
    """name -> (RigSpec exported by the operator with default options, operator reports)."""
    folder = tmp_path_factory.mktemp("exported")
    done = {}

    def get(name):
        if name not in done:
            bpy.ops.wm.open_mainfile(filepath=rig_blends(name))
            activate(bpy.data.objects[ARMATURE[name]])
            path = str(folder / f"{name}.json")
            assert bpy.ops.hierneat.export_mjcf(filepath=path) == {"FINISHED"}
            done[name] = RigSpec.load(path)
        return done[name]

    return get


def test_rigify_is_available_in_this_bpy():
    assert real_rigs.rigify_available() is None


def test_rigify_generated_rig_exports_with_its_deform_tree(exported):
    spec = exported("rigify")
    names = [b.name for b in spec.bodies]
    assert len(names) == 23 and names[0] == "DEF-spine"
    assert all(n.startswith("DEF-") and not n.endswith((".L.001", ".R.001")) for n in names)   # no segments
    parent = {b.name: b.parent for b in spec.bodies}
    assert parent["DEF-thigh.L"] == "DEF-spine" and parent["DEF-upper_arm.R"] == "DEF-shoulder.R"
    assert parent["DEF-shoulder.R"] == "DEF-spine.003" and parent["DEF-shin.L"] == "DEF-thigh.L"
    merged = {m.bone: m.body for m in spec.merged_bones}
    assert merged["DEF-thigh.L.001"] == "DEF-thigh.L" and merged["DEF-forearm.R.001"] == "DEF-forearm.R"
    assert merged["DEF-pelvis.L"] == "DEF-spine" and merged["DEF-breast.R"] == "DEF-spine.003"
    assert len(spec.merged_bones) == 12
    r = spec.roles
    assert (r.pelvis, r.head, r.left_foot, r.right_toes, r.right_hand) == \
        ("DEF-spine", "DEF-spine.006", "DEF-foot.L", "DEF-toe.R", "DEF-hand.R")


def test_mixamo_import_exports_in_metres_without_end_leaves(exported):
    spec = exported("mixamo")
    names = [b.name for b in spec.bodies]
    assert len(names) == 22 and not any(n.endswith("_End") or "Hand" in n.replace("Hand", "", 1) and
                                        n not in ("LeftHand", "RightHand") for n in names)
    merged = {m.bone: (m.body, m.reason) for m in spec.merged_bones}
    assert merged["mixamorig:HeadTop_End"][0] == "Head" and merged["mixamorig:LeftToe_End"][0] == "LeftToeBase"
    assert sum(1 for m in spec.merged_bones if "Hand" in m.bone) == 40           # 2 x 5 fingers x 4 bones
    assert spec.roles.right_shoulder == "RightArm" and spec.roles.left_toes == "LeftToeBase"
    # read in world metres through the 0.01 scale and the 90 degree turn: the hips' joint at ~1 m
    assert abs(spec.bodies[0].pos[2] - 1.0) < 0.02 and abs(spec.bodies[0].pos[1]) < 0.02


@pytest.mark.parametrize("name, height", [("humanoid_150cm", 1.5), ("humanoid_210cm", 2.1)])
def test_scaled_humanoid_exports_at_its_size(exported, name, height):
    spec = exported(name)
    ref = RigSpec.load(os.path.join(os.path.dirname(real_rigs.__file__), "..", "..", "blender_hierneat", "rigs",
                                    "humanoid16.json"))
    assert [b.name for b in spec.bodies] == [b.name for b in ref.bodies]
    k = height / 1.75
    assert np.allclose(spec.bodies[0].pos, k * np.asarray(ref.bodies[0].pos), atol=1e-4)
    assert abs(spec.body("shin_l").length - k * ref.body("shin_l").length) < 1e-4
    assert abs(spec.total_mass - 70.0) < 1e-6


def _home_contacts(model):
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    mujoco.mj_forward(model, data)
    return {tuple(sorted((model.body(model.geom_bodyid[c.geom1]).name, model.body(model.geom_bodyid[c.geom2]).name)))
            for c in data.contact[:data.ncon]}


@pytest.mark.parametrize("name", RIGS)
def test_model_compiles_steps_without_warnings_and_rests_contact_free(exported, name):
    spec = exported(name)
    cm = compile_model(spec)
    r = spec.roles
    feet = {r.left_foot, r.right_foot, r.left_toes, r.right_toes}
    contacts = _home_contacts(cm.model)
    assert contacts <= {tuple(sorted(("world", f))) for f in feet}, contacts
    data = mujoco.MjData(cm.model)
    mujoco.mj_resetDataKeyframe(cm.model, data, 0)
    mujoco.mj_forward(cm.model, data)
    floor = mujoco.mj_name2id(cm.model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    for foot in (r.left_foot, r.right_foot):     # standing on the floor, not floating above it
        g = mujoco.mj_name2id(cm.model, mujoco.mjtObj.mjOBJ_GEOM, f"{foot}_col0")
        assert abs(mujoco.mj_geomDistance(cm.model, data, floor, g, 1.0, None)) < 1e-6, foot
    rng = np.random.default_rng(0)
    for _ in range(200):                     # 1 s under random PD targets within the joint ranges
        lo, hi = cm.model.actuator_ctrlrange.T
        data.ctrl[:] = rng.uniform(lo, hi) * 0.3
        mujoco.mj_step(cm.model, data)
    assert np.all(np.isfinite(data.qpos))
    assert {mujoco.mjtWarning(i).name: int(w.number) for i, w in enumerate(data.warning) if w.number} == {}


def test_exported_file_lists_merges_as_json(exported, tmp_path):
    spec = exported("rigify")
    text = spec.to_json()
    listed = json.loads(text)["merged_bones"]
    assert {"bone": "DEF-pelvis.R", "body": "DEF-spine", "reason": "helper bone with no role of its own"} in listed


class LabelLayout:
    """Stands in for UILayout (background Blender has no UI): records labels, checks props."""

    def __init__(self, log):
        self.log = log

    def box(self, **kw):
        return self

    column = row = box

    def label(self, *, text="", icon="NONE"):
        self.log.append(text)

    def prop(self, data, name, **kw):
        assert name in data.bl_rna.properties.keys(), name
        self.log.append(kw.get("text", name))


def test_export_report_reaches_the_panel_wrapped_to_the_default_sidebar(rig_blends):
    import blf

    from blender_hierneat.ops.report_panel import current_report, draw_export_report

    bpy.ops.wm.open_mainfile(filepath=rig_blends("rigify"))
    activate(bpy.data.objects["rig"])
    assert current_report(bpy.context) is None
    assert bpy.ops.hierneat.export_mjcf(filepath=str(bpy.app.tempdir) + "rigify_report.xml") == {"FINISHED"}
    report = current_report(bpy.context)
    assert report.headline().startswith("23 bodies, 54 DoFs, 12 bones merged")
    assert report.pd_check["seconds"] == 20.0 and report.pd_line() == report.pd_check["summary"]
    wm = bpy.context.window_manager
    wm.hierneat_report_merged = wm.hierneat_report_masses = True
    log = []
    draw_export_report(LabelLayout(log), bpy.context)
    text = " ".join(log)
    assert "Export of rig" in text and "PD alone:" in text and "DEF-thigh.L <-" in text
    assert "DEF-toe.R:" in text                                          # the mass table, folded open
    blf.size(0, 11)
    widest = max(blf.dimensions(0, line)[0] for line in log)
    assert widest <= 229 - 40, (widest, max(log, key=lambda s: blf.dimensions(0, s)[0]))


@pytest.mark.parametrize("name", RIGS)
def test_stands_20_s_under_pd_alone_without_warnings(exported, name):
    from blender_hierneat.sim.physics.pd_check import rest_pose_stand

    result = rest_pose_stand(compile_model(exported(name)), seconds=20.0)
    assert not result["fell"] and result["upright_s"] == 20.0, result
    assert result["warnings"] == {}, result
