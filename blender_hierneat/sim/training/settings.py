"""What a training run depends on (:class:`TrainSettings`) and the one way to override it.

:func:`merge_settings` is the only settings merge: the CLI's ``--settings`` file,
the panel's request and headless.py all go through it (via
:class:`..jobs.TrainRequest`). It is deep: a partial dict is merged onto the
defaults at every level (``{"tasks": {"posing": {"weights": {"rest_pose": 1.0}}}}``
changes that one weight of the default posing task; ``{"generations": {"posing": 5}}``
that one budget). Every key is checked against the schema (the dataclasses'
fields and the known tasks, objectives and NEAT parameters), every value against
its type; NaN and Infinity are refused; and each error is one line naming the key
path (``tasks.posing.weights.rest_pos: unknown key; ...``).

Lists replace (``modules``, ``pose_dofs``, ``seed_connections``); ``null`` turns an
optional part off (``"pushes": null``).
"""

from __future__ import annotations

import dataclasses
import json
import typing
from dataclasses import dataclass, field
from typing import Any, Optional

from ..control.playback import DEFAULT_TARGETS
from ..neat.genome import NeatSettings
from ..physics.tasks import OBJECTIVES, TASKS, PushSettings, ReachSettings, TaskSettings, default_task
from ..util.jsonio import HierneatError, finite, is_int, plain

MAX_SEED = 2 ** 31 - 1
MIN_POPULATION = 4
MAX_SETTINGS_BYTES = 1024 * 1024


class SettingsError(HierneatError):
    """Settings that cannot be used; the message names the file or option, the key path and the problem."""


# NEAT settings that suit joint-target control (measured, see README): start
# from small weights near "hold the rest pose", sparse inputs, gentle mutation.
TRAINING_NEAT = {
    "weight_init_stdev": 0.1, "weight_mutate_rate": 0.03, "weight_mutate_power": 0.3, "weight_replace_rate": 0.0,
    "bias_init_stdev": 0.1, "bias_mutate_rate": 0.1, "bias_mutate_power": 0.2,
    "conn_add_prob": 0.1, "node_add_prob": 0.02,
    "conn_delete_prob": 0.0, "node_delete_prob": 0.01,   # deleting a seed connection stranded a joint (measured)
    "enabled_mutate_rate": 0.0,   # random disabling (and crossover's bias to keep it) switched off 85% of the seeds
    "initial_connection": "partial_direct 0.02",
}


# Per module, on top of TRAINING_NEAT. Standing's ~270 seed connections: letting a few
# be switched off (as NEAT does) kept far more of its offspring upright (measured: mean
# fitness ~1000 vs ~350 of 1600 after 30 generations). Standing starts with its seed connections
# alone (weight 0, no random ones), so its first generation is exactly the modules below it and
# evolution departs from there: with random initial connections the trained standing module
# survived the pushes less often than the posing module under it on every rig tried (Mixamo 82.5 %
# -> 50-70 %); without them it met its target at generation 5 on the 1.5 m and 2.1 m humanoids
# (95 %, 92.5 % on unseen episodes; bench_rigs, README "Any character").
# Reaching's 28 seed connections (reach inputs x right-arm DoFs) start at weight 0 and must grow
# to ~1. From the same frozen posing and standing (seed 1; docs/training.md): at 0.03 (the other
# modules' rate) its reach error was still 0.60 m after 20 generations; at 0.1 it met its target
# at generation 35 (4.0 cm, standing 95 %); at 0.25 it was faster at first (0.10 m at 10) and
# slower to finish (0.075 m at 25). Its hidden nodes have no bias (the "reach" input, 1 while
# reaching, is its bias): with only the reach inputs read (TaskSettings.inputs), all 0 outside a
# reach phase, the module then adds exactly 0 there, so it cannot undo standing (seed 3: a hidden
# node's bias alone cost standing 1 of its 40 check episodes). The baseline (one network for every
# skill) gets TRAINING_NEAT alone, as before: "baseline" is its key here, not its final task's.
# Reaching, like standing, starts with its seed connections alone (no random ones): since it starts
# from the kinematic reach prior (physics/reach_prior.py), one random initial connection, reach ->
# the left hip (-0.17 rad during every reach), kept by its first 5 generations, made the trained
# module fall at 34 of 100 targets outside the trained range (reach map; 5 of 100 with that one
# weight set to 0, 6 of 100 for the prior alone, 3 for the module trained from weight 0).
MODULE_NEAT = {"standing": {"enabled_mutate_rate": 0.01, "initial_connection": "unconnected"},
               "reaching": {"weight_mutate_rate": 0.1, "initial_connection": "unconnected",
                            "bias_init_stdev": 0.0, "bias_mutate_rate": 0.0, "bias_replace_rate": 0.0}}
