"""Training jobs: the worker subprocess, its event log, and polling. No bpy in this module.

A job is a folder (rig.json, events.jsonl, ck/, controller.json, worker.log)
and one worker process, ``<interpreter> -m blender_hierneat.sim train ...``
(the training CLI in :mod:`..cli`), started with its stdin a pipe that we
hold open and never write: when Blender dies the pipe closes and the worker
(``--watch-stdin``) checkpoints, writes its best controller and exits.

:func:`poll_job` is the one way to follow a job: it reads the new event lines
(:func:`.events.read_events`), checks the process and returns a
:class:`JobStatus`. The panel's timer calls it; so do headless code and tests
(timers never fire in background mode). Nothing here waits for the worker,
except :func:`terminate_all` at exit.
"""

from __future__ import annotations

import atexit
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from typing import Optional, Sequence

from ..util.jsonio import is_int
from .events import read_events
from .interpreter import check_interpreter, default_interpreter, interpreter_version  # noqa: F401 - API

PACKAGE_DIR = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
# The package's import name for the worker: the folder name (an extension is imported by
# Blender as bl_ext.<repo>.blender_hierneat, but its folder is plain blender_hierneat).
WORKER_MODULE = os.path.basename(PACKAGE_DIR) + ".sim"
POLL_SECONDS = 0.5
CANCEL_GRACE_SECONDS = 40.0     # the worker checkpoints within one evaluation batch; then it is killed
PLAY_CANCEL_GRACE_SECONDS = 5.0  # a bake or preview worker has nothing to save
_WINDOWS = sys.platform == "win32"

RUNNING, DONE, CANCELLED, FAILED = "RUNNING", "DONE", "CANCELLED", "FAILED"
JOB_FORMAT = "hierneat-job/1"


@dataclass
class TrainRequest:
    """What to train, as the CLI, the panel and headless.py ask for it (build it with
    :func:`train_request`). ``None`` / ``0``: not given, so the settings file's value (or the
    default) holds; given values win over the settings file."""

    modules: Optional[list] = None
    baseline: Optional[bool] = None
    population: Optional[int] = None
    generations: int = 0            # per module; 0: the settings' per-module budgets
    seed: Optional[int] = None
    workers: int = 0                # simulation threads; 0: all cores (not a setting: no effect on the result)
    settings_path: str = ""         # optional JSON of TrainSettings overrides (--settings)

    def train_settings(self):
        """The TrainSettings of this request: defaults <- the settings file <- the given options,
        through the one merge (:func:`.settings.merge_settings`). Raises SettingsError."""
        from ..physics.tasks import TASKS
        from .settings import load_settings_file, merge_settings

        settings = None
        if self.settings_path:
            settings = merge_settings(load_settings_file(self.settings_path), source=self.settings_path)
        options: dict = {}
        for name in ("modules", "baseline", "population", "seed"):
            if getattr(self, name) is not None:
                options[name] = getattr(self, name)
        if self.generations:
            modules = self.modules or (settings.modules if settings else None) or merge_settings({}).modules
            options["generations"] = {m: self.generations for m in modules if m in TASKS}
        return merge_settings(options, settings, source="") if options or settings is None else settings

    def stages(self) -> list[tuple[str, int]]:
        """(module or ``baseline_<module>``, generations) in training order, as the trainer runs them."""
        return self.train_settings().stages()

    def to_dict(self) -> dict:
        from ..util.jsonio import plain

        return plain(self)

    @classmethod
    def from_dict(cls, d) -> "TrainRequest":
        """A request as :meth:`to_dict` wrote it (job.json), checked by :func:`train_request`."""
        if not isinstance(d, dict):
            raise ValueError("a train request must be an object")
        extra = sorted(set(d) - set(cls.__dataclass_fields__))
        if extra:
            raise ValueError(f"unknown train request field(s): {', '.join(extra)}")
        return train_request(**d)


