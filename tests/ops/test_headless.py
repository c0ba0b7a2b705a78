"""headless.py with bpy from PyPI: add humanoid -> tiny train -> bake -> save -> export GLB + FBX -> render."""

import os
import subprocess
import sys

import pytest

from ops_helpers import BPY_REASON, ROOT, glb_animation, tiny_settings_file, validate_glb

bpy = pytest.importorskip("bpy", reason=BPY_REASON)

HEADLESS = os.path.join(ROOT, "blender_hierneat", "headless.py")


def headless(*args, cwd, timeout=300):
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}     # the script finds its package itself
    return subprocess.run([sys.executable, HEADLESS, *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, cwd=str(cwd), env=env)


def test_the_whole_pipeline(tmp_path):
    out = tmp_path / "out"
    run = headless("--add-humanoid", "--export-rig", out / "rig.json",
                   "--train", "--modules", "posing,standing", "--population", 12, "--generations", 1,
                   "--workers", 1, "--settings", tiny_settings_file(tmp_path), "--jobs-dir", tmp_path / "jobs",
                   "--bake", "--pushes", "--frames", 1, 48, "--fps", 24,
                   "--save", out / "scene.blend", "--export", out / "motion.glb", "--export", out / "motion.fbx",
                   "--render", out / "motion.png", "--render-frames", 3, "--render-size", 120, 180, cwd=tmp_path)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    for name in ("rig.json", "scene.blend", "motion.glb", "motion.fbx", "motion.png"):
        assert (out / name).stat().st_size > 1000, name
    lines = run.stdout.splitlines()
    assert any(x.startswith("training: posing generation 1/1 best") for x in lines)
    assert any(x.startswith("training: standing generation 1/1 best") and "100%" in x for x in lines)
    assert any(x.startswith("training finished: posing, standing") for x in lines)
    report = validate_glb(out / "motion.glb")
    assert report["issues"]["numErrors"] == 0, report["issues"]["messages"]
    anim = glb_animation(out / "motion.glb")
    assert anim["animations"] == 1 and anim["keys"] == [48] and anim["channels"] >= 16
    assert (out / "motion.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the saved file opens with the action on the armature and the trained controller set
    check = ("import bpy, sys; sys.path.insert(0, sys.argv[2]); import blender_hierneat; "
             "blender_hierneat.register(); bpy.ops.wm.open_mainfile(filepath=sys.argv[1]); "
             "arm = [o for o in bpy.data.objects if o.type == 'ARMATURE'][0]; "
             "print('ACTION', arm.animation_data.action.name, bpy.context.scene.frame_end, "
             "bpy.context.scene.hierneat.playback.controller_path.endswith('controller.json'))")
    res = subprocess.run([sys.executable, "-c", check, str(out / "scene.blend"), ROOT], capture_output=True,
                         text=True, timeout=120)
    assert "ACTION humanoid16_hierneat 48 True" in res.stdout, res.stdout[-2000:] + res.stderr[-2000:]


def test_an_existing_blend_and_controller(tmp_path):
    from ops_helpers import train_controller_cli

    ctl = train_controller_cli(tmp_path, modules="posing,standing,reaching")
    blend = tmp_path / "scene.blend"
    run = headless("--add-humanoid", "--save", blend, cwd=tmp_path)
    assert run.returncode == 0, run.stderr[-3000:]
    run = headless("--blend", blend, "--frames", 1, 30, "--add-target", -0.3, -0.4, 1.3, -0.15, -0.45, 1.5,
                   "--controller", ctl, "--bake", "--modules-on", "standing,reaching",
                   "--export", tmp_path / "reach.fbx", "--render", tmp_path / "reach.png", "--render-frames", 2,
                   "--render-size", 80, 120, cwd=tmp_path)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    assert "modules on: standing, reaching" in run.stdout and "reach target 'Target'" in run.stdout
    assert (tmp_path / "reach.fbx").stat().st_size > 1000 and (tmp_path / "reach.png").is_file()


@pytest.mark.parametrize("args, message", [
    (["--add-humanoid", "--bake"], "--bake needs a controller"),
    (["--add-humanoid", "--export", "x.obj"], "must end in .glb or .fbx"),
    (["--blend", "missing.blend"], "--blend: no file"),
    (["--bake"], "the scene has no armature"),
    (["--add-humanoid", "--train", "--modules", "walking"], "training: unknown module 'walking'"),
    (["--add-humanoid", "--train", "--population", "2"], "training: population must be an integer >= 4, got 2"),
    (["--add-humanoid", "--controller", "nope.json", "--bake"], "--controller: no file"),
])
def test_failures_give_one_clear_line_and_a_nonzero_exit(tmp_path, args, message):
    run = headless(*args, cwd=tmp_path)
    assert run.returncode == 1, run.stdout[-2000:] + run.stderr[-2000:]
    errors = [x for x in run.stderr.splitlines() if x.startswith("headless: error:")]
    assert len(errors) == 1 and message in errors[0], run.stderr[-2000:]


def test_partial_settings_train_headless(tmp_path):
    """The issue's partial settings file through headless.py: options not given come from it."""
    import json

    settings = tmp_path / "part.json"
    settings.write_text(json.dumps({"tasks": {"posing": {"weights": {"rest_pose": 1.0}}}, "generations": {"posing": 1},
                                    "population": 8, "modules": ["posing"], "final_candidates": 1,
                                    "final_episodes": 1, "stop_at_targets": False}))
    run = headless("--add-humanoid", "--train", "--workers", 1, "--settings", settings, "--jobs-dir", tmp_path / "jobs",
                   cwd=tmp_path)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    assert any(x.startswith("training: posing generation 1/1 best") for x in run.stdout.splitlines())
    from blender_hierneat.sim.control.controller import Controller

    [ctl] = list((tmp_path / "jobs").glob("*/controller.json"))
    c = Controller.load(str(ctl))
    assert c.module_names() == ["posing"] and c.training["population"] == 8


def test_progress_lines_name_each_events_own_module():
    """One poll can hold posing's last generation, module_done and standing's first: each line
    names its own module and numbers, and only the last carries the overall progress."""
    import importlib.util
    from types import SimpleNamespace

    spec = importlib.util.spec_from_file_location("headless_under_test", HEADLESS)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    st = SimpleNamespace(module="standing", progress=1.0, elapsed=12.0, remaining=0.0, events=[
        {"type": "generation", "module": "posing", "generation": 0, "generations": 1, "best": 3.5,
         "fitness_max": 600},
        {"type": "module_done", "module": "posing"},
        {"type": "generation", "module": "standing", "generation": 0, "generations": 1, "best": 7.25,
         "fitness_max": 800}])
    lines = mod.progress_lines(st)
    assert len(lines) == 2
    assert lines[0].startswith("training: posing generation 1/1 best 3.50 of 600") and "%" not in lines[0]
    assert lines[1].startswith("training: standing generation 1/1 best 7.25 of 800") and "100%" in lines[1]