BASELINE_KEY = "baseline"


@dataclass
class TrainSettings:
    """Everything a run depends on. Same settings + same seed -> same controller."""

    modules: list = field(default_factory=lambda: ["posing", "standing", "reaching"])
    baseline: bool = False
    seed: int = 1
    population: int = 100
    # population of single modules (task name, or "baseline" for a baseline's one stage), instead of
    # `population`; e.g. {"posing": 50}
    populations: dict = field(default_factory=dict)
    generations: dict = field(default_factory=lambda: {"posing": 30, "standing": 50, "reaching": 80})
    episodes: int = 1                 # episodes per individual per generation (averaged)
    final_candidates: int = 8         # top genomes re-evaluated at the end of a module
    final_episodes: int = 6           # held-out episodes for that choice
    seed_connections: bool = True     # new genomes start with their task's seed connections (weight 0)
    neat: dict = field(default_factory=lambda: dict(TRAINING_NEAT))   # NeatSettings overrides
    module_neat: dict = field(default_factory=lambda: {k: dict(v) for k, v in MODULE_NEAT.items()})  # per module
    tasks: dict = field(default_factory=dict)       # task name -> TaskSettings dict (merged onto its defaults)
    # Stop at the behaviour targets: every `check_every` generations (and at the budget, which is
    # then a cap) the module's choice (as at the end of a module) is measured on `validation_trials`
    # episodes whose seeds no selection uses; the module stops as soon as it meets its target.
    stop_at_targets: bool = True
    check_every: int = 5
    validation_trials: int = 40
    # a survival must clear its target by this many binomial standard errors on the validation
    # trials (measured: at 0 standing "met" 0.9 = 36/40 at generation 5, a controller that then
    # passes 90 % on another 20 episodes only about 2 times in 3)
    target_margin_se: float = 1.0
    targets: dict = field(default_factory=dict)     # overrides of playback.DEFAULT_TARGETS

    def validate(self) -> None:
        """Raise ValueError naming the first bad setting (including each stage's task and NEAT settings)."""
        if not is_int(self.seed) or not (0 <= self.seed <= MAX_SEED):
            raise ValueError(f"seed must be an integer in 0..{MAX_SEED}, got {self.seed!r}")
        if not self.modules:
            raise ValueError("no modules to train")
        for m in self.modules:
            if m not in TASKS:
                raise ValueError(f"unknown module {m!r}; modules are {', '.join(TASKS)}")
        if len(set(self.modules)) != len(self.modules):
            raise ValueError("a module is listed twice")
        if not (is_int(self.population) and self.population >= MIN_POPULATION):
            raise ValueError(f"population must be an integer >= {MIN_POPULATION}, got {self.population!r}")
        for key, n in self.populations.items():
            if key not in TASKS + (BASELINE_KEY,):
                raise ValueError(f"populations: unknown module {key!r}; modules are "
                                 f"{', '.join(TASKS + (BASELINE_KEY,))}")
            if not (is_int(n) and n >= MIN_POPULATION):
                raise ValueError(f"populations.{key} must be an integer >= {MIN_POPULATION}, got {n!r}")
        for m in self.modules:
            g = self.generations.get(m)
            if not (is_int(g) and g >= 1):
                raise ValueError(f"generations for {m} must be an integer >= 1, got {g!r}")
        for name in ("episodes", "final_episodes", "final_candidates", "check_every", "validation_trials"):
            v = getattr(self, name)
            if not is_int(v) or v < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {v!r}")
        finite(self.target_margin_se, "target_margin_se", ValueError, nonneg=True)
        if not isinstance(self.stop_at_targets, bool):
            raise ValueError(f"stop_at_targets must be true or false, got {self.stop_at_targets!r}")
        unknown = sorted(set(self.targets) - set(DEFAULT_TARGETS))
        if unknown:
            raise ValueError(f"unknown target(s): {', '.join(unknown)}; targets are {', '.join(DEFAULT_TARGETS)}")
        for k, v in self.targets.items():
            finite(v, f"target {k}", ValueError, nonneg=True)
        for stage, _ in self.stages():
            self.stage_task(stage)
            self.neat_settings(stage)

    def task(self, name: str) -> TaskSettings:
        """The task of a module: its defaults with ``tasks[name]`` merged on (deeply)."""
        if name not in self.tasks:
            return default_task(name)
        merged = _merge(_TASK, default_task(name).to_dict(), self.tasks[name], f"tasks.{name}")
        return _build(TaskSettings.from_dict, merged, f"tasks.{name}")

    def neat_settings(self, stage: Optional[str] = None) -> NeatSettings:
        """The NEAT settings of a stage: defaults, then ``neat``, then ``module_neat`` of its task (of
        ``"baseline"`` for a baseline's one stage)."""
        d = dict(self.neat)
        if stage is not None:
            d.update(self.module_neat.get(self.module_key(stage), {}))
        d["pop_size"] = self.population if stage is None else self.population_of(stage)
        return _build(NeatSettings.from_dict, {**NeatSettings().to_dict(), **d}, "neat")

    def module_key(self, stage: str) -> str:
        """A stage's key in the per-module settings (``module_neat``, ``populations``): its task, or
        ``"baseline"`` for a baseline's one stage."""
        return BASELINE_KEY if self.is_baseline_stage(stage) else self.stage_task_name(stage)

    def population_of(self, stage: str) -> int:
        """The population a stage evolves: ``populations`` of its module key, else ``population``."""
        return self.populations.get(self.module_key(stage), self.population)

    def stage_plan(self) -> list[tuple[str, str, int]]:
        """(stage name, its task, generations) in training order: one stage per module, or for a
        baseline one stage ``baseline_<last module>`` evolving that module's task from scratch over
        all the modules' generations. The stage name is the trained module's name; its task is
        looked up here, never parsed back out of the name."""
        if self.baseline:
            final = self.modules[-1]
            return [(f"baseline_{final}", final, sum(self.generations[m] for m in self.modules))]
        return [(m, m, self.generations[m]) for m in self.modules]

    def is_baseline_stage(self, stage: str) -> bool:
        """Whether ``stage`` is a baseline's one stage (one network for all the modules' tasks)."""
        return self.baseline and stage == self.stage_plan()[0][0]

    def stage_seed_tasks(self, stage: str) -> list[TaskSettings]:
        """The tasks whose seed connections a stage's genomes start with: its own; for a baseline,
        every module's (one network that must do all their skills starts with all their seeds)."""
        if self.is_baseline_stage(stage):
            return [self.task(m) for m in self.modules]
        return [self.stage_task(stage)]

    def stages(self) -> list[tuple[str, int]]:
        """(stage name, generations) in training order (see :meth:`stage_plan`)."""
        return [(name, generations) for name, _, generations in self.stage_plan()]

    def stage_task_name(self, stage: str) -> str:
        """The task a stage (module) of this run evolves; a name that is no stage is taken as a task."""
        return next((task for name, task, _ in self.stage_plan() if name == stage), stage)

    def stage_task(self, stage: str) -> TaskSettings:
        """The task a stage evolves; a baseline's reads every input (one network for every skill)."""
        task = self.task(self.stage_task_name(stage))
        return dataclasses.replace(task, inputs=None) if self.is_baseline_stage(stage) else task

    def to_dict(self) -> dict:
        """Plain JSON; ``populations`` only when it sets one, so that the controllers and checkpoints of
        runs that set none stay byte for byte what they were before it existed."""
        d = plain(self)
        if not d["populations"]:
            del d["populations"]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "TrainSettings":
        """A complete settings dict (as :meth:`to_dict` writes, e.g. in a checkpoint), checked."""
        if not isinstance(d, dict):
            raise ValueError("train settings must be an object")
        extra = sorted(set(d) - set(cls.__dataclass_fields__))
        if extra:
            raise ValueError(f"unknown train setting(s): {', '.join(extra)}")
        s = cls(**d)
        s.validate()
        return s