def train_request(*, modules=None, baseline=None, population=None, generations=0, seed=None, workers=0,
                  settings_path="") -> TrainRequest:
    """The one TrainRequest builder (CLI, panel, headless.py, job.json): ``modules`` a list or a
    comma-separated string; checks every option and resolves the settings once, so a bad
    option or settings file is a ValueError (one line naming it) before anything starts."""
    if isinstance(modules, str):
        modules = [m.strip() for m in modules.split(",") if m.strip()]
        if not modules:
            raise ValueError("modules: none given (use posing, standing, reaching)")
    if modules is not None:
        if not isinstance(modules, (list, tuple)) or not all(isinstance(m, str) for m in modules):
            raise ValueError(f"modules must be a list of names, got {modules!r}")
        modules = list(modules)
    for name, v in (("generations", generations), ("workers", workers)):
        if not is_int(v) or v < 0:
            raise ValueError(f"{name} must be a whole number >= 0, got {v!r}")
    if not isinstance(settings_path, str):
        raise ValueError(f"settings_path must be a file name, got {settings_path!r}")
    request = TrainRequest(modules=modules, baseline=baseline, population=population, generations=generations,
                           seed=seed, workers=workers, settings_path=settings_path)
    request.train_settings()
    return request


@dataclass(kw_only=True)
class WorkerStatus:
    """A worker's state (RUNNING, DONE, CANCELLED, FAILED), ``progress`` 0..1, the message to show
    and, once it exited, its exit code."""

    state: str = RUNNING
    progress: float = 0.0
    message: str = ""
    exit_code: Optional[int] = None

    @property
    def finished(self) -> bool:
        return self.state != RUNNING


@dataclass(kw_only=True)
class JobStatus(WorkerStatus):
    """What the panel shows of a training job. Times in seconds; ``progress`` over all modules'
    generations."""

    module: str = ""
    module_index: int = 0
    modules: list = field(default_factory=list)
    generation: int = 0             # generations finished in the current module
    generations: int = 0            # that module's budget
    best: Optional[float] = None
    fitness_max: Optional[float] = None
    elapsed: float = 0.0
    remaining: Optional[float] = None
    controller: Optional[str] = None   # the controller file, once written (done or cancelled)
    events: list = field(default_factory=list)   # the events read by the last poll


@dataclass(kw_only=True)
class Worker:
    """A worker process started on a folder: where it writes its events and log, how far they
    were read (``offset``), when it was asked to stop, and its status. :class:`Job` (training)
    and :class:`PlayJob` (bake, preview) are the two kinds."""

    folder: str
    process: subprocess.Popen
    command: list
    events_path: str
    log_path: str
    started: float = field(default_factory=time.monotonic)
    offset: int = 0
    cancel_time: Optional[float] = None
    status: WorkerStatus = field(default_factory=WorkerStatus)
    cancel_grace: float = CANCEL_GRACE_SECONDS    # killed this long after cancel_job if still there

    @property
    def pid(self) -> int:
        return self.process.pid

    def read_new_events(self) -> tuple[Optional[int], list]:
        """(exit code or None, the events written since the last read). The exit code is taken
        first, so every event written before the exit is among them."""
        rc = self.process.poll()
        events: list = []
        if os.path.exists(self.events_path):
            events, self.offset = read_events(self.events_path, self.offset)
        return rc, events

    def kill_if_late(self) -> None:
        """Kill a worker that did not stop within ``cancel_grace`` s of :func:`cancel_job`."""
        if self.cancel_time is not None and time.monotonic() - self.cancel_time > self.cancel_grace:
            self.process.kill()

    def exited(self, rc: int) -> None:
        self.status.exit_code = rc
        _close_stdin(self)

    def exit_message(self, what: str, rc: int) -> str:
        """The message of a worker that failed without saying why: its exit code and its log's
        one-line error (or last lines)."""
        tail = _log_tail(self.log_path)
        return f"the {what} exited with code {rc}" + (f": {tail}" if tail else "")


@dataclass(kw_only=True)
class Job(Worker):
    """A training worker and its folder. Create with :func:`start_job`."""

    rig_path: str
    controller_path: str
    checkpoint_dir: str
    stages: list                    # [(stage name, generations)]
    status: JobStatus = field(default_factory=JobStatus)
    stage_seconds: dict = field(default_factory=dict)   # stage -> [seconds per generation]
    folder_gone: bool = False       # the job folder was deleted while the worker ran


_JOBS: list[Worker] = []


def running_jobs() -> list[Worker]:
    return [j for j in _JOBS if j.process.poll() is None]


