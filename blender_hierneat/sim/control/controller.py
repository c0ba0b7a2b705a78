"""The controller file (``"format": "hierneat-controller/1"``) and the network it plays.

A controller is the rig, the simulation settings, the input/output layout, and
the modules in order — each with its task, its NEAT genome, and the inputs it
reads. The MJCF is rebuilt from the stored RigSpec and checked against the
stored hash, so a loaded controller runs on exactly the model it was trained
on. One function (:func:`build_network`) turns a list of module genomes into
the network, for training and playback alike.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Optional, Sequence

from ..physics.layout import CONTROL_INPUTS, Layout, earlier_inputs, make_layout
from ..physics.mjcf import CompiledModel, SimSettings, build_mjcf, compile_model
from ..neat.genome import ControllerError, NeatSettings, make_neat_config
from ..neat.network import compile_networks
from ..neat.serial import genome_from_dict, genome_to_dict
from ..rig.spec import RigError, RigSpec
from ..util.jsonio import atomic_write_text, check_format, is_int, load_json_file, strict_json_loads
from ..physics.tasks import TASKS, TaskSettings, default_task

CONTROLLER_FORMAT = "hierneat-controller/1"
MAX_CONTROLLER_BYTES = 256 * 1024 * 1024


def task_inputs(layout: Layout, task) -> list[str]:
    """The inputs a module of ``task`` (a TaskSettings, or a task name) reads: the task's ``inputs``
    patterns if it has them; else every input, the reach control inputs only for reaching.

    A module evolved without a control input never learned what it means, so it
    must not see it later when a higher module switches it on."""
    from fnmatch import fnmatch

    patterns = None if isinstance(task, str) else task.inputs
    name = task if isinstance(task, str) else task.name
    if patterns is not None:
        chosen = [n for n in layout.inputs if any(fnmatch(n, p) for p in patterns)]
        if not chosen:
            raise ValueError(f"task {name}: its inputs {patterns} match none of the controller's inputs")
        return chosen
    if name == "reaching":
        return list(layout.inputs)
    return [n for n in layout.inputs if n not in CONTROL_INPUTS]


@dataclass
class Module:
    """One control module: its task, its genome, the inputs it reads, its evolution history."""

    name: str
    task: TaskSettings
    genome: object                      # a neat genome (HierGenome)
    inputs: list                        # input names it reads
    neat: NeatSettings = field(default_factory=NeatSettings)
    history: list = field(default_factory=list)   # per generation: best, mean, species, ...

    def to_dict(self, config) -> dict:
        return {"name": self.name, "task": self.task.to_dict(), "inputs": list(self.inputs),
                "neat": self.neat.to_dict(), "genome": genome_to_dict(self.genome, config),
                "history": self.history}


@dataclass
class Controller:
    spec: RigSpec
    sim: SimSettings
    layout: Layout
    modules: list
    seed: int
    baseline: bool = False
    mjcf_sha256: str = ""
    training: dict = field(default_factory=dict)     # the settings training ran with

    # ------------------------------------------------------------ network
    def neat_config(self, neat_settings: Optional[NeatSettings] = None):
        return make_neat_config(self.layout.n_inputs, self.layout.n_outputs, neat_settings or NeatSettings())

    def task(self, name: str) -> TaskSettings:
        """The task settings of the (first) module trained on task ``name``, else that task's defaults."""
        return next((m.task for m in self.modules if m.task.name == name), None) or default_task(name)

    def module_names(self) -> list[str]:
        return [m.name for m in self.modules]

    def enabled_flags(self, enabled: Optional[Sequence[str]]) -> list[bool]:
        """Per module, on or off (None: all on). A module is on when its task (``Module.task.name``)
        or its own name is listed, so "reaching" switches on a baseline's one reaching module too;
        a task this controller has no module for switches nothing on. Any other name is an error
        naming this controller's modules."""
        if enabled is None:
            return [True] * len(self.modules)
        known = {m.name for m in self.modules} | set(TASKS)
        unknown = [e for e in enabled if e not in known]
        if unknown:
            raise ControllerError(f"unknown module(s) {unknown}; this controller has {self.module_names()}")
        return [m.name in enabled or m.task.name in enabled for m in self.modules]

    # ------------------------------------------------------------ JSON
    def to_dict(self) -> dict:
        config = self.neat_config()
        return {
            "format": CONTROLLER_FORMAT,
            "layout": self.layout.to_dict(),
            "sim": self.sim.to_dict(),
            "rig": self.spec.to_dict(),
            "mjcf_sha256": self.mjcf_sha256,
            "seed": self.seed,
            "baseline": self.baseline,
            "training": self.training,
            "modules": [m.to_dict(config) for m in self.modules],
        }

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=1, allow_nan=False) + "\n"

    def save(self, path: str) -> None:
        atomic_write_text(path, self.to_json())

    @classmethod
    def load(cls, path: str) -> "Controller":
        return load_json_file(path, "controller", MAX_CONTROLLER_BYTES, ControllerError, cls.from_json)

    @classmethod
    def from_json(cls, text: str) -> "Controller":
        return cls.from_dict(strict_json_loads(text, "controller", ControllerError, max_chars=MAX_CONTROLLER_BYTES))

    @classmethod
    def from_dict(cls, d) -> "Controller":
        check_format(d, CONTROLLER_FORMAT, "controller", ControllerError)
        for key in ("layout", "sim", "rig", "modules", "seed"):
            if key not in d:
                raise ControllerError(f"controller is missing {key!r}")
        try:
            spec = RigSpec.from_dict(d["rig"])
        except RigError as exc:
            raise ControllerError(f"controller rig: {exc}") from None
        try:
            sim = SimSettings.from_dict(d["sim"])
        except (TypeError, ValueError) as exc:
            raise ControllerError(f"controller sim settings: {exc}") from None
        layout = make_layout(spec.dof_names)
        lay = d["layout"]
        stored = list(lay.get("inputs", [])) if isinstance(lay, dict) else None
        earlier = stored == list(earlier_inputs(layout))      # written before the last inputs were added
        if stored is None or (stored != list(layout.inputs) and not earlier) \
                or list(lay.get("outputs", [])) != list(layout.outputs):
            raise ControllerError("controller layout does not match this version's layout for its rig "
                                  "(inputs/outputs differ in names or order)")
        seed = d["seed"]
        if not is_int(seed):
            raise ControllerError(f"controller seed must be an integer, got {seed!r}")
        mods_raw = d["modules"]
        if not isinstance(mods_raw, list):
            raise ControllerError("controller modules must be a list")
        modules = []
        for i, m in enumerate(mods_raw):
            if not isinstance(m, dict):
                raise ControllerError(f"module {i} must be an object")
            name = m.get("name")
            where = f"module {i} ({name!r})"
            try:
                task = TaskSettings.from_dict(m["task"])
                neat_settings = NeatSettings.from_dict(m.get("neat", {}))
            except (KeyError, TypeError, ValueError) as exc:
                raise ControllerError(f"{where}: bad task or NEAT settings: {exc}") from None
            inputs = m.get("inputs")
            if not isinstance(inputs, list) or any(x not in stored for x in inputs):
                raise ControllerError(f"{where}: inputs must be names from the layout")
            # an earlier file's genome is read against its own layout: its input keys keep their
            # meaning in today's, where the inputs added since come after them
            config = make_neat_config(len(stored), layout.n_outputs, neat_settings)
            try:
                genome = genome_from_dict(m.get("genome"), config)
            except ControllerError as exc:
                raise ControllerError(f"{where}: {exc}") from None
            modules.append(Module(name=str(name), task=task, genome=genome, inputs=inputs, neat=neat_settings,
                                  history=list(m.get("history", []))))
        if not modules:
            raise ControllerError("controller has no modules")
        ctl = cls(spec=spec, sim=sim, layout=layout, modules=modules, seed=seed,
                  baseline=bool(d.get("baseline", False)), mjcf_sha256=str(d.get("mjcf_sha256", "")),
                  training=dict(d.get("training", {})))
        if ctl.mjcf_sha256 and mjcf_hash(build_mjcf(spec, sim)) != ctl.mjcf_sha256:
            raise ControllerError(_MODEL_CHANGED)
        return ctl

    def compiled_model(self) -> CompiledModel:
        """The MuJoCo model, rebuilt from the rig and checked against the stored hash."""
        xml = build_mjcf(self.spec, self.sim)
        digest = mjcf_hash(xml)
        if self.mjcf_sha256 and digest != self.mjcf_sha256:
            raise ControllerError(_MODEL_CHANGED)
        return compile_model(self.spec, self.sim, xml=xml)


