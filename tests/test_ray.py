"""The Ray backend against a private Ray cluster on 127.0.0.1: bitwise the local backend,
a killed worker mid-generation changes nothing, Ray never imported by the rest of the package."""

import copy
import glob
import json
import os
import signal
import subprocess
import sys
import time

import pytest

from blender_hierneat.sim.rig.spec import RigSpec
from blender_hierneat.sim.training.trainer import Trainer, local_fitness
from conftest import DEFAULT_RIG, ROOT
from test_train import tiny

PKG = os.path.join(ROOT, "blender_hierneat")


def _no_ray_in(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)


# ------------------------------------------------------------ no Ray needed
def test_nothing_but_ray_backend_imports_ray():
    mods = sorted(os.path.relpath(p, PKG)[:-3].replace(os.sep, ".")
                  for p in glob.glob(os.path.join(PKG, "sim", "**", "*.py"), recursive=True))
    mods = [m.removesuffix(".__init__") for m in mods if not m.endswith("__main__")]
    assert "sim.training.ray_backend" in mods and len(mods) > 25
    code = ("import sys, importlib\nimport blender_hierneat\n"
            + "".join(f"importlib.import_module('blender_hierneat.{m}')\n" for m in mods)
            + "bad = sorted(m for m in sys.modules if m == 'ray' or m.startswith('ray.'))\n"
              "assert not bad, bad\nprint('ok')\n")
    r = _no_ray_in(code)
    assert r.returncode == 0 and "ok" in r.stdout, r.stderr
    # the Blender side (ops) must not even mention the backend
    for path in glob.glob(os.path.join(PKG, "**", "*.py"), recursive=True):
        if os.path.basename(path) == "ray_backend.py":
            continue
        text = open(path, encoding="utf-8").read()
        assert "import ray" not in text and "from ray" not in text, path
        if os.sep + "ops" + os.sep in path:
            assert "ray_backend" not in text, path


def test_missing_ray_is_a_clear_error():
    code = ("import sys\nsys.modules['ray'] = None\n"
            "from blender_hierneat.sim.rig.spec import RigSpec\nfrom blender_hierneat.sim.physics.mjcf import SimSettings\n"
            "from blender_hierneat.sim.physics.layout import make_layout\n"
            "from blender_hierneat.sim.training.ray_backend import RayEvaluator, RayBackendError\n"
            f"spec = RigSpec.load({DEFAULT_RIG!r})\n"
            "try:\n    RayEvaluator(spec, SimSettings(), make_layout(spec.dof_names))\n"
            "except RayBackendError as e:\n    print(e)\n")
    r = _no_ray_in(code)
    assert r.returncode == 0, r.stderr
    assert 'pip install "blender_hierneat[cluster]"' in r.stdout


# ------------------------------------------------------------ against a cluster
ray = pytest.importorskip("ray", reason="ray is not installed (pip install 'blender_hierneat[cluster]'); "
                                        "CI installs it")

from blender_hierneat.sim.training.ray_backend import RayBackendError, RayEvaluator  # noqa: E402


@pytest.fixture(scope="module")
def spec():
    return RigSpec.load(DEFAULT_RIG)


@pytest.fixture(scope="module")
def local_run(spec):
    """A tiny local run, recording every evaluation call it made (inputs and fitness)."""
    calls = []

    class Recorder:
        def evaluate(self, frozen, genomes, task, seeds):
            f = local_fitness(t.runner, frozen, genomes, task, seeds)
            calls.append((list(frozen), copy.deepcopy(genomes), task, list(seeds), f))
            return f

    t = Trainer(spec, tiny(), workers=1, evaluator=Recorder())
    return t.run().to_json(), calls


@pytest.fixture(scope="module")
def ev(spec):
    """A private 2-CPU cluster on 127.0.0.1, two single-threaded actors."""
    if ray.is_initialized():
        pytest.skip("a Ray connection is already open in this process")
    t = Trainer(spec, tiny(), workers=1)
    e = RayEvaluator(spec, t.sim, t.layout, num_cpus=2)
    yield e
    e.close()
    assert not ray.is_initialized()


def test_cluster_is_on_loopback(ev):
    assert [n["NodeManagerAddress"] for n in ray.nodes() if n["Alive"]] == ["127.0.0.1"]
    assert ev.num_workers == 2 and all(ev.worker_pids())


def test_private_cluster_has_usage_stats_off(ev):
    """The cluster the trainer starts reports nothing: its own processes run with usage stats off,
    and the cluster metadata holds only what Ray keeps for version checks."""
    from ray._common.usage import usage_lib

    node = ray._private.worker._global_node
    pids = [p.process.pid for procs in node.all_processes.values() for p in procs]
    assert pids
    for pid in pids:
        with open(f"/proc/{pid}/environ", "rb") as fh:
            env = dict(x.split(b"=", 1) for x in fh.read().split(b"\0") if b"=" in x)
        assert env.get(b"RAY_USAGE_STATS_ENABLED") == b"0", pid
    meta = usage_lib.get_cluster_metadata(ray._private.worker.global_worker.gcs_client)
    assert meta and not {"git_commit", "os", "session_start_timestamp_ms"} & set(meta), meta


