"""Evaluate a population on a Ray cluster: the same fitness values as the local backend, bit for bit.

    from blender_hierneat.sim.training.ray_backend import RayEvaluator
    ev = RayEvaluator(spec, sim, layout, address="auto")      # or None: a local cluster on 127.0.0.1
    trainer = Trainer(spec, settings, evaluator=ev)            # or trainer.evaluator = ev
    ...
    ev.close()

Design (DESIGN.md section 7):

* One **actor per worker** (``num_workers``, default one per CPU of the cluster),
  each holding the MuJoCo model compiled once from the RigSpec JSON and the
  SimSettings, and an :class:`..physics.episodes.EpisodeRunner` on ``nthread`` threads
  (default 1: one single-threaded actor per CPU; MuJoCo's batch is bitwise the
  same at any thread count). The actor evaluates with :func:`.trainer.local_fitness`
  on an EpisodeRunner built exactly as the driver's Trainer builds its own, so there
  is one evaluation code path (and one network builder, ``control.controller.build_network``).
* **Genomes travel in chunks** as compact JSON text, never pickled. By default
  (``wire="network"``) a genome is sent as what its network reads: its key,
  hidden nodes ``[key, bias, response, activation, aggregation]`` and its enabled
  connections as columns of inputs, outputs and weights (floats round-trip exactly
  through JSON; ``compile_networks`` validates them on arrival). ``wire="genome"`` sends full
  ``genome_to_dict`` dicts, validated by ``genome_from_dict``: about 6x the bytes,
  5x the encoding time on the driver (serial work) and 6x the decoding time on
  the workers (measured: docs/scaling.md). A genome's fitness does not depend on
  its batch-mates (bitwise; see ``_chunks``), so
  chunks may go to any worker in any order.
* **Frozen modules** are sent to each actor once, cached there by the SHA-256 of
  their JSON; tasks travel as ``TaskSettings`` dicts.
* **Lost workers**: a chunk whose actor dies (process killed, node lost) is put
  back in the queue and re-run by another actor; the dead actor is replaced.
  A chunk lost with ``max_attempts`` actors is an error (it would crash every
  worker). No generation is lost.
* Ray is imported only when a RayEvaluator is made: importing this module, or
  anything else in ``blender_hierneat``, never imports Ray (Blender's UI process
  must not load it).

Workers must run the same blender_hierneat, MuJoCo, numpy and neat-python as the
driver: each actor reports its versions, a hash of the ``sim`` sources and of
the MJCF it built, and a mismatch is a clear error (the fitness would differ).
Bitwise equality also assumes the same CPU family: numpy's transcendental
functions may differ in the last bit between SIMD instruction sets.

``address=None`` starts a private single-machine cluster bound to 127.0.0.1
(``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0`` while it starts, which is what makes
Ray 2.61 use the loopback address for every server it runs), no dashboard, no
usage statistics; :meth:`close` shuts down what it started. ``"auto"`` or
``"HOST:PORT"`` joins a cluster made with ``ray start``; close() then only
disconnects. If Ray is already initialised in this process, that connection is
used and left open.
"""

from __future__ import annotations

import collections
import hashlib
import json
import math
import os
import socket
import threading
import time
from types import SimpleNamespace
from typing import Optional, Sequence

import numpy as np

INSTALL_HINT = 'Ray is not installed: pip install "blender_hierneat[cluster]" (or pip install ray)'

__all__ = ["RayEvaluator", "RayBackendError", "INSTALL_HINT"]


class RayBackendError(RuntimeError):
    """The Ray backend cannot go on (missing Ray, mismatched workers, a chunk that kills every worker)."""


def _import_ray():
    try:
        import ray
    except ImportError as exc:
        raise RayBackendError(f"{INSTALL_HINT} ({exc})") from None
    return ray


def _dumps(obj) -> bytes:
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()


def sim_source_hash() -> str:
    """SHA-256 over the sources of blender_hierneat.sim (what decides a fitness value)."""
    sim_dir = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    h = hashlib.sha256()
    for folder, dirs, files in sorted(os.walk(sim_dir)):
        dirs[:] = sorted(d for d in dirs if d != "__pycache__")
        for name in sorted(files):
            if name.endswith(".py"):
                rel = os.path.relpath(os.path.join(folder, name), sim_dir).replace(os.sep, "/")
                with open(os.path.join(folder, name), "rb") as fh:
                    h.update(rel.encode() + b"\0" + fh.read() + b"\0")
    return h.hexdigest()