# ------------------------------------------------------------------ the schema
class _Kind:
    """How one setting merges and what it accepts."""

    def merge(self, base: Any, over: Any, path: str) -> Any:      # leaves replace
        return self.check(over, path)

    def check(self, value: Any, path: str) -> Any:
        raise NotImplementedError


def _fail(path: str, problem: str):
    raise SettingsError(f"{path}: {problem}" if path else problem)


def _unknown(path: str, key: Any, known, what: str = "keys"):
    import difflib

    close = difflib.get_close_matches(str(key), list(known), n=1)
    _fail(path, f"unknown key (did you mean {close[0]!r}?)" if close else
          f"unknown key; {what} are {', '.join(known)}")


class _Int(_Kind):
    def check(self, v, path):
        if not is_int(v):
            _fail(path, f"must be a whole number, got {v!r}")
        return v


class _Float(_Kind):
    def check(self, v, path):
        return finite(v, f"{path}:" if path else "the value", SettingsError)   # "<path>: must be ..."


class _Bool(_Kind):
    def check(self, v, path):
        if not isinstance(v, bool):
            _fail(path, f"must be true or false, got {v!r}")
        return v


class _Str(_Kind):
    def check(self, v, path):
        if not isinstance(v, str):
            _fail(path, f"must be a string, got {v!r}")
        return v


