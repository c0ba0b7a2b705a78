"""hierneat.train: a worker subprocess followed through poll_job (the panel timer's path), cancel,
failures reported, and no process left behind however Blender ends."""

import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from ops_helpers import BPY_REASON, ROOT, process_gone, tiny_settings_file

bpy = pytest.importorskip("bpy", reason=BPY_REASON)
from ops_helpers import addon, fresh_blender_file  # noqa: E402,F401 - fixtures

from blender_hierneat.ops import panel, training  # noqa: E402
from blender_hierneat.sim.training import jobs  # noqa: E402
from blender_hierneat.sim.control.controller import Controller  # noqa: E402
from blender_hierneat.sim.training.events import read_events  # noqa: E402
from test_ops_panel import RecordingLayout  # noqa: E402


@pytest.fixture
def settings(tmp_path):
    return tiny_settings_file(tmp_path)


def _humanoid(modules=("posing", "standing"), population=12, generations=1):
    assert bpy.ops.hierneat.add_humanoid() == {"FINISHED"}
    tr = bpy.context.scene.hierneat.training
    for m in ("posing", "standing", "reaching"):
        setattr(tr, f"train_{m}", m in modules)
    tr.population, tr.generations, tr.seed = population, generations, 3
    return bpy.context.active_object


def _poll_until_finished(timeout=120.0, through_operator=True):
    """What the panel's timer does, in a loop: the operator (reports) or check_active_job."""
    seen = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if through_operator:
            bpy.ops.hierneat.train_poll()
        else:
            training.check_active_job()
        job = training.active_job()
        seen.append((job.status.state, job.status.module, job.status.generation))
        if job.status.finished:
            return job, seen
        time.sleep(0.2)
    raise AssertionError(f"training did not finish in {timeout} s: {seen[-3:]}")


def test_train_writes_events_and_a_controller_the_panel_adopts(tmp_path, settings):
    _humanoid()
    assert bpy.ops.hierneat.train(settings_path=settings, workers=1, folder=str(tmp_path / "jobs")) == {"FINISHED"}
    job = training.active_job()
    assert job.process.poll() is None and not job.status.finished      # returned while the worker trains
    assert os.path.dirname(job.folder) == str(tmp_path / "jobs") and os.path.isfile(job.rig_path)
    assert "--watch-stdin" in job.command and job.process.stdin is not None
    assert not bpy.ops.hierneat.train.poll()              # one job at a time
    state = bpy.context.window_manager.hierneat_job
    assert state.state == "RUNNING" and state.pid == job.pid
    job, seen = _poll_until_finished()
    assert job.status.state == jobs.DONE, job.status.message
    assert ("RUNNING", "standing", 1) in seen or any(s[1] == "standing" for s in seen)
    # the panel state: finished, full bar, a best fitness, the controller
    assert state.state == "DONE" and state.progress == pytest.approx(1.0)
    assert state.module == "standing" and state.generation == 1 == state.generations
    assert state.best == state.best and state.fitness_max > 0           # not NaN
    ctl = Controller.load(job.controller_path)
    assert ctl.module_names() == ["posing", "standing"]
    assert bpy.path.abspath(bpy.context.scene.hierneat.playback.controller_path) == job.controller_path
    events, _ = read_events(job.events_path)
    kinds = [e["type"] for e in events]
    assert kinds[0] == "start" and kinds[-1] == "done" and kinds.count("generation") == 2
    assert process_gone(job.pid)
    with pytest.raises(ProcessLookupError):
        os.kill(job.pid, 0)
    log = []
    panel.draw_training(RecordingLayout(log), bpy.context)
    labels = " | ".join(x[1] for x in log if x[0] == "label")
    assert "posing: 1 gen, " in labels and "standing: 1 gen, " in labels and "Elapsed" in labels
    assert ("progress", "100%") in log


def test_cancel_keeps_the_best_controller_and_leaves_no_process(tmp_path, settings):
    _humanoid(modules=("posing",), generations=200)
    assert bpy.ops.hierneat.train(settings_path=settings, workers=1, folder=str(tmp_path)) == {"FINISHED"}
    job = training.active_job()
    deadline = time.monotonic() + 60
    while job.status.generation < 1 and time.monotonic() < deadline:   # one generation done
        training.check_active_job()
        time.sleep(0.2)
    assert job.status.generation >= 1 and job.status.state == jobs.RUNNING
    assert 0 < job.status.progress < 0.05 and job.status.remaining is not None
    assert bpy.ops.hierneat.train_cancel() == {"FINISHED"}
    job, _ = _poll_until_finished(timeout=60)
    assert job.status.state == jobs.CANCELLED and job.status.exit_code == 130
    assert job.status.controller == job.controller_path
    assert Controller.load(job.controller_path).module_names() == ["posing"]
    assert bpy.context.window_manager.hierneat_job.state == "CANCELLED"
    assert bpy.path.abspath(bpy.context.scene.hierneat.playback.controller_path) == job.controller_path
    with pytest.raises(ProcessLookupError):
        os.kill(job.pid, 0)
    assert bpy.ops.hierneat.train.poll()                  # a new job may start