def _versions() -> dict:
    import sys

    import mujoco
    import neat

    return {"python": sys.version.split()[0], "mujoco": mujoco.__version__, "numpy": np.__version__,
            "neat-python": getattr(neat, "__version__", "?"), "sim_sources": sim_source_hash()}


WIRE_FORMS = ("network", "genome")


def network_form(genome, n_outputs: int) -> list:
    """Everything ``compile_networks`` reads of a genome, as plain JSON values:
    ``[key, hidden nodes [[key, bias, response, activation, aggregation], ...],
    enabled connections as three columns [ins], [outs], [weights]]`` (columns: encoding
    is about 3x faster than a list per connection, and it is serial work on the driver)."""
    conns = [(k, c.weight) for k, c in genome.connections.items() if c.enabled]
    return [genome.key,
            [[k, n.bias, n.response, n.activation, n.aggregation] for k, n in genome.nodes.items() if k >= n_outputs],
            [k[0] for k, _ in conns], [k[1] for k, _ in conns], [w for _, w in conns]]


class _Node:
    __slots__ = ("bias", "response", "activation", "aggregation")

    def __init__(self, bias, response, activation, aggregation):
        self.bias, self.response, self.activation, self.aggregation = bias, response, activation, aggregation


class _Conn:
    __slots__ = ("weight",)
    enabled = True

    def __init__(self, weight):
        self.weight = weight


def from_network_form(v) -> SimpleNamespace:
    """A read-only genome view (key, nodes, connections) from :func:`network_form`."""
    key, nodes, ins, outs, weights = v
    if not (len(ins) == len(outs) == len(weights)):
        raise ValueError(f"genome {key}: connection columns differ in length")
    return SimpleNamespace(key=key, nodes={k: _Node(b, r, a, g) for k, b, r, a, g in nodes},
                           connections={(a, b): _Conn(w) for a, b, w in zip(ins, outs, weights)})


def module_payload(module, config) -> tuple[str, bytes]:
    """(sha256, JSON bytes) of a frozen Module: name, task dict, inputs, genome dict."""
    from ..neat.serial import genome_to_dict

    body = _dumps({"name": module.name, "task": module.task.to_dict(), "inputs": list(module.inputs),
                   "genome": genome_to_dict(module.genome, config)})
    return hashlib.sha256(body).hexdigest(), body


class _Worker:
    """The actor: the model, layout and EpisodeRunner built as the driver's Trainer builds them."""

    def __init__(self, rig_json: str, sim: dict, nthread: int):
        from ..physics.episodes import EpisodeRunner
        from ..physics.layout import make_layout
        from ..physics.mjcf import SimSettings, build_mjcf, compile_model
        from ..neat.genome import NeatSettings, make_neat_config
        from ..rig.spec import RigSpec

        spec = RigSpec.from_json(rig_json)
        settings = SimSettings.from_dict(sim)
        self.xml = build_mjcf(spec, settings)
        lay = make_layout(spec.dof_names)
        self.runner = EpisodeRunner(compile_model(spec, settings, xml=self.xml), lay, nthread=nthread)
        self.config = make_neat_config(lay.n_inputs, lay.n_outputs, NeatSettings())
        self.modules: dict = {}          # sha256 -> Module
        self.chunks = 0

    def info(self) -> dict:
        from ..control.controller import mjcf_hash

        return {"pid": os.getpid(), "host": socket.gethostname(), "versions": _versions(),
                "mjcf_sha256": mjcf_hash(self.xml), "layout": self.runner.layout.to_dict()}

    def evaluate(self, frozen: list, new_modules: dict, chunk: bytes, task: dict, seeds: list,
                 wire: str = "network") -> dict:
        from ..control.controller import Module
        from ..neat.serial import genome_from_dict
        from ..util.jsonio import strict_json_loads
        from ..physics.tasks import TaskSettings
        from .trainer import local_fitness

        t0 = time.perf_counter()
        for h, body in new_modules.items():
            if hashlib.sha256(body).hexdigest() != h:
                raise RayBackendError("a frozen module arrived damaged (hash mismatch)")
            m = strict_json_loads(body.decode(), "frozen module", RayBackendError)
            self.modules[h] = Module(name=m["name"], task=TaskSettings.from_dict(m["task"]),
                                     genome=genome_from_dict(m["genome"], self.config), inputs=m["inputs"])
        missing = [h for h in frozen if h not in self.modules]
        if missing:
            raise RayBackendError(f"worker {os.getpid()} lacks frozen module(s) {missing}")
        self.modules = {h: self.modules[h] for h in frozen}      # drop modules no longer used
        items = strict_json_loads(chunk.decode(), "genome chunk", RayBackendError)
        if wire == "network":
            genomes = [from_network_form(v) for v in items]
        else:
            genomes = [genome_from_dict(d, self.config) for d in items]
        t1 = time.perf_counter()
        fit = local_fitness(self.runner, [self.modules[h] for h in frozen], genomes,
                            TaskSettings.from_dict(task), seeds)
        self.chunks += 1
        return {"fitness": np.asarray(fit, np.float64), "pid": os.getpid(),
                "decode_s": t1 - t0, "eval_s": time.perf_counter() - t1}