class _Plain(_Kind):
    """Any plain JSON value, finite."""

    def check(self, v, path):
        if v is None or isinstance(v, (str, bool, int)):
            return v
        if isinstance(v, float):
            return _Float().check(v, path)
        if isinstance(v, (list, tuple)):
            return [self.check(x, f"{path}[{i}]") for i, x in enumerate(v)]
        if isinstance(v, dict):
            return {_Str().check(k, path): self.check(x, f"{path}.{k}") for k, x in v.items()}
        _fail(path, f"must be plain JSON, got {type(v).__name__}")


class _List(_Kind):
    def __init__(self, item: _Kind, length: Optional[int] = None):
        self.item, self.length = item, length

    def check(self, v, path):
        if not isinstance(v, (list, tuple)):
            _fail(path, f"must be a list, got {v!r}")
        if self.length is not None and len(v) != self.length:
            _fail(path, f"must be a list of {self.length}, got {len(v)} item(s)")
        return [self.item.check(x, f"{path}[{i}]") for i, x in enumerate(v)]


class _Nullable(_Kind):
    def __init__(self, inner: _Kind):
        self.inner = inner

    def merge(self, base, over, path):
        return None if over is None else self.inner.merge(base, over, path)

    def check(self, v, path):
        return None if v is None else self.inner.check(v, path)


class _Map(_Kind):
    """A dict with keys from ``keys`` (None: any string) and values of one kind, merged key by key."""

    def __init__(self, keys: Optional[tuple], value: _Kind, what: str, base_for=None):
        self.keys, self.value, self.what, self.base_for = keys, value, what, base_for

    def merge(self, base, over, path):
        if not isinstance(over, dict):
            _fail(path, f"must be an object, got {over!r}")
        out = dict(base) if isinstance(base, dict) else {}
        for k, v in over.items():
            sub = f"{path}.{k}" if path else str(k)
            if self.keys is not None and k not in self.keys:
                _unknown(sub, k, self.keys, self.what)
            if not isinstance(k, str):
                _fail(sub, "keys must be strings")
            b = out.get(k, self.base_for(k) if self.base_for else None)
            out[k] = self.value.merge(b, v, sub)
        return out

    def check(self, v, path):
        return self.merge({}, v, path)


