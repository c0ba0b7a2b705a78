"""export_animation: the GLB passes the Khronos validator; GLB and FBX re-import with the same keys."""

import json
import os
import shutil
import subprocess

import numpy as np
import pytest

from ops_helpers import BPY_REASON, DEFAULT_RIG

bpy = pytest.importorskip("bpy", reason=BPY_REASON)
from ops_helpers import addon, fresh_blender_file  # noqa: E402,F401 - fixtures

from blender_hierneat.ops import export as export_mod  # noqa: E402
from blender_hierneat.ops.bake import bake_trajectory  # noqa: E402
from blender_hierneat.sim.rig.spec import RigSpec  # noqa: E402
from test_ops_bake import random_trajectory, world_pose  # noqa: E402

GLTF_VALIDATOR = "gltf-validator@2.0.0-dev.3.10"
NODE_DIR = os.environ.get("HIERNEAT_NODE_DIR", os.path.expanduser("~/.cache/blender_hierneat/node"))
SCRIPT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "gltf_validate.js")
FRAMES = 30


@pytest.fixture(scope="module")
def gltf_validator():
    """NODE_PATH of an installed gltf-validator (installed with npm into NODE_DIR when missing)."""
    if shutil.which("node") is None or shutil.which("npm") is None:
        pytest.fail("node and npm are needed for the glTF validator (Debian: apt-get install nodejs npm)")
    modules = os.path.join(NODE_DIR, "node_modules")
    if not os.path.isfile(os.path.join(modules, "gltf-validator", "package.json")):
        os.makedirs(NODE_DIR, exist_ok=True)
        subprocess.run(["npm", "install", "--no-audit", "--no-fund", "--prefix", NODE_DIR, GLTF_VALIDATOR],
                       check=True, capture_output=True, text=True, timeout=300)
    return modules


def _baked_humanoid():
    assert bpy.ops.hierneat.add_humanoid() == {"FINISHED"}
    obj = bpy.context.active_object
    spec = RigSpec.load(DEFAULT_RIG)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, FRAMES
    scene.render.fps, scene.render.fps_base = 24, 1.0
    bake_trajectory(obj, random_trajectory(spec, FRAMES, seed=7))
    poses = {}
    for f in range(1, FRAMES + 1):
        scene.frame_set(f)
        poses[f] = {b.bone: world_pose(obj, b.bone) for b in spec.bodies}
    return obj, spec, poses


def _fcurves(obj):
    from blender_hierneat.ops.bake import object_fcurves

    return object_fcurves(obj)


def _check_reimport(spec, poses):
    arms = [o for o in bpy.data.objects if o.type == "ARMATURE"]
    assert len(arms) == 1
    arm = arms[0]
    assert sorted(b.name for b in arm.data.bones) == sorted(b.bone for b in spec.bodies)
    bone_curves = [fc for fc in _fcurves(arm) if fc.data_path.startswith("pose.bones")]
    assert {fc.data_path.split('"')[1] for fc in bone_curves} == {b.bone for b in spec.bodies}
    for fc in bone_curves:
        frames = [round(k.co[0], 4) for k in fc.keyframe_points]
        assert frames == list(range(1, FRAMES + 1)), fc.data_path
    scene = bpy.context.scene
    worst_pos = worst_rot = 0.0
    for f in range(1, FRAMES + 1):
        scene.frame_set(f)
        for bone, (pos, rot) in poses[f].items():
            p, r = world_pose(arm, bone)
            worst_pos = max(worst_pos, float(np.abs(p - pos).max()))
            worst_rot = max(worst_rot, float(np.abs(r - rot).max()))
    assert worst_pos < 1e-4 and worst_rot < 1e-4, (worst_pos, worst_rot)


def test_glb_passes_the_khronos_validator_and_reimports_with_the_same_keys(tmp_path, gltf_validator):
    obj, spec, poses = _baked_humanoid()
    path = tmp_path / "humanoid.glb"
    assert bpy.ops.hierneat.export_animation(filepath=str(path), format="GLB") == {"FINISHED"}
    assert sorted(os.listdir(tmp_path)) == ["humanoid.glb"]       # no temporary left behind
    out = subprocess.run(["node", SCRIPT, str(path)], capture_output=True, text=True, timeout=120,
                         env={**os.environ, "NODE_PATH": gltf_validator})
    assert out.returncode in (0, 1), out.stderr
    report = json.loads(out.stdout)
    print(f"\nglTF validator: {report['issues']['numErrors']} errors, {report['issues']['numWarnings']} warnings, "
          f"{report['issues']['numInfos']} infos; {report['info'].get('animationCount')} animation(s)")
    assert report["issues"]["numErrors"] == 0, report["issues"]["messages"]
    assert report["info"]["animationCount"] == 1 and report["info"]["drawCallCount"] == len(spec.bodies)
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    assert bpy.ops.import_scene.gltf(filepath=str(path), **export_mod.GLTF_IMPORT_SETTINGS) == {"FINISHED"}
    _check_reimport(spec, poses)


def test_fbx_reimports_with_the_same_keys(tmp_path):
    obj, spec, poses = _baked_humanoid()
    path = tmp_path / "humanoid.fbx"
    assert bpy.ops.hierneat.export_animation(filepath=str(path), format="FBX") == {"FINISHED"}
    assert sorted(os.listdir(tmp_path)) == ["humanoid.fbx"]
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    assert bpy.ops.import_scene.fbx(filepath=str(path), **export_mod.FBX_IMPORT_SETTINGS) == {"FINISHED"}
    _check_reimport(spec, poses)


def test_export_adds_the_extension_and_restores_the_selection(tmp_path):
    obj, spec, _ = _baked_humanoid()
    mesh = next(o for o in bpy.data.objects if o.type == "MESH")
    for o in bpy.context.view_layer.objects:
        o.select_set(False)
    mesh.select_set(True)
    bpy.context.view_layer.objects.active = obj
    written = export_mod.export_animation(bpy.context, obj, str(tmp_path / "noext"), "FBX")
    assert written.endswith("noext.fbx") and os.path.getsize(written) > 1000
    assert [o.name for o in bpy.context.view_layer.objects if o.select_get()] == [mesh.name]
    assert bpy.context.view_layer.objects.active == obj


def test_export_without_armature_is_a_clear_error(tmp_path):
    with pytest.raises(RuntimeError, match="no armature"):
        bpy.ops.hierneat.export_animation(filepath=str(tmp_path / "x.glb"), format="GLB")
    assert not os.listdir(tmp_path)