def test_chunks_spread_over_all_actors(local_run, ev):
    _, calls = local_run
    frozen, genomes, task, seeds, want = calls[0]
    assert ev.evaluate(frozen, genomes, task, seeds).tobytes() == want.tobytes()
    assert ev.last_stats["chunks"] == 2 and len(ev.last_stats["pids"]) == 2


def test_same_controller_bytes_from_local_and_ray(spec, local_run, ev):
    local_json, _ = local_run
    t = Trainer(spec, tiny(), workers=1, evaluator=ev)
    assert t.run().to_json() == local_json


@pytest.mark.parametrize("chunk,wire", [(1, "network"), (5, "network"), (11, "genome")])
def test_evaluate_is_local_fitness_bitwise_in_any_chunking_and_wire_form(local_run, ev, chunk, wire):
    _, calls = local_run
    ev.chunk_size, ev.wire = chunk, wire
    try:
        for frozen, genomes, task, seeds, want in calls:
            got = ev.evaluate(frozen, genomes, task, seeds)
            assert got.tobytes() == want.tobytes()
            spans = ev._chunks(genomes)
            assert ev.last_stats["chunks"] == len(spans)
            assert len(genomes) < 2 or all(b - a >= 2 for a, b in spans)
    finally:
        ev.chunk_size, ev.wire = None, "network"
    # frozen modules went to each actor once, then were cached
    assert ev.last_stats["module_bytes_out"] == 0


def test_killed_worker_mid_generation_changes_nothing(spec, local_run, ev):
    local_json, _ = local_run
    killed = []

    def kill_one(e):        # called right after the generation's chunks were submitted
        if e.calls == start + 3 and not killed:
            pid = e.worker_pids()[0]
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)

    start, retries = ev.calls, ev.retries
    ev.after_submit = kill_one
    try:
        t = Trainer(spec, tiny(), workers=1, evaluator=ev)
        assert t.run().to_json() == local_json
    finally:
        ev.after_submit = None
    assert killed and ev.retries > retries
    ev.wait_ready()
    assert killed[0] not in ev.worker_pids() and all(ev.worker_pids())


def test_chunk_that_keeps_killing_workers_is_an_error_then_recovers(local_run, ev):
    _, calls = local_run
    frozen, genomes, task, seeds, want = calls[0]
    ev.after_submit = lambda e: os.kill(e.worker_pids()[0], signal.SIGKILL)
    ev.max_attempts = 1
    try:
        with pytest.raises(RayBackendError, match="took down 1 workers"):
            ev.evaluate(frozen, genomes, task, seeds)
    finally:
        ev.after_submit = None
        ev.max_attempts = 3
    assert ev.evaluate(frozen, genomes, task, seeds).tobytes() == want.tobytes()


def test_a_mismatched_worker_is_refused(ev):
    slot = ev._slots[0]
    info = copy.deepcopy(slot.info)
    info["versions"]["mujoco"] = "0.0.1"
    with pytest.raises(RayBackendError, match="mujoco 0.0.1"):
        ev._check_info(slot, info)
    info = copy.deepcopy(slot.info)
    info["mjcf_sha256"] = "0" * 64
    with pytest.raises(RayBackendError, match="different MJCF"):
        ev._check_info(slot, info)


def _raylets() -> set:
    out = subprocess.run(["ps", "-eo", "pid,comm"], capture_output=True, text=True).stdout.split("\n")[1:]
    return {int(line.split()[0]) for line in out if line.strip().endswith("raylet")}


def test_cli_ray_backend_writes_the_same_controller_and_stops_its_cluster(tmp_path, ev):
    from blender_hierneat.sim.physics.tasks import default_task

    posing = {**default_task("posing").to_dict(), "seconds": 1.0}
    (tmp_path / "s.json").write_text(json.dumps({"final_candidates": 2, "final_episodes": 2,
                                                 "tasks": {"posing": posing}}))
    common = [sys.executable, "-m", "blender_hierneat.sim", "train", "--modules", "posing", "--population", "12",
              "--generations", "2", "--settings", str(tmp_path / "s.json"), "--quiet"]
    before = _raylets()
    outs = {}
    for backend in ("local", "ray"):
        out = tmp_path / f"{backend}.json"
        r = subprocess.run(common + ["--out", str(out), "--backend", backend, "--workers", "2"], cwd=ROOT,
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr[-2000:]
        outs[backend] = out.read_bytes()
    assert outs["local"] == outs["ray"]
    assert "ray backend: 2 workers" in r.stderr
    for _ in range(50):                  # the CLI shut down the cluster it started
        if _raylets() == before:
            break
        time.sleep(0.2)
    assert _raylets() == before