class _Slot:
    """One worker position: its current actor, whether it is ready, what it has cached."""

    def __init__(self, index: int):
        self.index = index
        self.actor = None
        self.ready_ref = None
        self.ready = False
        self.known: set = set()
        self.in_flight: set = set()
        self.info: Optional[dict] = None
        self.generation = 0              # how many actors this slot has had
        self.failed_starts = 0


class _Call:
    """One ``RayEvaluator.evaluate`` call: its chunks queued, given breadth first to ready actors,
    put back in the queue when an actor is lost; the results and the call's figures (``stats``)."""

    def __init__(self, ev: "RayEvaluator", frozen: list, spans: list, payloads: list, task_d: dict,
                 seeds: list, serialize_s: float):
        self.ev, self.ray = ev, ev._ray
        self.hashes = [h for h, _ in frozen]
        self.bodies = dict(frozen)
        self.spans, self.payloads, self.task_d, self.seeds = spans, payloads, task_d, seeds
        self.queue = collections.deque(range(len(spans)))
        self.attempts = [0] * len(spans)
        self.results: list = [None] * len(spans)
        self.in_flight: dict = {}                 # ref -> (chunk, slot)
        self.stats = {"chunks": len(spans), "bytes_out": sum(len(p) for p in payloads), "module_bytes_out": 0,
                      "retries": 0, "serialize_s": serialize_s, "decode_s": 0.0, "eval_s": [],
                      "workers": ev.num_workers, "pids": set()}

    def run(self) -> np.ndarray:
        """Every chunk's fitness, in genome order."""
        from .trainer import Cancelled

        ev, ray = self.ev, self.ray
        for s in ev._slots:              # refs of an aborted earlier call are stale: forget them
            s.in_flight = set()
        hooked = False
        last_progress = time.monotonic()
        self.submit()
        while any(r is None for r in self.results):
            if ev.after_submit is not None and not hooked:
                hooked = True
                ev.after_submit(ev)
            if ev.cancel is not None and ev.cancel.is_set():
                for ref in self.in_flight:
                    ray.cancel(ref, force=False)
                raise Cancelled()
            waiting = list(self.in_flight) + [s.ready_ref for s in ev._slots if s.ready_ref is not None]
            done, _ = ray.wait(waiting, num_returns=1, timeout=1.0)
            if not done:
                if time.monotonic() - last_progress > ev.stall_timeout:
                    raise RayBackendError(f"no result and no worker ready for {ev.stall_timeout:.0f} s "
                                          f"({sum(r is None for r in self.results)} chunks left); "
                                          f"is the cluster up?")
                continue
            last_progress = time.monotonic()
            ref = done[0]
            slot = next((s for s in ev._slots if s.ready_ref == ref), None)
            if slot is not None:
                self.actor_started(slot, ref)
            else:
                self.chunk_returned(ref)
        return np.concatenate(self.results)

    def submit(self) -> None:
        """Breadth first: every ready actor gets a chunk before any gets a second one."""
        ev, stats = self.ev, self.stats
        for depth in range(1, ev.max_in_flight + 1):
            for s in ev._slots:
                if not (self.queue and s.ready and len(s.in_flight) < depth):
                    continue
                c = self.queue.popleft()
                new = {h: self.bodies[h] for h in self.hashes if h not in s.known}
                stats["module_bytes_out"] += sum(len(b) for b in new.values())
                ref = s.actor.evaluate.remote(self.hashes, new, self.payloads[c], self.task_d, self.seeds, ev.wire)
                s.known = set(self.hashes)           # actor calls run in submission order
                s.in_flight.add(ref)
                self.in_flight[ref] = (c, s)

    def actor_started(self, slot: _Slot, ref) -> None:
        """A replacement actor answered (or failed to start: start another, up to max_attempts)."""
        ev, ray = self.ev, self.ray
        slot.ready_ref = None
        try:
            info = ray.get(ref)
        except (ray.exceptions.RayActorError, ray.exceptions.ActorUnavailableError) as exc:
            slot.failed_starts += 1
            if slot.failed_starts >= ev.max_attempts:
                raise RayBackendError(f"a replacement worker failed to start {slot.failed_starts} "
                                      f"times: {str(exc).splitlines()[0][:300]}") from None
            ev._spawn(slot)
            return
        ev._check_info(slot, info)
        slot.ready = True
        slot.failed_starts = 0
        self.submit()

    def chunk_returned(self, ref) -> None:
        """A chunk's result, or its actor's loss (the chunk goes back in the queue)."""
        ray = self.ray
        c, slot = self.in_flight[ref]
        try:
            out = ray.get(ref)
        except (ray.exceptions.RayActorError, ray.exceptions.ActorUnavailableError,
                ray.exceptions.WorkerCrashedError, ray.exceptions.ObjectLostError) as exc:
            self.lost(slot, f"{type(exc).__name__}: {str(exc).splitlines()[0][:300] if str(exc) else ''}")
            self.submit()
            return
        except ray.exceptions.RayTaskError as exc:           # an exception inside our code: no retry
            a, b = self.spans[c]
            raise RayBackendError(f"worker failed evaluating genomes {a}..{b - 1}: "
                                  f"{exc.cause if hasattr(exc, 'cause') else exc}") from None
        del self.in_flight[ref]
        slot.in_flight.discard(ref)
        self.results[c] = out["fitness"]
        self.stats["pids"].add(out["pid"])
        self.stats["decode_s"] += out["decode_s"]
        self.stats["eval_s"].append(out["eval_s"])
        self.submit()

    def lost(self, slot: _Slot, why: str) -> None:
        """The slot's actor is gone: requeue its chunks, start a replacement."""
        ev = self.ev
        for ref in list(slot.in_flight):
            c, _ = self.in_flight.pop(ref)
            self.attempts[c] += 1
            if self.attempts[c] >= ev.max_attempts:
                a, b = self.spans[c]
                raise RayBackendError(f"genomes {a}..{b - 1} took down {self.attempts[c]} workers in a row "
                                      f"(last: {why}); giving up")
            self.queue.appendleft(c)
            self.stats["retries"] += 1
            ev.retries += 1
        try:
            self.ray.kill(slot.actor)
        except Exception:
            pass
        ev._spawn(slot)