def test_resume_continues_a_cancelled_job_to_the_end(tmp_path, settings):
    _humanoid(modules=("posing",), generations=6)
    assert bpy.ops.hierneat.train(settings_path=settings, workers=1, folder=str(tmp_path)) == {"FINISHED"}
    job = training.active_job()
    while job.status.generation < 1:
        training.check_active_job()
        time.sleep(0.1)
    bpy.ops.hierneat.train_cancel()
    job, _ = _poll_until_finished(timeout=60)
    assert job.status.state == jobs.CANCELLED and jobs.can_resume(job.folder)
    log = []
    panel.draw_training(RecordingLayout(log), bpy.context)
    assert [x[1] for x in log if x[0] == "operator"] == ["hierneat.train", "hierneat.train"]     # Start, Resume
    done_before = job.status.generation
    assert bpy.ops.hierneat.train(resume=job.folder) == {"FINISHED"}
    resumed = training.active_job()
    assert resumed is not job and resumed.folder == job.folder
    assert resumed.status.state == jobs.RUNNING and resumed.status.generation == done_before
    resumed, _ = _poll_until_finished(timeout=120)
    assert resumed.status.state == jobs.DONE, resumed.status.message
    gens = [e["generation"] for e in read_events(resumed.events_path)[0] if e["type"] == "generation"]
    assert gens == list(range(6))                                    # each generation once, in order
    assert Controller.load(resumed.controller_path).module_names() == ["posing"]
    with pytest.raises(RuntimeError, match="cannot resume"):
        bpy.ops.hierneat.train(resume=str(tmp_path / "nothing"))


def test_bad_settings_are_refused_before_a_worker_starts(tmp_path):
    _humanoid()
    bad = tmp_path / "bad_settings.json"
    bad.write_text(json.dumps({"tasks": {"posing": {"weights": {"rest_pos": 1.0}}}}))
    with pytest.raises(RuntimeError, match=r"bad_settings\.json: tasks\.posing\.weights\.rest_pos: unknown key"):
        bpy.ops.hierneat.train(settings_path=str(bad), workers=1, folder=str(tmp_path / "jobs"))
    assert not (tmp_path / "jobs").exists()          # no job folder, no worker
    assert training.active_job() is None or training.active_job().status.finished


def test_partial_settings_reach_the_panels_job(tmp_path):
    """The issue's two partial files: the panel's request merges them as the CLI does (its stages)."""
    _humanoid(modules=("posing", "standing"), generations=0)
    part = tmp_path / "part.json"
    part.write_text(json.dumps({"generations": {"posing": 5}, "tasks": {"posing": {"weights": {"rest_pose": 1.0}}}}))
    assert bpy.ops.hierneat.train(settings_path=str(part), workers=1, folder=str(tmp_path)) == {"FINISHED"}
    job = training.active_job()
    try:
        assert job.stages == [("posing", 5), ("standing", 50)]
        assert "--settings" in job.command and str(part) in job.command
    finally:
        jobs.cancel_job(job)
        job.process.wait(60)
    assert process_gone(job.pid)


def test_a_worker_that_dies_without_an_event_is_reported_with_its_output(tmp_path, settings):
    fake = tmp_path / "fake_python"
    ver = "%d.%d" % sys.version_info[:2]          # it passes the version check, then dies
    fake.write_text(f"#!/bin/sh\ncase \"$*\" in *version_info*) echo {ver}; exit 0;; esac\n"
                    "echo 'ModuleNotFoundError: No module named mujoco' >&2\nexit 3\n")
    fake.chmod(0o755)
    _humanoid()
    assert bpy.ops.hierneat.train(settings_path=settings, interpreter=str(fake), folder=str(tmp_path)) == {"FINISHED"}
    with pytest.raises(RuntimeError, match="exited with code 3: ModuleNotFoundError: No module named mujoco"):
        _poll_until_finished(timeout=30)


