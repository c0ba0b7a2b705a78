"""Registration: clean, repeatable, reverse order; sim never needs bpy."""

import os
import subprocess
import sys

import pytest

from ops_helpers import BPY_REASON, ROOT

bpy = pytest.importorskip("bpy", reason=BPY_REASON)
from ops_helpers import addon, fresh_blender_file  # noqa: E402,F401 - fixtures

OPERATORS = ("add_humanoid", "guess_roles", "export_mjcf", "bake", "export_animation")
CLASSES = ("HIERNEAT_OT_add_humanoid", "HIERNEAT_OT_bake", "HIERNEAT_PT_main", "HIERNEAT_PT_rig",
           "HIERNEAT_PT_playback", "HIERNEAT_PG_scene", "HIERNEAT_PG_rig", "HIERNEAT_PG_playback")


def _registered() -> bool:
    return hasattr(bpy.types.Scene, "hierneat")


def _assert_registered(yes: bool) -> None:
    assert _registered() == yes
    for name in CLASSES:
        base = {"OT": bpy.types.Operator, "PT": bpy.types.Panel, "PG": bpy.types.PropertyGroup}[name[9:11]]
        assert (base.bl_rna_get_subclass_py(name) is not None) == yes, name
    for op in OPERATORS:
        assert hasattr(bpy.types, f"HIERNEAT_OT_{op}") == yes, op


def test_bpy_is_the_version_ci_asked_for():
    """scripts/test.sh runs a subset of these tests a second time on bpy 4.2 (HIERNEAT_BPY_VERSION=4.2)."""
    wanted = os.environ.get("HIERNEAT_BPY_VERSION")
    if wanted:
        assert "%d.%d" % bpy.app.version[:2] == wanted, bpy.app.version
    manifest = open(os.path.join(ROOT, "blender_hierneat", "blender_manifest.toml"), encoding="utf-8").read()
    assert 'blender_version_min = "4.2.0"' in manifest          # the oldest bpy CI tests


def test_register_unregister_twice(addon):
    _assert_registered(True)
    for _ in range(2):
        addon.unregister()
        _assert_registered(False)
        addon.register()
        _assert_registered(True)
    # the scene property works after re-registration
    scene = bpy.context.scene
    scene.hierneat.rig.total_mass = 80.0
    assert scene.hierneat.rig.total_mass == 80.0
    assert scene.hierneat.playback.export_format == "GLB"
    assert bpy.ops.hierneat.add_humanoid.poll()


def test_unregister_after_a_failed_operator_still_works(addon):
    with pytest.raises(RuntimeError, match="no armature: no object is active"):
        bpy.ops.hierneat.export_mjcf(filepath="/nonexistent/x.json")
    addon.unregister()
    _assert_registered(False)
    addon.register()
    _assert_registered(True)


def test_package_imports_without_bpy():
    code = ("import sys; sys.modules['bpy'] = None\n"
            "import blender_hierneat, blender_hierneat.sim.control.trajectory, blender_hierneat.sim.rig.armature\n"
            "import blender_hierneat.sim.rig.bone_names, blender_hierneat.sim.rig.files\n"
            "assert 'bpy' not in [m for m in sys.modules if sys.modules[m] is not None]\n"
            "print('ok')\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                         env={**os.environ, "PYTHONPATH": ROOT})
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr


def test_no_hard_coded_package_name():
    """An extension is imported as bl_ext.<repo>.blender_hierneat: only relative imports inside."""
    offenders = []
    for folder in ("ops",):
        base = os.path.join(ROOT, "blender_hierneat", folder)
        for name in os.listdir(base):
            if name.endswith(".py"):
                text = open(os.path.join(base, name), encoding="utf-8").read()
                if "import blender_hierneat" in text or "from blender_hierneat" in text:
                    offenders.append(name)
    init = open(os.path.join(ROOT, "blender_hierneat", "__init__.py"), encoding="utf-8").read()
    assert "import bpy" not in init.split("def register")[0]
    assert offenders == []