# ------------------------------------------------------------------ the worker
def import_paths() -> list[str]:
    """Folders the worker needs on PYTHONPATH: the one holding this package, then those of
    mujoco, neat and numpy as imported here (an extension's wheels live in Blender's
    ``extensions/.local/lib/python3.x/site-packages``)."""
    paths = [os.path.dirname(PACKAGE_DIR)]
    for name in ("mujoco", "neat", "numpy"):
        try:
            mod = __import__(name)
        except ImportError:
            continue
        folder = os.path.dirname(os.path.dirname(os.path.abspath(mod.__file__)))
        if folder not in paths:
            paths.append(folder)
    return paths


def worker_env(paths: Sequence[str], base: Optional[dict] = None) -> dict:
    env = dict(os.environ if base is None else base)
    old = [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
    env["PYTHONPATH"] = os.pathsep.join(list(paths) + [p for p in old if p not in paths])
    env["PYTHONUNBUFFERED"] = "1"
    env.pop("PYTHONHOME", None)     # Blender may set it for its own Python; the worker finds its own
    return env


def worker_command(interpreter: str, job_folder: str, request: TrainRequest) -> list[str]:
    """The training CLI's command line for a job folder."""
    cmd = [interpreter, "-m", WORKER_MODULE, "train",
           "--rig", os.path.join(job_folder, "rig.json"),
           "--out", os.path.join(job_folder, "controller.json"),
           "--workers", str(int(request.workers)),
           "--events", os.path.join(job_folder, "events.jsonl"),
           "--resume", os.path.join(job_folder, "ck"),
           "--watch-stdin", "--quiet"]
    if request.modules is not None:
        cmd += ["--modules", ",".join(request.modules)]
    if request.seed is not None:
        cmd += ["--seed", str(int(request.seed))]
    if request.population is not None:
        cmd += ["--population", str(int(request.population))]
    if request.baseline is not None:
        cmd.append("--baseline" if request.baseline else "--no-baseline")
    if request.generations:
        cmd += ["--generations", str(int(request.generations))]
    if request.settings_path:
        cmd += ["--settings", request.settings_path]
    return cmd


def new_job_folder(base: str, now: Optional[float] = None) -> str:
    """``base/<YYYYmmdd-HHMMSS>`` (``-2``, ``-3``... if taken), created."""
    stamp = time.strftime("%Y%m%d-%H%M%S", time.localtime(now))
    path, n = os.path.join(base, stamp), 1
    while True:
        try:
            os.makedirs(path)
            return path
        except FileExistsError:
            n += 1
            path = os.path.join(base, f"{stamp}-{n}")


def start_job(folder: str, request: TrainRequest, interpreter: str,
              paths: Optional[Sequence[str]] = None) -> Job:
    """Start the worker on ``folder/rig.json`` (which the caller wrote). Returns at once.

    Raises OSError (with a message naming the interpreter) when it cannot start;
    ValueError for settings the trainer would reject."""
    if not interpreter:
        raise OSError("no Python interpreter found for the training worker; set one in the add-on preferences")
    if not os.path.isfile(interpreter):
        raise OSError(f"the training interpreter {interpreter!r} does not exist; fix it in the add-on preferences")
    check_interpreter(interpreter)
    stages = request.stages()
    cmd = worker_command(interpreter, folder, request)
    log_path = os.path.join(folder, "worker.log")
    request_path = os.path.join(folder, "job.json")
    if not os.path.exists(request_path):           # what resume_job starts again
        import json

        from ..util.jsonio import atomic_write_text

        atomic_write_text(request_path, json.dumps({"format": JOB_FORMAT, "request": request.to_dict()}, indent=1),
                          durable=False)                    # Blender's main thread; made again by a new job
    proc = _spawn(cmd, folder, log_path, paths)
    job = Job(folder=folder, rig_path=os.path.join(folder, "rig.json"),
              controller_path=os.path.join(folder, "controller.json"),
              events_path=os.path.join(folder, "events.jsonl"), checkpoint_dir=os.path.join(folder, "ck"),
              log_path=log_path, command=cmd, process=proc, stages=[tuple(s) for s in stages])
    job.status.modules = [s for s, _ in job.stages]
    job.status.module = job.stages[0][0]
    job.status.generations = job.stages[0][1]
    _JOBS.append(job)
    return job


def _spawn(cmd: list, folder: str, log_path: str, paths: Optional[Sequence[str]]) -> subprocess.Popen:
    """Start a worker in ``folder``: stdin a pipe we hold open (closed when we die), output
    appended to ``log_path``, PYTHONPATH from :func:`import_paths` (or ``paths``)."""
    kw: dict = {}
    if _WINDOWS:
        kw["creationflags"] = getattr(subprocess, "CREATE_NO_WINDOW", 0)
    with open(log_path, "ab") as log:
        return subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=log, stderr=subprocess.STDOUT, cwd=folder,
                                env=worker_env(import_paths() if paths is None else paths), **kw)


