"""Fault scenarios of training (the panel's job path, :mod:`blender_hierneat.sim.training.jobs`, and
the CLI): a worker killed mid-generation and resumed, a full disk while writing a checkpoint, the job
events or the controller, the job folder deleted while training, cancel during the first generation,
a corrupted checkpoint on resume. (Blender killed: tests/ops/test_ops_train.py::test_no_worker_outlives_blender,
the worker stops itself through the cancel path.)"""

import errno
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import pytest

from blender_hierneat.sim import cli
from blender_hierneat.sim.rig.files import find_rig
from blender_hierneat.sim.rig.spec import RigSpec
from blender_hierneat.sim.training import jobs
from blender_hierneat.sim.training.events import read_events
from conftest import ROOT

TINY = {"final_candidates": 1, "final_episodes": 1, "stop_at_targets": False}


@pytest.fixture(scope="module")
def settings_file(tmp_path_factory):
    p = tmp_path_factory.mktemp("settings") / "tiny.json"
    p.write_text(json.dumps(TINY))
    return str(p)


def _request(settings_file, generations=3, population=8):
    return jobs.train_request(modules=["posing"], population=population, generations=generations, seed=2,
                              workers=1, settings_path=settings_file)


def _start(folder, request):
    os.makedirs(folder, exist_ok=True)
    RigSpec.load(find_rig()).save(os.path.join(folder, "rig.json"))
    return jobs.start_job(str(folder), request, sys.executable)


