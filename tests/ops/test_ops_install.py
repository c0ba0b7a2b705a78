"""build.py builds a validated zip per platform; the linux zip installs into a fresh Blender as an extension."""

import json
import os
import subprocess
import sys
import zipfile

import pytest

from ops_helpers import BPY_REASON, ROOT

bpy = pytest.importorskip("bpy", reason=BPY_REASON)
from ops_helpers import addon, fresh_blender_file  # noqa: E402,F401 - fixtures

WHEEL_CACHE = os.environ.get("HIERNEAT_WHEEL_CACHE", os.path.expanduser("~/.cache/blender_hierneat/wheels"))
PLATFORMS = ("linux-x64", "macos-arm64", "windows-x64")


@pytest.fixture(scope="module")
def zips(tmp_path_factory):
    out = tmp_path_factory.mktemp("dist")
    run = subprocess.run([sys.executable, os.path.join(ROOT, "build.py"), "--out", str(out),
                          "--wheel-cache", WHEEL_CACHE], capture_output=True, text=True, timeout=900)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    return {p: out / f"blender_hierneat-0.1.0-{p.replace('-', '_')}.zip" for p in PLATFORMS}


def test_build_makes_one_validated_zip_per_platform(zips):
    for platform, path in zips.items():
        assert path.is_file(), platform
        with zipfile.ZipFile(path) as zf:
            names = zf.namelist()
        wheels = [n for n in names if n.startswith("wheels/")]
        assert len(wheels) == 2 and any("neat_python-2.0.0" in w for w in wheels), (platform, wheels)
        assert any("mujoco_core-4.0.1" in w for w in wheels) and not any("numpy" in w for w in wheels)
        assert "rigs/humanoid16.json" in names and "blender_manifest.toml" in names
        assert not any(n.startswith("tests/") or "make_default_rig" in n or "__pycache__" in n for n in names)
    # the platforms' mujoco wheels differ
    tags = {p: next(n for n in zipfile.ZipFile(z).namelist() if "mujoco_core" in n) for p, z in zips.items()}
    assert "manylinux" in tags["linux-x64"] and "macosx" in tags["macos-arm64"] and "win_amd64" in tags["windows-x64"]


def test_installed_zip_runs_as_bl_ext_user_default(zips, tmp_path):
    """In a separate process with its own BLENDER_USER_RESOURCES, so nothing here is touched."""
    home = tmp_path / "blender_home"
    home.mkdir()
    env = {**os.environ, "BLENDER_USER_RESOURCES": str(home)}
    env.pop("PYTHONPATH", None)   # the installed copy, not this checkout, must serve the operators
    env.pop("HIERNEAT_PYTHONPATH", None)   # ... with its bundled wheels, not a module folder of ours
    run = subprocess.run([sys.executable, os.path.join(os.path.dirname(__file__), "install_check.py"),
                          str(zips["linux-x64"]), str(tmp_path)], capture_output=True, text=True, timeout=600,
                         env=env, cwd=str(tmp_path))
    lines = [line for line in run.stdout.splitlines() if line.startswith("RESULT ")]
    assert run.returncode == 0 and lines, run.stdout[-3000:] + run.stderr[-3000:]
    result = json.loads(lines[-1][len("RESULT "):])
    ext = str(home / "extensions")
    assert result["install"] == ["FINISHED"]
    assert result["package"] == "bl_ext.user_default.blender_hierneat"
    assert result["module_file"].startswith(ext)
    assert {"mujoco", "neat"} <= set(result["site_packages"])
    assert result["mujoco_loaded_before_enable"] is False
    assert result["mujoco_file"].startswith(ext) and result["neat_file"].startswith(ext)
    assert result["add_humanoid"] == ["FINISHED"] and result["export_mjcf"] == ["FINISHED"]
    assert result["rig_path"].startswith(ext)              # the rig data shipped inside the zip
    from blender_hierneat.sim.physics.mjcf import build_mjcf
    from blender_hierneat.sim.rig.spec import RigSpec
    import mujoco

    ref = mujoco.MjModel.from_xml_string(build_mjcf(RigSpec.load(os.path.join(ROOT, "blender_hierneat", "rigs", "humanoid16.json"))))
    assert result["nbody"] == ref.nbody                    # the same model as sim builds here
    assert result["panel"] is True
    # training from the installed extension: the worker runs the installed package with the bundled wheels
    assert result["train"] == ["FINISHED"]
    assert result["worker_module"] == "blender_hierneat.sim"
    assert result["worker_paths"][0] == os.path.join(ext, "user_default")
    assert os.path.dirname(os.path.dirname(result["mujoco_file"])) in result["worker_paths"]
    assert result["train_state"] == "DONE", (result["train_message"], result["worker_log"])
    assert result["after_disable"] is False