def can_resume(folder: str) -> bool:
    """Whether ``folder`` is a stopped job that :func:`resume_job` can continue."""
    return bool(folder) and os.path.isfile(os.path.join(folder, "job.json")) and \
        os.path.isfile(os.path.join(folder, "ck", "checkpoint.json")) and \
        not any(j.folder == folder and j.process.poll() is None for j in _JOBS)


def resume_job(folder: str, interpreter: str, workers: Optional[int] = None,
               paths: Optional[Sequence[str]] = None) -> Job:
    """Start a stopped job's worker again on its folder: the training CLI continues from ``ck/``
    (same rig, same settings, same result as an uninterrupted run). Its status starts where the
    earlier events left it."""
    import json

    if not can_resume(folder):
        raise OSError(f"{folder} is not a stopped job with a checkpoint (job.json and ck/checkpoint.json)")
    with open(os.path.join(folder, "job.json"), encoding="utf-8") as fh:
        data = json.load(fh)
    if not isinstance(data, dict) or data.get("format") != JOB_FORMAT:
        raise ValueError(f"{folder}/job.json is not a {JOB_FORMAT} file")
    request = TrainRequest.from_dict(data.get("request"))
    if workers is not None:
        request.workers = workers
    job = start_job(folder, request, interpreter, paths)
    if os.path.exists(job.events_path):              # where the earlier run got to
        events, job.offset = read_events(job.events_path, 0)
        for ev in events:
            if ev.get("type") not in ("done", "cancelled", "error"):
                _apply_event(job, ev)
    return job


# ------------------------------------------------------------------ polling
def _total_generations(job: Job) -> int:
    return max(1, sum(g for _, g in job.stages))


def _apply_event(job: Job, ev: dict) -> None:
    st = job.status
    kind = ev.get("type")
    if kind == "start" and isinstance(ev.get("modules"), list):
        st.modules = list(ev["modules"])
    elif kind == "generation":
        stage = ev.get("module", st.module)
        if stage != st.module:
            st.best = None
        st.module = stage
        if stage in st.modules:
            st.module_index = st.modules.index(stage)
        st.generation = int(ev.get("generation", 0)) + 1
        st.generations = int(ev.get("generations") or st.generations)
        st.best = ev.get("best")
        st.fitness_max = ev.get("fitness_max")
        job.stage_seconds.setdefault(stage, []).append(float(ev.get("seconds") or 0.0))
        # keep our budget in step with the worker's (a resumed job may differ)
        job.stages = [(s, st.generations if s == stage else g) for s, g in job.stages]
    elif kind == "module_done":
        st.generation = st.generations
        if st.module_index + 1 < len(st.modules):
            st.module_index += 1
            st.module = st.modules[st.module_index]
            st.generation = 0
            st.generations = dict(job.stages).get(st.module, 0)
            st.best = None
    elif kind in ("done", "cancelled"):
        st.controller = ev.get("controller") or None
    elif kind == "error":
        st.message = str(ev.get("message") or "the training worker failed")


def _progress(job: Job) -> tuple[float, Optional[float]]:
    """Fraction of all generations done and an estimate of the seconds left."""
    st = job.status
    budgets = dict(job.stages)
    done = sum(budgets.get(s, 0) for s in st.modules[:st.module_index]) + st.generation
    total = _total_generations(job)
    frac = min(1.0, done / total)
    if st.state != RUNNING:
        return (1.0 if st.state == DONE else frac), 0.0 if st.state == DONE else None
    if done == 0:
        return frac, None
    # this module's mean seconds per generation for its rest; the mean over all so far for later modules
    all_secs = [x for v in job.stage_seconds.values() for x in v]
    here = job.stage_seconds.get(st.module) or all_secs
    per_gen_here = sum(here) / len(here) if here else 0.0
    per_gen_all = sum(all_secs) / len(all_secs) if all_secs else per_gen_here
    later = sum(budgets.get(s, 0) for s in st.modules[st.module_index + 1:])
    left = per_gen_here * max(0, st.generations - st.generation) + per_gen_all * later
    return frac, left


