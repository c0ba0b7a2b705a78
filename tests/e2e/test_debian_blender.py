"""End to end through a real Blender binary: Debian's blender 3.4.1 (legacy action.fcurves path),
with mujoco-core, neat-python and numpy on its path from scripts/install_blender_debian.sh.

Skipped only when no ``blender`` binary is on PATH (or $HIERNEAT_BLENDER): CI installs it. The
dependency folder ($HIERNEAT_BLENDER_SITE, default ~/.cache/blender_hierneat/blender-site-py311)
is made by the install script's --deps-only step when it is missing.
"""

import os
import shutil
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(ROOT, "tests", "ops"))
from ops_helpers import glb_animation, tiny_settings_file, train_controller_cli, validate_glb  # noqa: E402

BLENDER = os.environ.get("HIERNEAT_BLENDER") or shutil.which("blender")
SITE = os.environ.get("HIERNEAT_BLENDER_SITE",
                      os.path.expanduser("~/.cache/blender_hierneat/blender-site-py311"))
HEADLESS = os.path.join(ROOT, "blender_hierneat", "headless.py")

pytestmark = pytest.mark.skipif(BLENDER is None, reason="no blender binary (apt-get install blender; "
                                                        "scripts/install_blender_debian.sh)")


@pytest.fixture(scope="module")
def site():
    if not any(n.startswith(".hierneat-deps-") for n in (os.listdir(SITE) if os.path.isdir(SITE) else [])):
        run = subprocess.run(["bash", os.path.join(ROOT, "scripts", "install_blender_debian.sh"), "--deps-only",
                              SITE], capture_output=True, text=True, timeout=600)
        assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    return SITE


def blender(*args, site, cwd, timeout=300):
    env = {**os.environ, "HIERNEAT_PYTHONPATH": site}
    env.pop("PYTHONPATH", None)
    cmd = [BLENDER, "-b", "--factory-startup", "--python-exit-code", "1", "--python", HEADLESS, "--",
           *map(str, args)]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=str(cwd), env=env)


def test_bake_a_cli_controller_and_export_through_blender(tmp_path, site):
    ctl = train_controller_cli(tmp_path)                 # plain `python -m blender_hierneat.sim train`
    out = tmp_path / "out"
    run = blender("--add-humanoid", "--controller", ctl, "--bake", "--pushes", "--reach", "--frames", 1, 48,
                  "--fps", 24, "--save", out / "scene.blend", "--export", out / "motion.glb",
                  "--export", out / "motion.fbx", "--render", out / "motion.png", "--render-frames", 2,
                  "--render-size", 100, 150, site=site, cwd=tmp_path)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    print("\n" + next(x for x in run.stdout.splitlines() if x.startswith("headless: Blender")))
    assert "baked 48 frames of 16 bones" in run.stdout
    for name in ("scene.blend", "motion.glb", "motion.fbx", "motion.png"):
        assert (out / name).stat().st_size > 1000, name
    report = validate_glb(out / "motion.glb")
    assert report["issues"]["numErrors"] == 0, report["issues"]["messages"]
    anim = glb_animation(out / "motion.glb")
    assert anim["animations"] == 1 and anim["keys"] == [48] and anim["channels"] >= 16


def test_train_inside_blender_with_its_own_python(tmp_path, site):
    """The worker runs on the Python under Blender's sys.prefix, with the deps folder on its path."""
    run = blender("--add-humanoid", "--train", "--modules", "posing", "--population", 12, "--generations", 1,
                  "--workers", 1, "--settings", tiny_settings_file(tmp_path), "--jobs-dir", tmp_path / "jobs",
                  "--bake", "--frames", 1, 24, "--export", tmp_path / "posing.fbx", site=site, cwd=tmp_path)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    assert "training: posing generation 1/1" in run.stdout and (tmp_path / "posing.fbx").is_file()
    started = next(x for x in run.stdout.splitlines() if x.startswith("training: worker pid"))
    print("\n" + started)
    if BLENDER == "/usr/bin/blender":                  # Debian's: Blender's ABI, not the first python3.11 on PATH
        assert "interpreter /usr/bin/python3.11" in started


def test_a_failure_exits_nonzero_with_one_line(tmp_path, site):
    run = blender("--add-humanoid", "--controller", tmp_path / "missing.json", "--bake", site=site, cwd=tmp_path)
    assert run.returncode == 1
    assert [x for x in run.stderr.splitlines() if x.startswith("headless: error:")] == \
        [f"headless: error: --controller: no file {tmp_path / 'missing.json'}"]