def test_an_interpreter_of_another_python_version_is_refused_at_start(tmp_path, settings):
    """Not numpy's "importing numpy from its source directory" from the worker: one line naming both versions."""
    other = tmp_path / "python3.12"
    other.write_text("#!/bin/sh\necho 3.12\n")
    other.chmod(0o755)
    _humanoid()
    ver = "%d.%d" % sys.version_info[:2]
    with pytest.raises(RuntimeError, match=rf"the training interpreter .*python3.12 is Python 3.12, Blender needs {ver}"):
        bpy.ops.hierneat.train(settings_path=settings, interpreter=str(other), folder=str(tmp_path))
    assert training.active_job() is None or training.active_job().status.finished


def test_panel_defaults_are_the_trainers():
    from blender_hierneat.sim.training.trainer import TrainSettings

    tr = bpy.context.scene.hierneat.training
    default = TrainSettings()
    assert tr.population == default.population == jobs.train_request().train_settings().population
    assert (tr.seed, tr.mode, tr.generations) == (default.seed, "HIERARCHICAL", 0)
    assert tr.modules() == default.modules
    assert jobs.train_request(modules=list(default.modules)).stages() == default.stages()


def test_start_errors_are_reported_at_once(tmp_path, settings):
    with pytest.raises(RuntimeError, match="no armature"):
        bpy.ops.hierneat.train(folder=str(tmp_path))
    _humanoid(modules=())
    with pytest.raises(RuntimeError, match="no module to evolve"):
        bpy.ops.hierneat.train(folder=str(tmp_path))
    bpy.context.scene.hierneat.training.train_posing = True
    with pytest.raises(RuntimeError, match="does not exist"):
        bpy.ops.hierneat.train(interpreter=str(tmp_path / "nope"), folder=str(tmp_path))
    assert training.active_job() is None or training.active_job().status.finished


def test_default_interpreter_is_blenders_python_or_one_like_it(tmp_path):
    assert training.default_interpreter() == sys.executable or \
        os.path.samefile(training.default_interpreter(), sys.executable)
    # a Blender on the system Python reports a python3.x on PATH: the one under sys.prefix wins
    prefix = tmp_path / "usr"
    (prefix / "bin").mkdir(parents=True)
    own = prefix / "bin" / f"python{sys.version_info.major}.{sys.version_info.minor}"
    own.write_text("#!/bin/sh\n")
    own.chmod(0o755)
    assert jobs.default_interpreter("/elsewhere/shims/python3.11", str(prefix)) == str(own)
    # never the Blender binary itself
    blender = prefix / "bin" / "blender"
    blender.write_text("")
    blender.chmod(0o755)
    assert jobs.default_interpreter(str(blender), str(prefix), str(blender)) == str(own)


def test_worker_import_path_has_the_package_parent_and_the_wheels():
    paths = jobs.import_paths()
    assert paths[0] == ROOT
    import mujoco
    import neat

    for mod in (mujoco, neat):
        assert os.path.dirname(os.path.dirname(mod.__file__)) in paths
    assert jobs.WORKER_MODULE == "blender_hierneat.sim"


def test_loading_another_file_stops_the_job(tmp_path, settings):
    _humanoid(modules=("posing",), generations=200)
    assert bpy.ops.hierneat.train(settings_path=settings, workers=1, folder=str(tmp_path)) == {"FINISHED"}
    job = training.active_job()
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)        # load_pre
    assert training.active_job() is None
    deadline = time.monotonic() + 60
    while not jobs.poll_job(job).finished and time.monotonic() < deadline:
        time.sleep(0.2)
    assert job.status.state in (jobs.CANCELLED,), job.status.message
    assert process_gone(job.pid)


PARENT = textwrap.dedent("""
    import os, signal, sys, time
    sys.path.insert(0, {root!r})
    import bpy, blender_hierneat
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    blender_hierneat.register()
    from blender_hierneat.ops import training
    bpy.ops.hierneat.add_humanoid()
    tr = bpy.context.scene.hierneat.training
    tr.train_standing = tr.train_reaching = False
    tr.population, tr.generations = 12, 200
    bpy.ops.hierneat.train(settings_path={settings!r}, workers=1, folder={folder!r})
    job = training.active_job()
    print("WORKER", job.pid, job.folder, flush=True)
    while job.status.generation < 1:
        training.check_active_job()
        time.sleep(0.1)
    if {how!r} == "kill":
        os.kill(os.getpid(), signal.SIGKILL)      # Blender crashes or is killed: no handler runs
    sys.exit(0)                                   # Blender quits: atexit
""")


