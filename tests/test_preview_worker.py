"""The live preview's worker protocol (:mod:`blender_hierneat.sim.training.preview`, ``sim preview
--serve``): one process answers request after request, a request it cannot play is answered with an
error naming why and the worker stays up, closing its stdin ends it. (Previews of a real training
job keyed onto a ghost armature: tests/ops/test_ops_train.py.)"""

import os
import sys
import time

from blender_hierneat.sim.rig.files import find_rig
from blender_hierneat.sim.training import jobs, preview
from blender_hierneat.sim.training.events import read_events


def _answer(worker, timeout=120.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        answer = preview.poll_preview(worker)
        if answer is not None:
            return answer
        time.sleep(0.05)
    raise AssertionError("no answer from the preview worker")


def test_one_worker_answers_each_request_and_ends_when_its_stdin_closes(tmp_path):
    job_folder = tmp_path / "job"
    job_folder.mkdir()
    (job_folder / "rig.json").write_text(open(find_rig(), encoding="utf-8").read())
    worker = preview.start_preview_worker(str(tmp_path / "preview"), str(job_folder), sys.executable)
    try:
        assert preview.request_preview(worker, seconds=1.0) == 1 and worker.busy
        first = _answer(worker)
        assert first.state == preview.FAILED and first.request == 1
        assert "checkpoint" in first.message and str(job_folder / "ck") in first.message    # none written yet
        assert worker.alive and not worker.busy
        assert preview.request_preview(worker, seconds=-2.0) == 2
        second = _answer(worker)
        assert second.state == preview.FAILED and "positive number" in second.message and worker.alive
    finally:
        jobs._close_stdin(worker.job)
    assert worker.job.process.wait(30) == 0                         # stdin closed: it leaves on its own
    events, _ = read_events(worker.job.events_path)
    assert [(e["type"], e["request"]) for e in events] == [("error", 1), ("error", 2)]


def test_a_dead_worker_is_an_answer_not_a_hang(tmp_path):
    job_folder = tmp_path / "job"
    job_folder.mkdir()
    worker = preview.start_preview_worker(str(tmp_path / "preview"), str(job_folder), sys.executable)
    worker.job.process.kill()
    worker.job.process.wait(10)
    try:
        preview.request_preview(worker)
    except OSError as exc:                                          # the pipe is already broken
        assert f"pid {worker.job.pid}" in str(exc) and not worker.busy
        return
    answer = _answer(worker, timeout=10)
    assert answer.state == preview.FAILED and "exited with code" in answer.message
    assert not os.path.exists(worker.job.trajectory_path)