def _log_tail(path: str, lines: int = 6) -> str:
    try:
        with open(path, "rb") as fh:
            fh.seek(0, os.SEEK_END)
            size = fh.tell()
            fh.seek(max(0, size - 4000))
            text = fh.read().decode("utf-8", "replace")
    except OSError:
        return ""
    rows = [r.strip() for r in text.splitlines() if r.strip()]
    for r in reversed(rows):            # the CLI's own one-line error, if any
        if r.startswith("error:"):
            return r[len("error:"):].strip()
    return " | ".join(rows[-lines:])


def poll_job(job: Job) -> JobStatus:
    """Read the job's new events and check its process; returns (and keeps) its status.

    States: RUNNING, DONE (exit 0, controller written), CANCELLED (exit 130 or a
    ``cancelled`` event; ``controller`` is the best so far, or None if no
    generation had finished), FAILED (an ``error`` event or any other exit;
    ``message`` says why). Never blocks."""
    st = job.status
    if st.finished:
        st.events = []
        return st
    rc, events = job.read_new_events()
    for ev in events:
        _apply_event(job, ev)
    st.events = events
    st.elapsed = time.monotonic() - job.started
    if not os.path.isdir(job.folder) and not job.folder_gone:
        job.folder_gone = True       # deleted under the worker: stop it (it cannot write anything any more)
        cancel_job(job)
    if rc is None:
        job.kill_if_late()
    else:
        job.exited(rc)
        kinds = {e.get("type") for e in events}
        if job.folder_gone:
            st.message = f"the job folder {job.folder} was deleted while training: the worker stopped"
        if st.message or "error" in kinds:
            st.state = FAILED
        elif rc == 0 and os.path.isfile(job.controller_path):
            st.state = DONE
            st.controller = st.controller or job.controller_path
        elif rc == 130 or job.cancel_time is not None:
            st.state = CANCELLED
            if st.controller and not os.path.isfile(st.controller):
                st.controller = None
            st.message = "cancelled: kept the best controller so far" if st.controller else \
                "cancelled before a generation finished: no controller"
        else:
            st.state = FAILED
        if st.state == FAILED and not st.message:
            st.message = job.exit_message("training worker", rc)
        elif st.state == FAILED and rc not in (0, None):
            st.message = f"{st.message} (worker exit code {rc})"
        if st.state == FAILED:
            st.controller = None
    st.progress, st.remaining = _progress(job)
    return st


# ------------------------------------------------------------------ bake jobs (a controller played in a worker)
@dataclass(kw_only=True)
class PlayStatus(WorkerStatus):
    summary: dict = field(default_factory=dict)     # the worker's "done" event


@dataclass(kw_only=True)
class PlayJob(Worker):
    """A bake's (or live preview's) worker: it writes ``trajectory.json`` and events (progress, done)
    into ``folder``."""

    trajectory_path: str
    status: PlayStatus = field(default_factory=PlayStatus)
    cancel_grace: float = PLAY_CANCEL_GRACE_SECONDS


def play_command(interpreter: str, folder: str, controller: str, request) -> list[str]:
    """``python -m blender_hierneat.sim play`` for a :class:`..control.playback.PlaybackRequest`
    (its ``target_world`` written to ``folder/target.json``)."""
    if request.push_settings is not None:
        raise ValueError("a bake in the worker takes the standing task's pushes; custom push settings "
                         "play in Blender's process only")
    cmd = [interpreter, "-m", WORKER_MODULE, "play", "--controller", controller,
           "--seconds", repr(float(request.seconds)), "--fps", repr(float(request.fps)),
           "--seed", str(int(request.seed)), "--out", os.path.join(folder, "trajectory.json"),
           "--events", os.path.join(folder, "events.jsonl"), "--watch-stdin"]
    if request.modules is not None:
        cmd += ["--modules", ",".join(request.modules)] if request.modules else ["--pd-only"]
    if request.pushes:
        cmd.append("--pushes")
    for p in request.scene_pushes:
        cmd += ["--push", ",".join(repr(float(v)) for v in (p.time, *p.force, p.duration))]
    if request.reach:
        cmd.append("--reach")
    if request.reach and request.target_world is not None:
        import json

        from ..util.jsonio import atomic_write_text

        path = os.path.join(folder, "target.json")
        atomic_write_text(path, json.dumps({"format": "hierneat-target/1",
                                            "target_world": [list(map(float, p)) for p in request.target_world]}))
        cmd += ["--target-file", path]
    return cmd