@pytest.mark.parametrize("how", ["kill", "exit"])
def test_no_worker_outlives_blender(tmp_path, settings, how):
    script = tmp_path / "parent.py"
    script.write_text(PARENT.format(root=ROOT, settings=settings, folder=str(tmp_path), how=how))
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    run = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=180, env=env)
    line = next((x for x in run.stdout.splitlines() if x.startswith("WORKER ")), None)
    assert line, run.stdout[-2000:] + run.stderr[-2000:]
    _, pid, folder = line.split(" ", 2)
    pid = int(pid)
    if how == "kill":
        assert run.returncode == -signal.SIGKILL
        killed = time.monotonic()                    # the worker sees its stdin close and stops itself,
        while not process_gone(pid) and time.monotonic() - killed < 30:     # checkpoint and controller first
            time.sleep(0.05)
        # gone on its own (stdin closed), through the cancel path: its checkpoint and a 'cancelled' event
        # (below), not the 30 s grace's os._exit
        assert process_gone(pid), "the worker outlived Blender by 30 s"
        assert os.path.isfile(os.path.join(folder, "ck", "checkpoint.json"))
    else:
        # bpy 4.2 as a module may crash in its own teardown, after the atexit handlers have run
        ok = (0,) if bpy.app.version >= (4, 4, 0) else (0, -signal.SIGSEGV)
        assert run.returncode in ok, run.stderr[-2000:]
    assert process_gone(pid)                         # after exit: atexit waited for it
    events, _ = read_events(os.path.join(folder, "events.jsonl"))
    assert events[-1]["type"] == "cancelled" and events[-1]["controller"]
    assert Controller.load(events[-1]["controller"]).module_names() == ["posing"]


def test_an_unsaved_files_job_moves_next_to_the_blend_when_saved(tmp_path, settings):
    """Trained in an unsaved file (a temporary job folder): saving moves the folder to //hierneat_jobs/
    and the playback controller becomes a path relative to the .blend."""
    _humanoid(modules=("posing",), generations=1)
    assert not bpy.data.filepath
    assert bpy.ops.hierneat.train(settings_path=settings, workers=1) == {"FINISHED"}
    job = training.active_job()
    temp_folder = job.folder
    assert os.path.basename(os.path.dirname(temp_folder)).startswith("hierneat_jobs_")
    job, _ = _poll_until_finished(timeout=120)
    assert job.status.state == jobs.DONE
    blend = tmp_path / "shot.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    moved = tmp_path / "hierneat_jobs" / os.path.basename(temp_folder)
    assert (moved / "controller.json").is_file() and not os.path.exists(temp_folder)
    pb = bpy.context.scene.hierneat.playback
    assert pb.controller_path == f"//hierneat_jobs/{moved.name}/controller.json"
    assert os.path.samefile(bpy.path.abspath(pb.controller_path), moved / "controller.json")
    assert bpy.context.window_manager.hierneat_job.folder == str(moved)


def test_live_preview_keys_a_ghost_with_the_best_genome_of_each_generation(tmp_path, settings):
    """With Live Preview on, each finished generation's checkpoint is played by the job's one preview
    worker (a process kept for the job, not one per generation) and a ghost copy of the armature is
    keyed with its 3 s episode (what the training timer does in a window); the worker ends with the job."""
    from blender_hierneat.ops import preview

    arm = _humanoid(modules=("posing",), generations=3)
    scene = bpy.context.scene
    scene.hierneat.training.preview = True
    started = preview.started_workers
    assert bpy.ops.hierneat.train(settings_path=settings, workers=1, folder=str(tmp_path)) == {"FINISHED"}
    deadline = time.monotonic() + 180
    pids = set()
    while time.monotonic() < deadline and not (training.active_job().status.finished and preview._worker is None
                                               and preview.shown()):
        training._tick()
        if preview._worker is not None:
            pids.add(preview._worker.job.pid)
        time.sleep(0.2)
    assert preview.started_workers - started == 1 and len(pids) == 1
    assert preview.shown()["request"] >= 2                      # the same worker answered again
    pid = pids.pop()
    gone = time.monotonic() + 30
    while not process_gone(pid) and time.monotonic() < gone:
        time.sleep(0.1)
    assert process_gone(pid)
    ghost = bpy.data.objects.get(preview.ghost_name(arm.name))
    assert ghost is not None and ghost.type == "ARMATURE" and ghost.animation_data.action is not None
    assert ghost.data is not arm.data and ghost.show_in_front
    assert preview.shown()["module"] == "posing" and preview.shown()["generations"] >= 1
    fps = scene.render.fps / scene.render.fps_base
    assert preview.shown()["frames"] == int(preview.PREVIEW_SECONDS * fps)
    assert arm.animation_data is None or arm.animation_data.action is None      # the character itself untouched