class _Record(_Kind):
    """A dataclass as a dict: keys are its fields; merged field by field onto ``base``
    (the dataclass's defaults when there is none). ``partial``: a dict of overrides of
    some fields (NEAT settings), kept partial."""

    def __init__(self, cls, partial: bool = False):
        self.cls, self.partial = cls, partial

    def fields(self) -> dict:
        return _fields(self.cls)

    def merge(self, base, over, path):
        if not isinstance(over, dict):
            _fail(path, f"must be an object, got {over!r}")
        kinds = self.fields()
        if isinstance(base, dict):
            out = dict(base)
        elif self.partial:
            out = {}
        else:
            out = _defaults(self.cls)
        for k, v in over.items():
            sub = f"{path}.{k}" if path else str(k)
            if k not in kinds:
                _unknown(sub, k, kinds, f"the keys of {_record_name(self.cls)}")
            out[k] = kinds[k].merge(out.get(k), v, sub)
        return out

    def check(self, v, path):
        return self.merge(None, v, path)


def _record_name(cls) -> str:
    return {TrainSettings: "the settings", TaskSettings: "a task", NeatSettings: "neat",
            PushSettings: "pushes", ReachSettings: "reach"}.get(cls, cls.__name__)


def _defaults(cls) -> dict:
    try:
        return plain(cls())
    except TypeError:          # required fields (none of ours but TaskSettings.name/seconds)
        return {}


# Settings whose kind the type hints do not say (which keys a dict may have, null allowed).
_OVERRIDES: dict = {}


def _fields(cls) -> dict:
    """Field name -> kind, from the dataclass's type hints and _OVERRIDES."""
    try:
        hints = typing.get_type_hints(cls)
    except Exception:  # noqa: BLE001 - an unresolvable hint: accept plain JSON for it
        hints = {}
    return {f.name: _OVERRIDES.get((cls, f.name)) or _kind_of(hints.get(f.name, Any))
            for f in dataclasses.fields(cls)}


def _kind_of(hint) -> _Kind:
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is typing.Union and type(None) in args:
        rest = [a for a in args if a is not type(None)]
        return _Nullable(_kind_of(rest[0]) if len(rest) == 1 else _Plain())
    if hint is bool:
        return _Bool()
    if hint is int:
        return _Int()
    if hint is float:
        return _Float()
    if hint is str:
        return _Str()
    if origin is tuple and args and Ellipsis not in args:
        return _List(_kind_of(args[0]) if len(set(args)) == 1 else _Plain(), length=len(args))
    if hint in (list, tuple) or origin in (list, tuple):
        return _List(_kind_of(args[0]) if args else _Plain())
    if dataclasses.is_dataclass(hint):
        return _Record(hint)
    if hint is dict or origin is dict:
        return _Map(None, _Plain(), "keys")
    return _Plain()


_NEAT = _Record(NeatSettings, partial=True)
_TASK = _Record(TaskSettings)
_OVERRIDES.update({
    (TrainSettings, "modules"): _List(_Str()),
    (TrainSettings, "generations"): _Map(TASKS, _Int(), "modules"),
    (TrainSettings, "populations"): _Map(TASKS + (BASELINE_KEY,), _Int(), "modules"),
    (TrainSettings, "neat"): _NEAT,
    (TrainSettings, "module_neat"): _Map(TASKS + (BASELINE_KEY,), _NEAT, "modules"),
    (TrainSettings, "tasks"): _Map(TASKS, _TASK, "tasks", base_for=lambda k: default_task(k).to_dict()),
    (TrainSettings, "targets"): _Map(tuple(DEFAULT_TARGETS), _Float(), "targets"),
    (TaskSettings, "weights"): _Map(OBJECTIVES, _Float(), "objectives"),
    (TaskSettings, "scales"): _Map(OBJECTIVES, _Float(), "objectives"),
    (TaskSettings, "target_pose"): _Map(None, _Float(), "DoFs"),
    (TaskSettings, "pose_dofs"): _Nullable(_List(_Str())),
    (TaskSettings, "inputs"): _Nullable(_List(_Str())),
    (TaskSettings, "max_com_error"): _Nullable(_Float()),      # None: off
    (NeatSettings, "activations"): _List(_Str()),
})
_TRAIN = _Record(TrainSettings)