_MODEL_CHANGED = ("its model (the MJCF rebuilt from its rig) differs from the one it was trained on: its rig "
                  "was edited, or another blender_hierneat or MuJoCo version wrote it")


def mjcf_hash(xml: str) -> str:
    return hashlib.sha256(xml.encode()).hexdigest()


def masked(genome, allowed: set):
    """A read-only view of a genome without connections from inputs it may not read."""
    conns = {k: c for k, c in genome.connections.items() if k[0] >= 0 or k[0] in allowed}
    return SimpleNamespace(key=genome.key, nodes=genome.nodes, connections=conns)


def build_network(layout: Layout, modules: Sequence[Module], *, enabled: Optional[Sequence[bool]] = None,
                  candidates: Optional[Sequence] = None, candidate_inputs: Sequence[str] = (), copies: int = 1):
    """The one network builder, for training, playback and the Ray worker alike.

    ``modules``: frozen modules in order, each reading only its stored ``Module.inputs``;
    ``enabled``: per module on/off (None: all on; an off module contributes nothing).
    Without ``candidates``: ``copies`` identical individuals. With ``candidates`` (evolving
    genomes that read ``candidate_inputs``): one individual per candidate, the modules plus
    that genome (always on). Returns a :class:`..neat.network.BatchedNet`."""
    index = {name: -(i + 1) for i, name in enumerate(layout.inputs)}
    frozen = [masked(m.genome, {index[n] for n in m.inputs}) for m in modules]
    if candidates is None:
        individuals = [frozen] * copies
    else:
        allowed = {index[n] for n in candidate_inputs}
        individuals = [frozen + [masked(g, allowed)] for g in candidates]
        if enabled is not None:
            enabled = list(enabled) + [True]
    return compile_networks(individuals, layout.n_inputs, layout.n_outputs, module_enabled=enabled)
