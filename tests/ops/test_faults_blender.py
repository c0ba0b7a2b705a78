"""Fault scenario: Blender is killed (SIGKILL, no handler runs) while its training worker runs a
generation. The worker sees its stdin pipe close, checkpoints, keeps its best controller and is gone
within 5 s; the job can be resumed from that checkpoint."""

import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from ops_helpers import BPY_REASON, ROOT, process_gone

pytest.importorskip("bpy", reason=BPY_REASON)

from blender_hierneat.sim.control.controller import Controller  # noqa: E402
from blender_hierneat.sim.training.events import read_events  # noqa: E402

BLENDER = textwrap.dedent("""
    import sys, time
    sys.path.insert(0, {root!r})
    import bpy, blender_hierneat
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    blender_hierneat.register()
    from blender_hierneat.ops import training
    bpy.ops.hierneat.add_humanoid()
    tr = bpy.context.scene.hierneat.training
    tr.train_standing = tr.train_reaching = False
    tr.population, tr.generations = 8, 200
    bpy.ops.hierneat.train(settings_path={settings!r}, workers=1, folder={folder!r})
    job = training.active_job()
    print("WORKER", job.pid, job.folder, flush=True)
    while job.status.generation < 1:          # the panel's timer, by hand (background mode)
        training.check_active_job()
        time.sleep(0.05)
    print("RUNNING", flush=True)
    time.sleep(600)                           # "Blender" idles until the test kills it
""")


def test_blender_killed_mid_generation_worker_gone_within_5_s(tmp_path):
    settings = tmp_path / "tiny.json"
    settings.write_text(json.dumps({"final_candidates": 1, "final_episodes": 1, "stop_at_targets": False}))
    script = tmp_path / "blender.py"
    script.write_text(BLENDER.format(root=ROOT, settings=str(settings), folder=str(tmp_path / "jobs")))
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    blender = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                               text=True, env=env)
    pid = folder = None
    try:
        for line in blender.stdout:
            if line.startswith("WORKER "):
                _, pid, folder = line.split(" ", 2)
                pid, folder = int(pid), folder.strip()
            if line.startswith("RUNNING"):
                break
        assert pid, "the training never started"
        blender.send_signal(signal.SIGKILL)
        killed = time.monotonic()
        blender.wait(10)
        while not process_gone(pid) and time.monotonic() - killed < 30:
            time.sleep(0.05)
        gone_after = time.monotonic() - killed
    finally:
        if blender.poll() is None:
            blender.kill()
            blender.wait()
        if pid and not process_gone(pid):
            os.kill(pid, signal.SIGKILL)
    print(f"worker gone {gone_after:.2f} s after Blender was killed")
    assert gone_after <= 5.0, f"the worker outlived Blender by {gone_after:.1f} s"
    events, _ = read_events(os.path.join(folder, "events.jsonl"))
    assert events[-1]["type"] == "cancelled" and events[-1]["controller"], events[-1]
    assert Controller.load(events[-1]["controller"]).module_names() == ["posing"]
    assert os.path.isfile(os.path.join(folder, "ck", "checkpoint.json"))