def start_play_job(folder: str, controller: str, request, interpreter: str,
                   paths: Optional[Sequence[str]] = None) -> PlayJob:
    """Start a bake's worker: ``controller`` (a file) played as ``request`` (a
    :class:`..control.playback.PlaybackRequest`) in ``folder`` (created). Returns at once; follow
    it with :func:`poll_play_job`."""
    if not interpreter:
        raise OSError("no Python interpreter found for the bake worker; set one in the add-on preferences")
    check_interpreter(interpreter)
    os.makedirs(folder, exist_ok=True)
    return _start_play_worker(folder, play_command(interpreter, folder, controller, request), paths)


def _start_play_worker(folder: str, cmd: list, paths: Optional[Sequence[str]]) -> PlayJob:
    log_path = os.path.join(folder, "worker.log")
    proc = _spawn(cmd, folder, log_path, paths)
    job = PlayJob(folder=folder, process=proc, events_path=os.path.join(folder, "events.jsonl"),
                  trajectory_path=os.path.join(folder, "trajectory.json"), log_path=log_path, command=cmd)
    _JOBS.append(job)
    return job


def poll_play_job(job: PlayJob) -> PlayStatus:
    """Read the bake worker's new events and check its process. DONE: the trajectory is written
    (``summary`` has the worker's report); CANCELLED; FAILED with the worker's message. Never blocks."""
    st = job.status
    if st.finished:
        return st
    rc, events = job.read_new_events()
    for ev in events:
        if ev.get("type") == "progress" and ev.get("steps"):
            st.progress = min(1.0, float(ev.get("step", 0)) / float(ev["steps"]))
        elif ev.get("type") == "done":
            st.summary = {k: v for k, v in ev.items() if k not in ("type", "time")}
        elif ev.get("type") == "error":
            st.message = str(ev.get("message") or "the bake worker failed")
    if rc is None:
        job.kill_if_late()
        return st
    job.exited(rc)
    if job.cancel_time is not None and not st.summary:
        st.state, st.message = CANCELLED, "bake cancelled"
    elif rc == 0 and st.summary and os.path.isfile(job.trajectory_path):
        st.state, st.progress = DONE, 1.0
    else:
        st.state = FAILED
        if not st.message:
            st.message = job.exit_message("bake worker", rc)
    return st


# ------------------------------------------------------------------ stopping
def _close_stdin(job: Worker) -> None:
    try:
        if job.process.stdin is not None and not job.process.stdin.closed:
            job.process.stdin.close()
    except OSError:
        pass


def cancel_job(job: Worker) -> None:
    """Ask the worker to stop: a training worker checkpoints, writes the best controller so far
    and exits (130); a bake worker exits without a trajectory.

    POSIX: SIGTERM. Windows (no SIGTERM handler there): closing its stdin, which
    the worker watches. Either way the next poll kills it if it has not gone
    ``job.cancel_grace`` s later. Does not wait."""
    if job.process.poll() is not None:
        return
    if job.cancel_time is None:
        job.cancel_time = time.monotonic()
    if _WINDOWS:
        _close_stdin(job)
    else:
        try:
            job.process.send_signal(signal.SIGTERM)
        except OSError:
            pass


def terminate_all(timeout: float = 10.0) -> None:
    """Stop every running job (cancel, then kill what is still there after ``timeout`` s) and reap them.

    Called at interpreter exit (atexit) and by headless.py before it leaves. Loading another
    file or disabling the add-on only cancels the jobs (ops/training.py, without waiting, so
    the UI never hangs); this reaps them at exit."""
    running = running_jobs()
    for job in running:
        cancel_job(job)
    deadline = time.monotonic() + timeout
    for job in running:
        try:
            job.process.wait(max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            job.process.kill()
            job.process.wait()
        _close_stdin(job)


def forget_finished() -> None:
    """Drop finished jobs from the registry (their folders stay)."""
    _JOBS[:] = [j for j in _JOBS if j.process.poll() is None or not j.status.finished]


atexit.register(terminate_all)
