"""A real two-node Ray cluster built the way the README says, then trained on and broken.

The head runs in the root network namespace; the worker node in a network namespace of its own
(``ip netns`` + a veth pair: its own address, as a second machine would be), with its own HOME
and temporary folder, joining with the token generated on the head (``RAY_AUTH_TOKEN``).
``train --backend ray --address HEAD:PORT`` must give the bytes of a local run; killing the whole
worker node mid-generation (every process in its namespace, SIGKILL) must not lose the generation.
Everything is cleaned up by process id (the head's session, the namespace's processes) and the
namespace is deleted. Needs root (``ip netns``) and ray; skips, saying so, only where those are missing.
"""

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time

import pytest

from blender_hierneat.sim.training.events import read_events
from conftest import ROOT

pytest.importorskip("ray", reason='ray is not installed (pip install -e ".[cluster]")')

RAY = os.path.join(os.path.dirname(sys.executable), "ray")
SETTINGS = {"final_candidates": 1, "final_episodes": 1, "stop_at_targets": False,
            "tasks": {"posing": {"seconds": 2.0}}}
TRAIN = ["-m", "blender_hierneat.sim", "train", "--modules", "posing", "--population", "8", "--generations", "4",
         "--seed", "5", "--workers", "2", "--quiet"]


def _run(*cmd, **kw):
    return subprocess.run(list(cmd), capture_output=True, text=True, **kw)


def _netns_available(name: str) -> str:
    """'' if a network namespace can be made here, else why not."""
    if shutil.which("ip") is None:
        return "no ip command (iproute2)"
    if os.geteuid() != 0:
        return "ip netns needs root"
    r = _run("ip", "netns", "add", name)
    if r.returncode != 0:
        return f"ip netns add failed: {r.stderr.strip()}"
    return ""


def _wait_for(path, text, timeout, proc=None):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if os.path.exists(path) and text in open(path, errors="replace").read():
            return
        if proc is not None and proc.poll() is not None:
            break
        time.sleep(0.2)
    raise AssertionError(f"{text!r} not in {path} after {timeout} s:\n" +
                         (open(path, errors="replace").read()[-3000:] if os.path.exists(path) else "(no log)"))


def _session_pids(sid: int) -> list:
    out = _run("ps", "-eo", "pid=,sid=").stdout.split("\n")
    return [int(p) for p, s in (line.split() for line in out if line.strip()) if int(s) == sid]


def _netns_pids(name: str) -> list:
    return [int(p) for p in _run("ip", "netns", "pids", name).stdout.split()]


def _kill(pids, sig=signal.SIGKILL):
    for p in pids:
        try:
            os.kill(p, sig)
        except ProcessLookupError:
            pass


def _free_port(host: str) -> int:
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