def _poll(job, until, timeout=120.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        st = jobs.poll_job(job)
        if until(st):
            return st
        time.sleep(0.05)
    raise AssertionError(f"timed out: {job.status}")


def _checkpointed(job):
    """A condition for _poll: a checkpoint was written after a finished generation."""
    return lambda st: st.generation >= 1 and any(e["type"] == "checkpoint" for e in read_events(job.events_path)[0])


def _generations(job):
    return [e for e in read_events(job.events_path)[0] if e["type"] == "generation"]


@pytest.fixture(scope="module")
def straight(tmp_path_factory, settings_file):
    """The uninterrupted run's controller bytes (3 posing generations, population 8)."""
    job = _start(tmp_path_factory.mktemp("straight") / "job", _request(settings_file))
    st = _poll(job, lambda s: s.finished)
    assert st.state == jobs.DONE, st.message
    with open(job.controller_path, "rb") as fh:
        return fh.read()


def test_sigkill_mid_generation_then_resume_gives_the_same_controller(tmp_path, settings_file, straight):
    job = _start(tmp_path / "job", _request(settings_file))
    _poll(job, _checkpointed(job))                        # generation 0 done and checkpointed; 1 is running
    job.process.send_signal(signal.SIGKILL)               # no handler runs: nothing more is written
    st = _poll(job, lambda s: s.finished, timeout=30)
    assert st.state == jobs.FAILED and job.process.returncode == -signal.SIGKILL
    assert not os.path.exists(job.controller_path)
    done_before = len(_generations(job))
    assert done_before < 3                                # it really was killed mid-run
    resumed = jobs.resume_job(job.folder, sys.executable)
    st = _poll(resumed, lambda s: s.finished)
    assert st.state == jobs.DONE, st.message
    gens = [e["generation"] for e in _generations(resumed)]
    assert gens == list(range(3))                         # each generation once (the killed one re-run)
    with open(resumed.controller_path, "rb") as fh:
        assert fh.read() == straight


def test_cancel_during_the_first_generation_then_resume(tmp_path, settings_file, straight):
    job = _start(tmp_path / "job", _request(settings_file))
    _poll(job, lambda s: any(e.get("type") == "start" for e in s.events) or s.generation > 0)
    jobs.cancel_job(job)
    st = _poll(job, lambda s: s.finished, timeout=60)
    assert not _generations(job), "the first generation finished before the cancel: not this scenario"
    assert st.state == jobs.CANCELLED and job.process.returncode == 130
    assert st.message == "cancelled before a generation finished: no controller" and st.controller is None
    assert not os.path.exists(job.controller_path)
    assert os.path.isfile(os.path.join(job.checkpoint_dir, "checkpoint.json"))   # the initial population
    resumed = jobs.resume_job(job.folder, sys.executable)
    assert _poll(resumed, lambda s: s.finished).state == jobs.DONE
    with open(resumed.controller_path, "rb") as fh:
        assert fh.read() == straight


def test_job_folder_deleted_while_training(tmp_path, settings_file):
    job = _start(tmp_path / "job", _request(settings_file, generations=200))
    _poll(job, lambda s: s.generation >= 1)
    while os.path.exists(job.folder):                     # as a file manager would (the worker may be mid-write)
        shutil.rmtree(job.folder, ignore_errors=True)
    st = _poll(job, lambda s: s.finished, timeout=60)
    # it stopped itself (exit code 1 from the failed write), not killed after jobs.CANCEL_GRACE_SECONDS
    assert job.process.returncode != -signal.SIGKILL
    assert st.state == jobs.FAILED
    assert st.message.startswith(f"the job folder {job.folder} was deleted while training: the worker stopped")
    assert job.process.returncode not in (0, None)
    assert not os.path.exists(job.folder)                 # not re-created by a later write


@pytest.mark.parametrize("damage, message", [
    (lambda t: t[: len(t) // 2], "truncated"),
    (lambda t: t.replace('"weight": ', '"weight": "heavy", "w": ', 1), "damaged checkpoint"),
    (lambda t: "", "JSON"),
])
def test_a_corrupted_checkpoint_on_resume_is_an_error_not_a_restart(tmp_path, settings_file, damage, message):
    job = _start(tmp_path / "job", _request(settings_file, generations=200))
    _poll(job, _checkpointed(job))
    jobs.cancel_job(job)
    assert _poll(job, lambda s: s.finished, timeout=60).state == jobs.CANCELLED
    ck = os.path.join(job.checkpoint_dir, "checkpoint.json")
    with open(ck, encoding="utf-8") as fh:
        text = damage(fh.read())
    with open(ck, "w", encoding="utf-8") as fh:
        fh.write(text)
    controller_before = os.stat(job.controller_path).st_mtime_ns
    events_before = len(read_events(job.events_path)[0])
    resumed = jobs.resume_job(job.folder, sys.executable)
    st = _poll(resumed, lambda s: s.finished, timeout=60)
    assert st.state == jobs.FAILED
    assert "checkpoint.json" in st.message and message in st.message and "\n" not in st.message, st.message
    with open(ck, encoding="utf-8") as fh:
        assert fh.read() == text                           # not overwritten by a fresh start
    assert os.stat(job.controller_path).st_mtime_ns == controller_before
    assert len(read_events(job.events_path)[0]) == events_before      # no new generation, no start


# ------------------------------------------------------------------ disk full
@pytest.fixture
def small_disk(tmp_path):
    """A real 16 MB tmpfs (needs root, as in CI); ENOSPC comes from the kernel."""
    mount = tmp_path / "disk"
    mount.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=16m", "tmpfs", str(mount)], capture_output=True,
                       text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({r.stderr.strip() or 'mount failed'}): needs root")
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], check=False)


def _fill(folder):
    """Fill the file system of ``folder`` to the last byte."""
    for name, block in (("filler", 1 << 20), ("filler2", 512)):        # then the last partial block
        with open(os.path.join(folder, name), "wb", buffering=0) as fh:
            try:
                while True:
                    fh.write(b"\0" * block)
            except OSError as exc:
                assert exc.errno == errno.ENOSPC


def _main(argv):
    """cli.main in this process, with pytest's SIGTERM/SIGINT handlers put back afterwards."""
    handlers = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        return cli.main(argv)
    finally:
        for s, h in handlers.items():
            signal.signal(s, h)


def _free(disk):
    for name in ("filler", "filler2"):
        os.unlink(disk / name)


def _train_in_process(argv, fill_after_checkpoints, fill_at):
    """cli.main(argv) in this process; after ``fill_after_checkpoints`` checkpoints the disk at
    ``fill_at`` is filled. Returns (exit code, stderr lines)."""
    from blender_hierneat.sim.training import trainer as trainer_mod

    real = trainer_mod.Trainer.save_checkpoint
    count = [0]

    def save_and_fill(self):
        path = real(self)
        count[0] += 1
        if count[0] == fill_after_checkpoints:
            _fill(fill_at)
        return path

    trainer_mod.Trainer.save_checkpoint = save_and_fill
    try:
        return _main(argv)
    finally:
        trainer_mod.Trainer.save_checkpoint = real


@pytest.mark.parametrize("where", ["checkpoint", "events"])
def test_disk_full_while_writing_a_checkpoint_or_events_keeps_the_previous_checkpoint(
        tmp_path, small_disk, settings_file, capsys, where):
    ck = small_disk / "ck"
    events = (small_disk if where == "events" else tmp_path) / "ev.jsonl"
    argv = ["train", "--modules", "posing", "--population", "8", "--generations", "5", "--workers", "1",
            "--settings", settings_file, "--resume", str(ck), "--events", str(events), "--quiet",
            "--out", str(tmp_path / "c.json")]
    seen = {}
    from blender_hierneat.sim.training import trainer as trainer_mod

    real = trainer_mod.Trainer.save_checkpoint

    def remember(self):                       # the checkpoint as it was when the disk filled up
        path = real(self)
        seen["bytes"] = open(path, "rb").read()
        return path

    trainer_mod.Trainer.save_checkpoint = remember
    try:
        code = _train_in_process(argv, 2, small_disk)
    finally:
        trainer_mod.Trainer.save_checkpoint = real
    err = [x for x in capsys.readouterr().err.splitlines() if x.strip()]
    assert code == 2 and len(err) == 1, err
    checkpoint_error = (f"error: cannot write checkpoint {ck / 'checkpoint.json'}: No space left on device "
                        f"(the previous checkpoint is kept)")
    if where == "checkpoint":
        assert err[0] == checkpoint_error
    else:   # events on the full disk too: whichever write the kernel refuses first is named
        assert err[0] in (checkpoint_error, f"error: cannot write job events to {events}: No space left on device")
    assert (ck / "checkpoint.json").read_bytes() == seen["bytes"]          # intact: the one before the full disk
    assert [p.name for p in ck.iterdir()] == ["checkpoint.json"]            # no temp file left behind
    assert not (tmp_path / "c.json").exists()
    # space again: the same command resumes from that checkpoint and finishes
    _free(small_disk)
    assert _main(argv) == 0
    assert len(json.loads((tmp_path / "c.json").read_text())["modules"][0]["history"]) == 5


def test_disk_full_while_writing_the_controller(tmp_path, small_disk, settings_file, capsys, straight):
    """The last checkpoint is on another disk; the controller's disk is full: a clear error, and the same
    command finishes the job later (same bytes as an uninterrupted run)."""
    out = small_disk / "controller.json"
    argv = ["train", "--modules", "posing", "--population", "8", "--generations", "3", "--seed", "2",
            "--workers", "1", "--settings", settings_file, "--resume", str(tmp_path / "ck"), "--quiet",
            "--out", str(out)]
    code = _train_in_process(argv, 4, small_disk)       # 3 generations + module_done: then the disk is full
    err = [x for x in capsys.readouterr().err.splitlines() if x.strip()]
    assert code == 2 and len(err) == 1, err
    assert err[0] == (f"error: cannot write controller {out}: No space left on device; the checkpoint in "
                      f"{tmp_path / 'ck'} is kept: run the same command again to finish")
    assert not out.exists() and sorted(p.name for p in small_disk.iterdir()) == ["filler", "filler2"]
    _free(small_disk)
    assert _main(argv) == 0
    assert out.read_bytes() == straight


def test_disk_full_without_root_low_level_write_fails(tmp_path, settings_file, capsys, monkeypatch):
    """Where no tmpfs can be mounted: the file write itself raises ENOSPC for the second checkpoint."""
    import builtins

    real_open = builtins.open
    ck_tmp = f".checkpoint.json.{os.getpid()}.tmp"
    calls = [0]

    class FullFile:
        def __init__(self, fh):
            self.fh = fh

        def write(self, data):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

        def __getattr__(self, name):
            return getattr(self.fh, name)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.fh.close()

    def fake_open(file, mode="r", *a, **kw):
        fh = real_open(file, mode, *a, **kw)
        if str(file).endswith(ck_tmp) and "w" in mode:
            calls[0] += 1
            if calls[0] >= 2:
                return FullFile(fh)
        return fh

    ck = tmp_path / "ck"
    argv = ["train", "--modules", "posing", "--population", "8", "--generations", "3", "--workers", "1",
            "--settings", settings_file, "--resume", str(ck), "--quiet", "--out", str(tmp_path / "c.json")]
    monkeypatch.setattr(builtins, "open", fake_open)
    try:
        code = _main(argv)
    finally:
        monkeypatch.undo()
    err = [x for x in capsys.readouterr().err.splitlines() if x.strip()]
    assert code == 2 and err == [f"error: cannot write checkpoint {ck / 'checkpoint.json'}: No space left on "
                                 f"device (the previous checkpoint is kept)"]
    d = json.loads((ck / "checkpoint.json").read_text())
    assert d["evolution"]["generation"] == 1 and [p.name for p in ck.iterdir()] == ["checkpoint.json"]
