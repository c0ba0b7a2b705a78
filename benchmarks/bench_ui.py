"""The add-on's worker latencies, without Blender (the same sim code the panel drives):

    nice -n 10 python benchmarks/bench_ui.py [--cancels 3] [--previews 4] [--rig R.json]

- **Cancel**: a training job (posing, ``--population``, one simulation thread) is cancelled
  mid-generation, at a different point of the generation each time; printed: seconds from
  SIGTERM to the worker's exit, split at the worker's ``cancelled`` event (stopping the
  generation and writing checkpoint + controller) and the rest (interpreter exit). The same for a
  bake worker (``sim play``, 6000 frames) cancelled while it simulates. Target: 2 s.
- **Live preview**: a preview of the job's checkpoint as one process per generation (``sim
  preview``, how it was) and as requests to the job's one worker (``sim preview --serve``, how it
  is): seconds from asking to the trajectory, each, and their ratio.

Every figure is printed with the load average; the ratios are measured in the same run.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "tests", "ops"))


def _load() -> str:
    return f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores"


def _wait(cond, timeout: float, what: str, step: float = 0.01) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            raise TimeoutError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(step)


def _exit_time(process, timeout: float = 60.0) -> float:
    """Wait for ``process`` to exit, polling every 5 ms; returns the monotonic time it was seen gone."""
    _wait(lambda: process.poll() is not None, timeout, "the worker to exit", step=0.005)
    return time.monotonic()


def bench_cancel(rig: str, settings: str, folder: str, count: int, population: int) -> list:
    from blender_hierneat.sim.training import jobs
    from blender_hierneat.sim.training.events import read_events

    rows = []
    for i in range(count):
        job_folder = jobs.new_job_folder(folder)
        with open(rig, encoding="utf-8") as src, open(os.path.join(job_folder, "rig.json"), "w") as dst:
            dst.write(src.read())
        request = jobs.train_request(modules=["posing"], population=population, generations=200, workers=1,
                                     settings_path=settings)
        job = jobs.start_job(job_folder, request, sys.executable)
        _wait(lambda: jobs.poll_job(job).generation >= 1, 300, "a first generation", step=0.05)
        per_gen = job.stage_seconds["posing"][-1]
        time.sleep(per_gen * (i + 1) / (count + 1))          # somewhere inside the next generation
        t0 = time.monotonic()
        wall0 = time.time()
        jobs.cancel_job(job)
        t_exit = _exit_time(job.process)
        events, _ = read_events(job.events_path)
        cancelled = next((e for e in events if e["type"] == "cancelled"), None)
        to_event = cancelled["time"] - wall0 if cancelled else float("nan")
        rows.append({"total_s": t_exit - t0, "to_cancelled_event_s": to_event,
                     "generation_s": per_gen, "exit_code": job.process.returncode})
        jobs.poll_job(job)
    return rows


def bench_bake_cancel(controller: str, folder: str, count: int) -> list:
    from blender_hierneat.sim.control.playback import PlaybackRequest
    from blender_hierneat.sim.training import jobs

    rows = []
    for i in range(count):
        job = jobs.start_play_job(tempfile.mkdtemp(dir=folder), controller,
                                  PlaybackRequest(seconds=250.0, fps=24.0), sys.executable)
        _wait(lambda: jobs.poll_play_job(job).progress > 0.0, 120, "bake progress", step=0.02)
        time.sleep(0.2 * i)
        t0 = time.monotonic()
        jobs.cancel_job(job)
        rows.append({"total_s": _exit_time(job.process) - t0, "exit_code": job.process.returncode})
        jobs.poll_play_job(job)
    return rows


def bench_preview(job_folder: str, folder: str, count: int) -> dict:
    from blender_hierneat.sim.training import jobs
    from blender_hierneat.sim.training import preview

    fresh = []
    for i in range(count):
        out = os.path.join(folder, f"fresh_{i}.json")
        cmd = [sys.executable, "-m", jobs.WORKER_MODULE, "preview", "--rig", os.path.join(job_folder, "rig.json"),
               "--checkpoint", os.path.join(job_folder, "ck"), "--seconds", "3", "--fps", "24", "--out", out]
        t0 = time.monotonic()
        run = subprocess.run(cmd, capture_output=True, text=True, env=jobs.worker_env(jobs.import_paths()))
        if run.returncode != 0:
            raise RuntimeError(run.stderr[-2000:])
        fresh.append(time.monotonic() - t0)
    worker = preview.start_preview_worker(os.path.join(folder, "served"), job_folder, sys.executable)
    served = []
    try:
        for _ in range(count):
            t0 = time.monotonic()
            preview.request_preview(worker, seconds=3.0, fps=24.0)
            answer = None

            def answered():
                nonlocal answer
                answer = preview.poll_preview(worker)
                return answer is not None

            _wait(answered, 120, "a preview")
            if answer.state != preview.DONE:
                raise RuntimeError(answer.message)
            served.append(time.monotonic() - t0)
    finally:
        preview.stop_preview_worker(worker)
        worker.job.process.wait(10)
    return {"fresh_s": fresh, "served_s": served}


def _train_job(rig: str, settings: str, folder: str) -> str:
    """A stopped training job with a checkpoint (posing, 1 generation) to preview."""
    job_folder = os.path.join(folder, "previewed")
    os.makedirs(job_folder)
    with open(rig, encoding="utf-8") as src, open(os.path.join(job_folder, "rig.json"), "w") as dst:
        dst.write(src.read())
    cmd = [sys.executable, "-m", "blender_hierneat.sim", "train", "--rig", os.path.join(job_folder, "rig.json"),
           "--modules", "posing", "--population", "12", "--generations", "1", "--workers", "1",
           "--settings", settings, "--out", os.path.join(job_folder, "controller.json"),
           "--resume", os.path.join(job_folder, "ck"), "--quiet"]
    subprocess.run(cmd, check=True, capture_output=True, cwd=ROOT, env={**os.environ, "PYTHONPATH": ROOT})
    return job_folder


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cancels", type=int, default=3)
    ap.add_argument("--previews", type=int, default=4)
    ap.add_argument("--population", type=int, default=100, help="of the cancelled training job (default: "
                                                                   "the training default)")
    ap.add_argument("--rig", help="RigSpec JSON (default: the shipped humanoid)")
    args = ap.parse_args(argv)

    from ops_helpers import tiny_settings_file

    from blender_hierneat.sim.rig.files import default_controller, find_rig

    rig = args.rig or find_rig()
    with tempfile.TemporaryDirectory(prefix="bench_ui_") as folder:
        settings = tiny_settings_file(folder)
        print(f"[{_load()}]", flush=True)
        rows = bench_cancel(rig, settings, folder, args.cancels, args.population)
        for r in rows:
            print(f"cancel training mid-generation (population {args.population}, generation "
                  f"{r['generation_s']:.2f} s): {r['total_s']:.2f} s to "
                  f"exit (cancelled event after {r['to_cancelled_event_s']:.2f} s, exit code {r['exit_code']})")
        print(f"cancel training: median {statistics.median(r['total_s'] for r in rows):.2f} s, "
              f"max {max(r['total_s'] for r in rows):.2f} s (target 2 s) [{_load()}]", flush=True)
        rows = bench_bake_cancel(default_controller(), folder, args.cancels)
        print(f"cancel bake while simulating: " + ", ".join(f"{r['total_s']:.2f} s" for r in rows)
              + f" (target 2 s) [{_load()}]", flush=True)
        job_folder = _train_job(rig, settings, folder)
        p = bench_preview(job_folder, folder, args.previews)
        fresh, served = statistics.median(p["fresh_s"]), statistics.median(p["served_s"][1:] or p["served_s"])
        print("live preview, a process per generation: " + ", ".join(f"{t:.2f}" for t in p["fresh_s"])
              + " s; the job's one worker: " + ", ".join(f"{t:.2f}" for t in p["served_s"])
              + f" s (the first includes its start) -> median {fresh:.2f} vs {served:.2f} s, "
              f"{fresh / served:.1f}x [{_load()}]")
        print(json.dumps({"preview": p}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