@pytest.fixture
def two_nodes(tmp_path):
    tag = os.getpid() % 100000
    ns, veth_head, veth_node = f"hn_node{tag}", f"hnh{tag}", f"hnn{tag}"
    why = _netns_available(ns)
    if why:
        pytest.skip(f"no network namespace for the worker node: {why}")
    subnet = f"10.{200 + tag % 50}.{tag % 250}"
    head_ip, node_ip = f"{subnet}.1", f"{subnet}.2"
    head_proc = node_proc = short = None
    try:
        for cmd in (["ip", "link", "add", veth_head, "type", "veth", "peer", "name", veth_node],
                    ["ip", "link", "set", veth_node, "netns", ns],
                    ["ip", "addr", "add", f"{head_ip}/24", "dev", veth_head],
                    ["ip", "link", "set", veth_head, "up"],
                    ["ip", "netns", "exec", ns, "ip", "addr", "add", f"{node_ip}/24", "dev", veth_node],
                    ["ip", "netns", "exec", ns, "ip", "link", "set", veth_node, "up"],
                    ["ip", "netns", "exec", ns, "ip", "link", "set", "lo", "up"]):
            r = _run(*cmd)
            assert r.returncode == 0, (cmd, r.stderr)
        short = tempfile.mkdtemp(prefix="hn", dir="/tmp")    # Ray's socket paths must stay < 108 bytes
        homes = {}
        for who in ("head", "node"):
            for sub in ("home", "tmp"):
                os.makedirs(os.path.join(short, who, sub))
            homes[who] = {"HOME": os.path.join(short, who, "home"), "TMPDIR": os.path.join(short, who, "tmp")}
        base = {k: v for k, v in os.environ.items() if not k.startswith("RAY_")}
        # README, head: generate the token, start the head
        r = _run(RAY, "get-auth-token", "--generate", env={**base, **homes["head"]}, timeout=60)
        assert r.returncode == 0, r.stderr
        with open(os.path.join(homes["head"]["HOME"], ".ray", "auth_token")) as fh:
            token = fh.read().strip()
        assert token and token in r.stdout
        port = _free_port(head_ip)
        fast_health = {"RAY_health_check_period_ms": "500", "RAY_health_check_timeout_ms": "1000",
                       "RAY_health_check_failure_threshold": "3"}    # the dead node is noticed in ~2 s, not ~30
        head_proc = subprocess.Popen(
            [RAY, "start", "--head", "--block", "--port", str(port), "--node-ip-address", head_ip, "--num-cpus", "1",
             "--include-dashboard=false", "--disable-usage-stats", "--temp-dir", os.path.join(short, "head", "ray")],
            env={**base, **homes["head"], **fast_health}, start_new_session=True, stdin=subprocess.DEVNULL,
            stdout=open(tmp_path / "head.log", "w"), stderr=subprocess.STDOUT)
        _wait_for(tmp_path / "head.log", "Ray runtime started", 90, head_proc)
        # README, each worker machine: the token in RAY_AUTH_TOKEN, join the head
        node_proc = subprocess.Popen(
            ["ip", "netns", "exec", ns, RAY, "start", "--block", "--address", f"{head_ip}:{port}",
             "--node-ip-address", node_ip, "--num-cpus", "1", "--disable-usage-stats"],
            env={**base, **homes["node"], "RAY_AUTH_TOKEN": token}, start_new_session=True,
            stdin=subprocess.DEVNULL, stdout=open(tmp_path / "node.log", "w"), stderr=subprocess.STDOUT)
        _wait_for(tmp_path / "node.log", "Ray runtime started", 90, node_proc)
        yield {"address": f"{head_ip}:{port}", "ns": ns, "env": {**base, **homes["head"]}, "tmp": tmp_path}
    finally:
        _kill(_netns_pids(ns))                               # the worker node, whatever is left of it
        if head_proc is not None:
            _kill(_session_pids(head_proc.pid), signal.SIGTERM)
            deadline = time.monotonic() + 10
            while _session_pids(head_proc.pid) and time.monotonic() < deadline:
                time.sleep(0.2)
            _kill(_session_pids(head_proc.pid))
            head_proc.wait(10)
        if node_proc is not None:
            node_proc.wait(10)
        _run("ip", "netns", "del", ns)
        _run("ip", "link", "del", veth_head)                 # normally gone with the namespace
        if short:
            shutil.rmtree(short, ignore_errors=True)


def test_two_node_cluster_same_bytes_and_a_lost_node_loses_no_generation(two_nodes, tmp_path):
    settings = tmp_path / "s.json"
    settings.write_text(json.dumps(SETTINGS))
    local = subprocess.Popen([sys.executable, *TRAIN, "--settings", str(settings), "--out", str(tmp_path / "l.json")],
                             cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    events = tmp_path / "ray_events.jsonl"
    ray_run = subprocess.Popen([sys.executable, *TRAIN, "--settings", str(settings), "--out", str(tmp_path / "r.json"),
                                "--backend", "ray", "--address", two_nodes["address"], "--chunk-size", "1",
                                "--events", str(events)],
                               cwd=ROOT, env=two_nodes["env"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                               text=True)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and ray_run.poll() is None:
            if events.exists() and any(e["type"] == "generation" for e in read_events(str(events))[0]):
                break
            time.sleep(0.05)
        node = _netns_pids(two_nodes["ns"])
        comms = {_run("ps", "-o", "comm=", "-p", str(p)).stdout.strip() for p in node}
        assert any("_Worker" in c for c in comms), comms         # an actor of ours runs on the worker node
        _kill(node)                       # the whole worker node dies, as generation 1 starts on it
        killed_during = [e["generation"] for e in read_events(str(events))[0] if e["type"] == "generation"]
        _, ray_err = ray_run.communicate(timeout=180)
        _, local_err = local.communicate(timeout=180)
    finally:
        for p in (ray_run, local):
            if p.poll() is None:
                p.kill()
                p.wait()
    assert local.returncode == 0, local_err[-2000:]
    assert ray_run.returncode == 0, ray_err[-3000:]
    assert "ray backend: 2 workers" in ray_err
    assert "re-run on another worker after a worker was lost" in ray_err, ray_err[-2000:]
    assert killed_during and killed_during[-1] < 3                # it was killed before the last generation
    gens = [e["generation"] for e in read_events(str(events))[0] if e["type"] == "generation"]
    assert gens == [0, 1, 2, 3]                                   # every generation completed, once
    assert (tmp_path / "r.json").read_bytes() == (tmp_path / "l.json").read_bytes()