class RayEvaluator:
    """``evaluate(frozen_modules, genomes, task, seeds)`` on Ray actors; same values as ``local_fitness``.

    spec, sim_settings, layout: the driver's RigSpec, SimSettings and Layout.
    address: None (start a local cluster on 127.0.0.1), "auto" or "HOST:PORT" (join a ``ray start`` cluster).
    num_workers: actors (default: the cluster's CPUs divided by nthread).
    chunk_size: genomes per chunk (default: the population split evenly, one chunk per actor).
    nthread: MuJoCo threads per actor (each actor reserves that many CPUs).
    num_cpus: CPUs of a local cluster started here (default os.cpu_count()).
    max_attempts: actors a chunk may take down before the run fails.
    stall_timeout: seconds without any result or ready worker before giving up.
    max_in_flight: chunks queued on one actor at a time (1: a free actor takes the next chunk,
        which balances uneven chunks best; more hides the round trip, a few ms, measured).
    wire: "network" (default) or "genome": how genomes travel (see the module docstring).
    """

    def __init__(self, spec, sim_settings, layout, *, address: Optional[str] = None,
                 num_workers: Optional[int] = None, chunk_size: Optional[int] = None, nthread: int = 1,
                 num_cpus: Optional[int] = None, max_attempts: int = 3, stall_timeout: float = 600.0,
                 max_in_flight: int = 1, wire: str = "network"):
        from ..control.controller import mjcf_hash
        from ..physics.mjcf import build_mjcf
        from ..neat.genome import NeatSettings, make_neat_config

        ray = _import_ray()
        self._ray = ray
        if chunk_size is not None and chunk_size < 1:
            raise ValueError(f"chunk_size must be >= 1, got {chunk_size}")
        if nthread < 1:
            raise ValueError(f"nthread must be >= 1, got {nthread}")
        if wire not in WIRE_FORMS:
            raise ValueError(f"wire must be one of {WIRE_FORMS}, got {wire!r}")
        self.wire = wire
        self.spec, self.sim, self.layout = spec, sim_settings, layout
        self.chunk_size = chunk_size
        self.nthread = int(nthread)
        self.max_attempts = int(max_attempts)
        self.stall_timeout = float(stall_timeout)
        self.max_in_flight = max(1, int(max_in_flight))
        self.cancel: Optional[threading.Event] = None   # set it to stop between results (raises Cancelled)
        self.after_submit = None    # test hook: called with the evaluator after a call's first submissions
        self.expected = {"versions": _versions(), "mjcf_sha256": mjcf_hash(build_mjcf(spec, sim_settings)),
                         "layout": layout.to_dict()}
        self.config = make_neat_config(layout.n_inputs, layout.n_outputs, NeatSettings())
        self._module_cache: dict = {}            # id(genome) -> (genome, sha, bytes)
        self.calls = 0
        self.retries = 0
        self.last_stats: dict = {}
        self._started = False
        self._connected = False
        self._connect(address, num_cpus)
        try:
            cpus = int(ray.cluster_resources().get("CPU", 1))
            self.num_workers = int(num_workers) if num_workers else max(1, cpus // self.nthread)
            self._actor_cls = ray.remote(num_cpus=self.nthread, max_restarts=0, max_task_retries=0)(_Worker)
            self._rig_ref = ray.put(spec.to_json())
            self._slots = [_Slot(i) for i in range(self.num_workers)]
            for s in self._slots:
                self._spawn(s)
            self.wait_ready()
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------ cluster
    def _connect(self, address, num_cpus) -> None:
        ray = self._ray
        if ray.is_initialized():
            return
        if address is None:
            saved = {k: os.environ.get(k) for k in ("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "RAY_USAGE_STATS_ENABLED")}
            os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"     # every Ray server on 127.0.0.1
            os.environ["RAY_USAGE_STATS_ENABLED"] = "0"
            pkg_parent = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
            pypath = os.pathsep.join(p for p in (pkg_parent, os.environ.get("PYTHONPATH")) if p)
            # Ray reads RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER once, at import: the environment variable
            # reaches the processes it starts; the driver's copy of the flag is set here.
            from ray._private import ray_constants
            saved_flag = ray_constants.ENABLE_RAY_CLUSTER
            ray_constants.ENABLE_RAY_CLUSTER = False
            try:
                ray.init(address="local", num_cpus=num_cpus or os.cpu_count() or 1, include_dashboard=False,
                         _node_ip_address="127.0.0.1", log_to_driver=True, configure_logging=False,
                         runtime_env={"env_vars": {"PYTHONPATH": pypath}})
            finally:
                ray_constants.ENABLE_RAY_CLUSTER = saved_flag
                for k, v in saved.items():
                    if v is None:
                        os.environ.pop(k, None)
                    else:
                        os.environ[k] = v
            self._started = True
        else:
            os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
            ray.init(address=address, configure_logging=False)
            self._connected = True

    def close(self) -> None:
        """Kill the actors; shut down the cluster this evaluator started (or disconnect from one it joined)."""
        ray = self._ray
        for s in getattr(self, "_slots", []):
            if s.actor is not None:
                try:
                    ray.kill(s.actor)
                except Exception:       # already dead or the cluster is gone
                    pass
                s.actor = None
        if self._started or self._connected:
            ray.shutdown()
            self._started = self._connected = False

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # ------------------------------------------------------------ actors
    def _spawn(self, slot: _Slot) -> None:
        slot.actor = self._actor_cls.remote(self._rig_ref, self.sim.to_dict(), self.nthread)
        slot.ready_ref = slot.actor.info.remote()
        slot.ready = False
        slot.known = set()
        slot.in_flight = set()
        slot.generation += 1

    def _check_info(self, slot: _Slot, info: dict) -> None:
        exp = self.expected
        problems = []
        for k, v in exp["versions"].items():
            if info["versions"].get(k) != v:
                problems.append(f"{k} {info['versions'].get(k)} (driver: {v})")
        if info["mjcf_sha256"] != exp["mjcf_sha256"]:
            problems.append("a different MJCF from the same rig")
        if info["layout"] != exp["layout"]:
            problems.append("a different controller layout")
        if problems:
            raise RayBackendError(f"worker {info['pid']} on {info['host']} differs from the driver: "
                                  f"{'; '.join(problems)}. Install the same blender_hierneat[cluster] "
                                  f"everywhere.")
        slot.info = info

    def wait_ready(self) -> None:
        """Wait until every actor (including replacements still starting) is up and checked."""
        ray = self._ray
        refs = {s.ready_ref: s for s in self._slots if s.ready_ref is not None}
        if not refs:
            return
        infos = ray.get(list(refs), timeout=self.stall_timeout)
        for (ref, s), info in zip(refs.items(), infos):
            self._check_info(s, info)
            s.ready = True
            s.ready_ref = None

    def worker_pids(self) -> list:
        """The process id of each live actor (for tests and monitoring)."""
        return [s.info["pid"] if s.ready and s.info else None for s in self._slots]

    # ------------------------------------------------------------ evaluation
    def _module(self, m) -> tuple[str, bytes]:
        hit = self._module_cache.get(id(m.genome))
        if hit is None or hit[0] is not m.genome or hit[1] != (m.name, m.task.name):
            sha, body = module_payload(m, self.config)
            hit = (m.genome, (m.name, m.task.name), sha, body)
            self._module_cache[id(m.genome)] = hit
        return hit[2], hit[3]

    def _chunks(self, genomes: list) -> list[tuple[int, int]]:
        """Contiguous spans, never of one genome when there are more (see below).

        The rule dates from when the episode errors were summed with numpy's ``sum(axis=1)``
        (pairwise for one row, sequential for more: the last bit differed for 2 of 116
        genomes). They are now added column by column (``physics.episodes.row_sums``), the
        same bits for any batch size (tests/test_train.py compares a genome alone with the
        same genome in a batch of three), so the minimum of two only keeps the chunking
        these tests and the scaling figures were measured with."""
        n = len(genomes)
        size = self.chunk_size or math.ceil(n / self.num_workers)
        if n >= 2:
            size = max(size, 2)
        spans = [(a, min(a + size, n)) for a in range(0, n, size)]
        if len(spans) > 1 and spans[-1][1] - spans[-1][0] == 1:
            spans[-2:] = [(spans[-2][0], n)]
        return spans

    def evaluate(self, frozen_modules: Sequence, genomes: list, task, seeds: Sequence[int]) -> np.ndarray:
        """Mean fitness per genome (with the frozen modules), one episode per seed: = local_fitness."""
        t_start = time.perf_counter()
        self.calls += 1
        if not genomes:
            return np.zeros(0)
        frozen = [self._module(m) for m in frozen_modules]
        spans = self._chunks(genomes)
        payloads = self._payloads(genomes, spans)
        call = _Call(self, frozen, spans, payloads, task.to_dict(), [int(s) for s in seeds],
                     time.perf_counter() - t_start)
        fit = call.run()
        call.stats["bytes_in"] = int(fit.nbytes)
        call.stats["seconds"] = time.perf_counter() - t_start
        self.last_stats = call.stats
        return fit

    def _payloads(self, genomes: list, spans: list) -> list[bytes]:
        """Each chunk's genomes as JSON bytes in the wire form (see the module docstring)."""
        from ..neat.serial import genome_to_dict

        if self.wire == "network":
            no = self.layout.n_outputs
            return [_dumps([network_form(g, no) for g in genomes[a:b]]) for a, b in spans]
        return [_dumps([genome_to_dict(g, self.config) for g in genomes[a:b]]) for a, b in spans]
