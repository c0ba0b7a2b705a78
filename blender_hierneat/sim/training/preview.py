"""Live preview of a training job: one worker process for the whole job. No bpy in this module.

:func:`start_preview_worker` starts ``python -m blender_hierneat.sim preview --serve`` on a training
job's folder; it imports and builds once, then waits on its stdin for requests.
:func:`request_preview` writes one request line (play the best controller of the job's latest
checkpoint for ``seconds``); the worker answers with a ``done`` (or ``error``) event carrying the
request's id in ``<folder>/events.jsonl`` and the trajectory in ``<folder>/trajectory.json``;
:func:`poll_preview` reads it. One request at a time. Closing its stdin (:func:`stop_preview_worker`,
or Blender dying) ends the worker; it is in the jobs registry, so :func:`.jobs.terminate_all` reaps it.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from typing import Optional, Sequence

from . import jobs

WAITING, DONE, FAILED = "WAITING", "DONE", "FAILED"


@dataclass
class PreviewWorker:
    """A running preview worker and the request it is answering (``asked`` > ``answered``)."""

    job: jobs.PlayJob
    job_folder: str             # the training job it previews
    asked: int = 0              # id of the last request sent
    answered: int = 0           # id of the last request answered

    @property
    def busy(self) -> bool:
        return self.asked > self.answered

    @property
    def alive(self) -> bool:
        return self.job.process.poll() is None


@dataclass
class PreviewAnswer:
    state: str                  # DONE or FAILED
    request: int
    summary: dict               # the worker's report (module, generations, description, frames)
    message: str = ""           # why it failed
    trajectory_path: str = ""


def serve_command(interpreter: str, folder: str, job_folder: str) -> list[str]:
    return [interpreter, "-m", jobs.WORKER_MODULE, "preview", "--serve",
            "--rig", os.path.join(job_folder, "rig.json"), "--checkpoint", os.path.join(job_folder, "ck"),
            "--out", os.path.join(folder, "trajectory.json"), "--events", os.path.join(folder, "events.jsonl")]


def start_preview_worker(folder: str, job_folder: str, interpreter: str,
                         paths: Optional[Sequence[str]] = None) -> PreviewWorker:
    """Start the preview worker of the training job in ``job_folder`` (its files in ``folder``,
    created). Returns at once; it answers :func:`request_preview`."""
    jobs.check_interpreter(interpreter)
    os.makedirs(folder, exist_ok=True)
    return PreviewWorker(job=jobs._start_play_worker(folder, serve_command(interpreter, folder, job_folder), paths),
                         job_folder=job_folder)


def request_preview(worker: PreviewWorker, seconds: float = 3.0, fps: float = 24.0, seed: int = 0) -> int:
    """Ask for a preview of the job's latest checkpoint; returns the request id. OSError when the
    worker has gone (start another)."""
    if worker.busy:
        raise ValueError("the preview worker is still answering the previous request")
    worker.asked += 1
    line = json.dumps({"id": worker.asked, "seconds": float(seconds), "fps": float(fps), "seed": int(seed)})
    try:
        worker.job.process.stdin.write((line + "\n").encode())
        worker.job.process.stdin.flush()
    except (OSError, ValueError) as exc:          # a broken pipe, a closed stdin
        worker.answered = worker.asked
        raise OSError(f"the preview worker (pid {worker.job.pid}) has gone: {exc}") from None
    return worker.asked


def poll_preview(worker: PreviewWorker) -> Optional[PreviewAnswer]:
    """The answer to the last request once it is there (None while the worker plays it, or when
    nothing is asked); FAILED when the worker died. Never blocks."""
    if not worker.busy:
        return None
    job = worker.job
    rc, events = job.read_new_events()
    for ev in events:
        if ev.get("request") != worker.asked or ev.get("type") not in ("done", "error"):
            continue
        worker.answered = worker.asked
        summary = {k: v for k, v in ev.items() if k not in ("type", "time", "elapsed", "request")}
        if ev["type"] == "done":
            return PreviewAnswer(DONE, worker.asked, summary, trajectory_path=job.trajectory_path)
        return PreviewAnswer(FAILED, worker.asked, summary, message=str(ev.get("message") or "preview failed"))
    if rc is not None:
        worker.answered = worker.asked
        job.status.state = jobs.FAILED
        return PreviewAnswer(FAILED, worker.asked, {}, message=job.exit_message("preview worker", rc))
    return None


def stop_preview_worker(worker: PreviewWorker) -> None:
    """End the worker (its stdin closed and SIGTERM); does not wait."""
    jobs._close_stdin(worker.job)
    jobs.cancel_job(worker.job)
    worker.job.status.state = jobs.CANCELLED       # jobs.forget_finished drops it once it has exited