def _merge(kind: _Kind, base: Any, over: Any, path: str) -> Any:
    return kind.merge(base, over, path)


def _build(make, d: dict, path: str):
    """``make(d)`` with its ValueError/TypeError as a SettingsError naming ``path``."""
    try:
        return make(d)
    except SettingsError:
        raise
    except (TypeError, ValueError) as exc:
        raise SettingsError(f"{path}: {exc}" if path else str(exc)) from None


# ------------------------------------------------------------------ the merge
def merge_settings(overrides: Any, base: Optional[TrainSettings] = None, *, source: str = "") -> TrainSettings:
    """``base`` (default: :class:`TrainSettings`'s defaults) with ``overrides`` merged on, deeply.

    ``overrides`` is a (partial) settings dict. Unknown keys, wrong types, NaN/Infinity
    and settings the trainer would reject raise :class:`SettingsError`, one line
    starting with ``source`` (a file name or "options") and the key path. Task overrides
    are merged onto that task's defaults (or onto ``base``'s task) and stored complete."""
    prefix = f"{source}: " if source else ""
    try:
        if not isinstance(overrides, dict):
            _fail("", f"settings must be a JSON object, got {type(overrides).__name__}")
        start = (base or TrainSettings()).to_dict()
        merged = _TRAIN.merge(start, overrides, "")
        for name, task in merged.get("tasks", {}).items():
            if task.get("name", name) != name:
                _fail(f"tasks.{name}.name", f"must be {name!r} (the task it configures), got {task['name']!r}")
        settings = TrainSettings(**merged)
        _build(lambda _: settings.validate(), merged, "")
    except SettingsError as exc:
        raise SettingsError(f"{prefix}{exc}") from None
    return settings


def load_settings_file(path: str) -> dict:
    """The overrides in a settings JSON file (at most MAX_SETTINGS_BYTES, strict JSON: no NaN/Infinity)."""
    from ..util.jsonio import load_json_file, strict_json_loads

    def parse(text: str) -> dict:
        data = strict_json_loads(text, "settings", SettingsError)
        if not isinstance(data, dict):
            raise SettingsError(f"settings must be a JSON object, got {type(data).__name__}")
        return data

    return load_json_file(path, "settings file", MAX_SETTINGS_BYTES, SettingsError, parse)


# ------------------------------------------------------------------ comparing runs
def effective_settings(s: TrainSettings) -> dict:
    """Flat ``{key path: value}`` of what a run really uses: the plain settings, and per stage
    its generations, its complete task and its NEAT settings (defaults filled in)."""
    flat: dict = {}

    def put(prefix: str, value: Any) -> None:
        if isinstance(value, dict):
            for k, v in value.items():
                put(f"{prefix}.{k}", v)
        elif isinstance(value, tuple):
            flat[prefix] = list(value)
        else:
            flat[prefix] = value

    for k, v in s.to_dict().items():
        if k not in ("generations", "populations", "tasks", "neat", "module_neat"):
            put(k, v)
    for stage, gens in s.stages():
        flat[f"generations.{stage}"] = gens
        if s.population_of(stage) != s.population:
            flat[f"populations.{stage}"] = s.population_of(stage)
        put(f"tasks.{stage}", s.stage_task(stage).to_dict())
        neat = s.neat_settings(stage).to_dict()
        neat.pop("pop_size")                       # that is the population
        put(f"neat.{stage}", neat)
    return flat


def settings_differences(old: TrainSettings, new: TrainSettings) -> list[str]:
    """``["population: 12 (checkpoint) vs 16 (now)", ...]`` for every setting that differs."""
    a, b = effective_settings(old), effective_settings(new)
    out = []
    for key in sorted(set(a) | set(b)):
        if a.get(key, "(none)") != b.get(key, "(none)"):
            out.append(f"{key} {json.dumps(a.get(key))} vs {json.dumps(b.get(key))}")
    return out
