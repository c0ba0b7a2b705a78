"""Evolve a controller: module by module (the developmental hierarchy), or one network (baseline).

Hierarchical: for each module in order, a fresh NEAT population evolves a
network whose outputs are summed with those of the earlier modules, which
stay active and frozen. Baseline: the last module's task evolved from
scratch in a single network, for the paper's comparison (Figure 2).

Every generation's episodes come from a seed derived from (seed, module,
generation), and MuJoCo's batch is bit-identical at any thread count, so the
same seed and settings give the same controller with 1 or N workers and after
a resume. A JSON checkpoint is written atomically after every generation.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import os
import signal
import sys
import threading
import time
from fnmatch import fnmatch
from typing import Optional, Sequence

import numpy as np

from ..control.controller import Controller, Module, build_network, mjcf_hash, task_inputs
from ..control.playback import (DEFAULT_TARGETS, ZeroNet, posing_figures, reaching_figures, standing_figures,
                               target_met, target_rank)
from ..physics.episodes import Cancelled, EpisodeRunner  # noqa: F401  (Cancelled is part of this module's API)
from .events import EventLog, JobReporter
from ..physics.layout import INPUTS_ADDED_LAST, earlier_inputs, make_layout
from ..physics.mjcf import SimSettings, build_mjcf, compile_model
from ..neat.evolution import Evolution
from ..neat.genome import ControllerError, NeatSettings, make_neat_config
from ..neat.serial import genome_from_dict, genome_to_dict
from ..rig.spec import RigSpec
from ..util.jsonio import atomic_write_text, is_int, load_json_file, strict_json_loads
from ..physics.reach_prior import reach_prior
from ..physics.tasks import REFERENCE_DOFS, RIGHT_ARM_OUTPUTS, TaskSettings, fitness_max, make_schedule, match_dofs
from .settings import MAX_SEED, MODULE_NEAT, TRAINING_NEAT, SettingsError, TrainSettings  # noqa: F401 (API)
from .settings import settings_differences

CHECKPOINT_FORMAT = "hierneat-checkpoint/1"
MAX_CHECKPOINT_BYTES = 256 * 1024 * 1024


def derive_seed(*parts) -> int:
    """A 31-bit seed from the run seed and names/numbers (stable across platforms)."""
    h = hashlib.sha256(json.dumps([str(p) for p in parts]).encode()).digest()
    return int.from_bytes(h[:4], "little") & MAX_SEED


def neat_for_rig(neat: NeatSettings, layout, *, earlier: bool = False) -> NeatSettings:
    """The NEAT settings of a module scaled to the rig's layout, so that a rig with more joints gets
    as many random changes per genome as the default humanoid, not more:

    - the ``partial_*`` fraction of initial connections x (the default humanoid's input-output pairs
      / this layout's): the same expected number of random initial connections (on a 54-DoF rig
      ~2.7x as many made the frozen posing module's random feedback cost 27 points of standing
      survival under pushes; measured, see docs/bench_rigs_0822.json);
    - the per-gene rates (``weight_mutate_rate``, ``weight_replace_rate``, ``enabled_mutate_rate``)
      x REFERENCE_DOFS / DoFs: the same expected number of mutated connections per offspring.

    (The NEAT rates of TrainSettings are tuned for the default humanoid's layout.) A rig with its
    REFERENCE_DOFS DoFs gets ``neat`` itself (every factor exactly 1), so
    its training is bit for bit what it was.

    ``earlier``: for a stage that evolves in the earlier layout's pins (Trainer.stage_config), the
    pairs are counted there too, so its settings are what they were before the inputs added last
    (on a 54-DoF rig the three extra pins changed the fraction in its 6th digit and so the random
    initial connections: a Rigify posing module that had met its target no longer did)."""
    dofs = layout.n_outputs
    ref = make_layout([f"d{i}" for i in range(REFERENCE_DOFS)])
    if dofs == REFERENCE_DOFS and layout.n_inputs == ref.n_inputs:
        return neat
    n_ref, n_rig = ((len(earlier_inputs(ref)), len(earlier_inputs(layout))) if earlier
                    else (ref.n_inputs, layout.n_inputs))
    pairs = n_ref * ref.n_outputs / float(n_rig * layout.n_outputs)
    per_gene = REFERENCE_DOFS / float(dofs)
    changes = {name: min(1.0, getattr(neat, name) * per_gene)
               for name in ("weight_mutate_rate", "weight_replace_rate", "enabled_mutate_rate")}
    conn = neat.initial_connection.split()
    if conn[0].startswith("partial") and len(conn) == 2:
        changes["initial_connection"] = f"{conn[0]} {min(1.0, float(conn[1]) * pairs):.6g}"
    return dataclasses.replace(neat, **changes)


def seed_pairs(spec: RigSpec, layout, task: TaskSettings, allowed_inputs: Sequence[str]) -> list[tuple[int, int]]:
    """(input key, output key) pairs of the task's seed connections (inputs the module may read)."""
    pairs = []
    for in_pats, out_pats in task.seed_connections:
        ins = [i for i, n in enumerate(layout.inputs) if n in allowed_inputs and any(fnmatch(n, p) for p in in_pats)]
        dofs = set(match_dofs(spec, out_pats))
        outs = [o for o, d in enumerate(spec.dof_names) if d in dofs]
        pairs += [(-(i + 1), o) for i in ins for o in outs]
    return sorted(set(pairs), key=lambda p: (p[1], -p[0]))


def add_seed_connections(evo: Evolution, pairs: Sequence[tuple[int, int]]) -> None:
    """Give every genome of a fresh population the connections ``pairs`` (if missing), weight 0,
    so a new module starts as "change nothing" and evolution need not first discover one
    useful connection among thousands. No random numbers are drawn."""
    gc = evo.config.genome_config
    tracker = gc.innovation_tracker
    for _, g in evo.genomes():
        for key in pairs:
            if key not in g.connections:
                c = gc.connection_gene_type(key, innovation=tracker.get_innovation_number(*key, "initial_connection"))
                c.weight = 0.0
                c.enabled = True
                g.connections[key] = c


def set_seed_weights(evo: Evolution, weights: dict) -> None:
    """Every genome of a fresh population: the connection ``key`` gets ``weights[key]`` (it must
    exist: see add_seed_connections). No random numbers are drawn."""
    for _, g in evo.genomes():
        for key, w in weights.items():
            g.connections[key].weight = w


class Trainer:
    """Runs a TrainSettings on a rig, writing checkpoints; its :class:`.events.JobReporter` writes
    every job event (``events`` is that reporter's EventLog)."""

    def __init__(self, spec: RigSpec, settings: TrainSettings, *, workers: int = 0,
                 events: Optional[EventLog] = None, checkpoint_dir: Optional[str] = None,
                 sim: Optional[SimSettings] = None, evaluator=None, time_limit_s: Optional[float] = None):
        settings.validate()
        self.spec = spec
        self.settings = settings
        self.sim = sim or SimSettings()
        self.xml = build_mjcf(spec, self.sim)
        self.cm = compile_model(spec, self.sim, xml=self.xml)
        self.layout = make_layout(spec.dof_names)
        self.runner = EpisodeRunner(self.cm, self.layout, nthread=workers)
        self.reporter = JobReporter(events or EventLog(progress=False))
        self.checkpoint_dir = checkpoint_dir
        # folders that exist now must still exist at each checkpoint: one deleted under a running
        # job (its job folder removed) stops the training instead of being silently re-created
        self._watched_dirs = [d for d in ((checkpoint_dir, os.path.dirname(os.path.abspath(checkpoint_dir)))
                                          if checkpoint_dir else ()) if os.path.isdir(d)]
        # None: evaluate here (lock-stepped Batch on `workers` threads). Otherwise an object
        # with evaluate(frozen_modules, genomes, task, seeds) -> fitness per genome, which must
        # give the same values as local_fitness (e.g. the Ray backend).
        self.evaluator = evaluator
        # Wall-time cap of a run (the main job gives the baseline the hierarchy's time). A stage
        # reaching it stops as at its generation cap; a run stopped by the clock is not reproducible.
        self.time_limit_s = time_limit_s
        # Set from outside (e.g. the main job, when the hierarchy it races is done): the running stage
        # stops at the next generation as at its cap, and so do the stages after it. Not reproducible.
        self.stop_requested = threading.Event()
        self.frozen: list[Module] = []
        self.cancel_requested = threading.Event()
        self.stage_index = 0
        self.evolution: Optional[Evolution] = None
        self.history: list[dict] = []
        self.final_pool: list = []          # the last evaluated generation's best genomes
        # the running module's best checked choice so far (see _best_checked): generation, check,
        # genome (dict); JSON, kept in checkpoints
        self.best_check: Optional[dict] = None
        self._survival_cache: dict = {}     # PD-alone / modules-below survival on validation episodes

    @property
    def events(self) -> EventLog:
        return self.reporter.log

    @events.setter
    def events(self, log: EventLog) -> None:
        self.reporter = JobReporter(log)

    # ------------------------------------------------------------ evaluation
    def evaluate_genomes(self, genomes: list, task: TaskSettings, seeds: Sequence[int]) -> np.ndarray:
        """Mean fitness over one episode per seed, for each genome (with the frozen modules)."""
        if self.cancel_requested.is_set():
            raise Cancelled()
        if self.evaluator is not None:
            return np.asarray(self.evaluator.evaluate(self.frozen, genomes, task, seeds), float)
        return local_fitness(self.runner, self.frozen, genomes, task, seeds, cancel=self.cancel_requested)

    def _fitness_function(self, stage: str, task: TaskSettings):
        def fitness(genome_items, config):
            gen = self.evolution.generation
            seeds = [derive_seed(self.settings.seed, stage, gen, e) for e in range(self.settings.episodes)]
            genomes = [g for _, g in genome_items]
            f = self.evaluate_genomes(genomes, task, seeds)
            for g, v in zip(genomes, f):
                g.fitness = float(v) if np.isfinite(v) else 0.0
            ranked = sorted(genomes, key=lambda g: (-g.fitness, g.key))
            self.final_pool = [copy.deepcopy(g) for g in ranked[: self.settings.final_candidates]]
        return fitness

    def stage_config(self, stage: str):
        """The NEAT config a stage's population evolves in: one input pin per layout input, except
        that a stage whose task reads none of the inputs added last (``INPUTS_ADDED_LAST``) gets
        only the earlier layout's pins. So an input added for one module does not reshuffle the
        random initial connections and mutations of the others: posing and standing evolve bit
        for bit as before the hand-error sum existed. (Their genomes' keys mean the same in the
        full layout, where the added inputs come last.)"""
        pins = len(earlier_inputs(self.layout)) if self._in_earlier_pins(stage) else self.layout.n_inputs
        return make_neat_config(pins, self.layout.n_outputs, self.neat_settings(stage))

    def _in_earlier_pins(self, stage: str) -> bool:
        """Whether ``stage``'s task reads none of the inputs added last (see stage_config)."""
        reads = task_inputs(self.layout, self.settings.stage_task(stage))
        return not any(n in INPUTS_ADDED_LAST for n in reads)

    def neat_settings(self, stage: Optional[str] = None) -> NeatSettings:
        """The settings' NEAT settings of a stage, scaled to this rig (see neat_for_rig)."""
        return neat_for_rig(self.settings.neat_settings(stage), self.layout,
                            earlier=stage is not None and self._in_earlier_pins(stage))

    def new_population(self, stage: str) -> None:
        """A stage's first population (``self.evolution``): its seed connections added, with the
        weights its tasks ask for."""
        s = self.settings
        self.evolution = Evolution.create(self.stage_config(stage), seed=derive_seed(s.seed, stage, "neat"))
        if s.seed_connections:
            allowed = task_inputs(self.layout, s.stage_task(stage))
            pairs = sorted({p for t in s.stage_seed_tasks(stage) for p in seed_pairs(self.spec, self.layout, t, allowed)},
                           key=lambda p: (p[1], -p[0]))
            add_seed_connections(self.evolution, pairs)
            self._apply_seed_weights(stage, pairs)

    def _apply_seed_weights(self, stage: str, pairs: Sequence[tuple[int, int]]) -> None:
        """Start a fresh population's seed connections from the kinematic reach prior when a task
        whose seeds it has asks for it (``TaskSettings.seed_weights``); report its fit."""
        tasks = [t for t in self.settings.stage_seed_tasks(stage) if t.seed_weights == "kinematic"]
        if not tasks:
            return
        arm = set(match_dofs(self.spec, RIGHT_ARM_OUTPUTS))
        if not any(self.spec.dof_names[o] in arm for _, o in pairs):
            return      # (no seed connection into the right arm, e.g. a user's own seeds: nothing to set)
        prior = reach_prior(self.cm, tasks[0], self.runner.scale.reach, self.layout.inputs)
        index = {n: i for i, n in enumerate(self.layout.inputs)}
        dofs = {n: o for o, n in enumerate(self.spec.dof_names)}
        keys = {(-(index[i] + 1), dofs[d]): w for (i, d), w in prior.weights.items()}
        weights = {k: keys[k] for k in pairs if k in keys}
        set_seed_weights(self.evolution, weights)
        self.reporter.seed_weights_set(stage, kind="kinematic", connections=len(weights),
                                       fit_median_m=round(float(np.median(prior.fit_error)), 4),
                                       fit_max_m=round(float(np.max(prior.fit_error)), 4),
                                       targets=len(prior.fit_error))

    # ------------------------------------------------------------ run
    def run(self) -> Controller:
        s = self.settings
        stages = s.stages()
        started = time.monotonic()
        if self.evolution is None and self.stage_index == 0:
            self.reporter.job_started(modules=[m for m, _ in stages], baseline=s.baseline, seed=s.seed,
                                      population=s.population, rig=self.spec.name)
        while self.stage_index < len(stages):
            stage, generations = stages[self.stage_index]
            task = s.stage_task(stage)
            fmax = fitness_max(task)
            if self.evolution is None:
                self.new_population(stage)
            if self.reporter not in self.evolution.reporters.reporters:    # new, or restored from a checkpoint
                self.evolution.add_reporter(self.reporter)
            fit = self._fitness_function(stage, task)
            while True:
                if self.cancel_requested.is_set():
                    raise Cancelled()
                gen = self.evolution.generation
                at_cap = gen >= generations or (gen > 0 and (self.stop_requested.is_set() or (
                    self.time_limit_s is not None and time.monotonic() - started >= self.time_limit_s)))
                # checked before the next generation runs, from state a checkpoint holds, so a
                # resumed run makes the same checks (and stops at the same generation)
                if at_cap or (s.stop_at_targets and gen > 0 and gen % s.check_every == 0):
                    t0 = time.monotonic()
                    best = self.choose_final(stage, task)
                    check = self.check_target(stage, best) if s.stop_at_targets else None
                    if check is not None:
                        best.history[-1] = {**best.history[-1], "target_check": check}
                        self.reporter.target_checked(stage, gen, check, seconds=time.monotonic() - t0)
                        if not check["met"]:
                            best, check = self._best_checked(stage, best, check, at_cap)
                    if at_cap or check["met"]:
                        break
                stats = self.evolution.run_generation(fit)
                row = {"module": stage, "generation": gen, "best": round(stats["best_fitness"], 6),
                       "mean": round(stats["mean_fitness"], 6), "species": stats["species"],
                       "best_hidden": len(self.final_pool[0].nodes) - self.layout.n_outputs,
                       "best_connections": sum(1 for c in self.final_pool[0].connections.values() if c.enabled)}
                self.history.append(row)
                self.reporter.generation_done(row, generations=generations, fitness_max=fmax,
                                              evaluations=s.population_of(stage) * s.episodes)
                self.save_checkpoint()
            self.frozen.append(best)
            self.best_check = None
            done = {"module": stage, "best": best.history[-1]["best"] if best.history else None,
                    "validation": best.history and best.history[-1].get("validation"), "generations_run": gen}
            if check is not None:
                target = check["target"]
                if "standing_survival" in target:      # the event's line words the floor (events.target_line);
                    target = {**target, "trials": s.validation_trials}   # (not in the controller's stored check)
                done.update(target_met=check["met"], target=target, figures=check["figures"])
                if best.history and "kept" in best.history[-1]:
                    done["kept"] = best.history[-1]["kept"]
            self.reporter.module_done(**done)
            self.stage_index += 1
            self.evolution = None
            self.history = []
            self.final_pool = []
            self.save_checkpoint()
        return self.controller()

    def run_job(self, out: str, save=None) -> tuple[str, Optional[Controller]]:
        """Run to the end and write the controller to ``out`` (with ``save(controller)`` if given);
        the reporter ends the event stream.

        Returns ("done", controller), or ("cancelled", the best controller so far, written to
        ``out``, or None if no generation had finished); any other exception is reported as an
        ``error`` event and raised."""
        save = save or (lambda c: c.save(out))
        try:
            try:
                ctl = self.run()
            except Cancelled:
                self.save_checkpoint()
                partial = self.controller(partial=True)
                if not partial.modules:
                    self.reporter.job_cancelled(None, [])
                    return "cancelled", None
                save(partial)
                self.reporter.job_cancelled(out, partial.module_names())
                return "cancelled", partial
            save(ctl)
            self.reporter.job_done(out, ctl.module_names())
            return "done", ctl
        except Exception as exc:  # the event stream must say why a job died
            self.reporter.job_failed(exc)
            raise

    def check_target(self, stage: str, module: Module) -> dict:
        """Measure a module's choice against its behaviour target on ``validation_trials`` episodes
        whose seeds no selection uses (with the frozen modules on). Returns {met, figures, target}."""
        s = self.settings
        task = module.task
        n = s.validation_trials
        seeds = [derive_seed(s.seed, stage, "validate", i) for i in range(n)]
        net = build_network(self.layout, self.frozen, candidates=[module.genome] * n,
                            candidate_inputs=module.inputs)
        targets = {**DEFAULT_TARGETS, **s.targets}
        if task.name == "posing":
            figures = posing_figures(self.runner, net, task, seeds)
            target = {"posing_rms_rad": targets["posing_rms_rad"]}
        else:
            # standing, and reaching (which must not undo standing): pushed episodes vs PD alone.
            # Reaching is measured first; while it misses, the standing episodes are not run (they
            # cannot make the target met; measured: they were 40 % of a reaching check)
            figures = {}
            target = {"standing_survival": targets["standing_survival"], "margin_se": s.target_margin_se}
            if task.name == "reaching":
                figures.update(reaching_figures(self.runner, net, task, seeds))
                target.update(reach_error_m=targets["reach_error_m"], reach_falls=targets["reach_falls"])
            reach_ok = task.name != "reaching" or target_met(       # the reach part of the target
                "reaching", {**figures, "standing_survival": 1.0}, targets, trials=n, margin_se=s.target_margin_se)
            if reach_ok:
                # reaching must not undo standing: on the very episodes the standing module was
                # checked on (fresh ones would re-draw a survival near 90 % and fail a module that
                # changed nothing there about half the time); a baseline, on episodes of its own.
                # (Until 2026-12-17 reaching's were other episodes: a Mixamo-style rig's PD alone
                # stood 60 % of the standing checks' episodes and 67.5 % of reaching's.)
                standing = next((m for m in self.frozen if m.task.name == "standing"), None)
                stand_task = task if task.name == "standing" else (standing.task if standing else s.task("standing"))
                stand_seeds = [derive_seed(s.seed, standing.name if standing else stage, "validate_standing", i)
                               for i in range(n)]
                figures.update(standing_figures(self.runner, net, stand_task, stand_seeds, pd_baseline=False))
                figures["pd_only_standing_survival"] = self._pd_only_survival(stand_task, stand_seeds)
                if self.frozen:
                    # standing: no worse than the modules before it alone (measured: a retrain's
                    # standing met 90 % on its check while posing alone stood 98.5 % of 200 unseen
                    # episodes); reaching: what "not undo" is measured against where the modules
                    # below stand less than the target (playback.target_met)
                    figures["below_only_standing_survival"] = self._below_only_survival(stand_task, stand_seeds)
        met = target_met(task.name, figures, targets, trials=n, margin_se=s.target_margin_se)
        return {"met": bool(met), "figures": figures, "target": target,
                "generations_run": self.evolution.generation if self.evolution is not None else None}

    def _best_checked(self, stage: str, best: Module, check: dict, at_cap: bool) -> tuple[Module, dict]:
        """The module's choice when ``check`` (of ``best``) missed its target.

        Every check's choice is measured on the same validation episodes, so they compare: the best
        of them so far is kept (in checkpoints too). At the cap, the module ships that best check's
        choice, or, if the modules before it do better alone on those episodes, a module that adds
        nothing (every connection weight 0): a module never ships worse than not having it
        (measured: standing's choice swung 0.45 -> 0.575 -> 0.40 between checks on a Mixamo rig).
        A first module and the baseline have no modules before them: they ship their best check."""
        targets = {**DEFAULT_TARGETS, **self.settings.targets}
        task, gen = best.task, self.evolution.generation
        config = make_neat_config(self.layout.n_inputs, self.layout.n_outputs, best.neat)

        def rank(c: dict) -> tuple:
            return target_rank(task.name, c["figures"], targets)

        if self.best_check is None or rank(check) > rank(self.best_check["check"]):
            self.best_check = {"generation": gen, "check": check, "genome": genome_to_dict(best.genome, config)}
        if not at_cap:
            return best, check
        kept = self.best_check
        if kept["generation"] != gen:
            last = {**best.history[-1], "target_check": kept["check"],
                    "kept": {"generation": kept["generation"], "choice": "best check"}}
            best = dataclasses.replace(best, genome=genome_from_dict(kept["genome"], config),
                                       history=[*best.history[:-1], last])
            check = {**kept["check"], "generations_run": gen}
        if not self.frozen:         # a first module (or the baseline) without weights is PD alone, not a choice
            return best, check
        null = dataclasses.replace(best, genome=copy.deepcopy(best.genome))
        for c in null.genome.connections.values():
            c.weight = 0.0
        t0 = time.monotonic()
        null_check = self.check_target(stage, null)
        self.reporter.target_checked(stage, gen, {**null_check, "choice": "adds nothing"},
                                     seconds=time.monotonic() - t0)
        if rank(null_check) > rank(check):
            null.history = [*best.history[:-1], {**best.history[-1], "target_check": null_check, "kept": {
                "generation": gen, "choice": "adds nothing", "trained_figures": check["figures"]}}]
            return null, null_check
        return best, check

    def _pd_only_survival(self, task: TaskSettings, seeds: Sequence[int]) -> float:
        return self._survival_once("pd", lambda: ZeroNet(self.layout.n_outputs), task, seeds)

    def _below_only_survival(self, task: TaskSettings, seeds: Sequence[int]) -> float:
        """Survival of the frozen modules alone (the module under training adding nothing)."""
        names = tuple(m.name for m in self.frozen)
        return self._survival_once(("below",) + names, lambda: build_network(self.layout, self.frozen,
                                                                           copies=len(seeds)), task, seeds)

    def _survival_once(self, what, make_net, task: TaskSettings, seeds: Sequence[int]) -> float:
        """standing_survival of ``make_net()`` on ``seeds``, measured once: every check of a stage
        uses the same episodes, and what is measured here does not change within it."""
        key = (what, json.dumps(task.to_dict(), sort_keys=True, default=str), tuple(seeds))
        if key not in self._survival_cache:
            self._survival_cache[key] = standing_figures(self.runner, make_net(), task, seeds,
                                                         pd_baseline=False)["standing_survival"]
        return self._survival_cache[key]

    def choose_final(self, stage: str, task: TaskSettings) -> Module:
        """Re-evaluate the top genomes of the last generation on held-out episodes; keep the best."""
        s = self.settings
        best_ever = self.evolution.best_genome
        cands = list(self.final_pool)
        if best_ever is not None and all(c.key != best_ever.key for c in cands):
            cands.append(best_ever)
        seeds = [derive_seed(s.seed, stage, "final", e) for e in range(s.final_episodes)]
        scores = self.evaluate_genomes(cands, task, seeds)
        i = int(np.argmax(scores))
        history = list(self.history)
        if history:
            history[-1] = {**history[-1], "validation": float(scores[i])}
        return Module(name=stage, task=task, genome=cands[i], inputs=task_inputs(self.layout, task),
                      neat=self.neat_settings(stage), history=history)

    def controller(self, partial: bool = False) -> Controller:
        """The controller of the frozen modules (plus, if partial, the current best genome)."""
        modules = list(self.frozen)
        if partial and self.evolution is not None and self.evolution.best_genome is not None:
            stage, _ = self.settings.stages()[self.stage_index]
            task = self.settings.stage_task(stage)
            modules.append(Module(name=stage, task=task, genome=self.evolution.best_genome,
                                  inputs=task_inputs(self.layout, task), neat=self.neat_settings(stage),
                                  history=list(self.history)))
        return Controller(spec=self.spec, sim=self.sim, layout=self.layout, modules=modules, seed=self.settings.seed,
                          baseline=self.settings.baseline, mjcf_sha256=mjcf_hash(self.xml),
                          training=self.settings.to_dict())

    # ------------------------------------------------------------ checkpoints
    def checkpoint_dict(self) -> dict:
        config = make_neat_config(self.layout.n_inputs, self.layout.n_outputs, self.neat_settings())
        return {
            "format": CHECKPOINT_FORMAT,
            "settings": self.settings.to_dict(),
            "sim": self.sim.to_dict(),
            "rig_sha256": self.spec.content_hash(),
            "stage_index": self.stage_index,
            "frozen": [m.to_dict(config) for m in self.frozen],
            "history": self.history,
            "evolution": self.evolution.to_dict() if self.evolution is not None else None,
            "final_pool": [genome_to_dict(g, config) for g in self.final_pool],
            "best_check": self.best_check,
        }

    def save_checkpoint(self) -> Optional[str]:
        if not self.checkpoint_dir:
            return None
        path = os.path.join(self.checkpoint_dir, "checkpoint.json")
        text = json.dumps(self.checkpoint_dict(), allow_nan=False) + "\n"
        gone = [d for d in self._watched_dirs if not os.path.isdir(d)]     # checked just before writing
        if gone:
            raise OSError(f"the folder {gone[-1]} was deleted while training: stopped, nothing more is written")
        try:
            atomic_write_text(path, text)
        except OSError as exc:
            kept = "the previous checkpoint is kept" if os.path.isfile(path) else "no checkpoint was written"
            raise OSError(f"cannot write checkpoint {path}: {exc.strerror or exc} ({kept})") from None
        if self.checkpoint_dir not in self._watched_dirs:
            self._watched_dirs.append(self.checkpoint_dir)
        self.reporter.checkpoint_written(path, self.settings.stages()[min(self.stage_index,
                                         len(self.settings.stages()) - 1)][0])
        return path

    @classmethod
    def resume(cls, spec: RigSpec, checkpoint_dir: str, *, expect: Optional[TrainSettings] = None,
               **kw) -> "Trainer":
        """The trainer of ``checkpoint_dir/checkpoint.json``, ready to continue.

        ``expect``: the settings this run was asked for; if they differ from the
        checkpoint's, a SettingsError names each difference (checkpoint vs now) and
        nothing is resumed. A damaged or foreign checkpoint is a ControllerError, never
        a silent fresh start."""
        path = os.path.join(checkpoint_dir, "checkpoint.json")
        d = load_json_file(path, "checkpoint", MAX_CHECKPOINT_BYTES, ControllerError,
                           lambda text: strict_json_loads(text, "checkpoint", ControllerError))
        if not isinstance(d, dict) or d.get("format") != CHECKPOINT_FORMAT:
            found = d.get("format") if isinstance(d, dict) else None
            raise ControllerError(f"{path}: not a {CHECKPOINT_FORMAT} file (format {found!r})")
        if d.get("rig_sha256") != spec.content_hash():
            raise ControllerError(f"{path}: the checkpoint was made with another rig than {spec.name!r} (its "
                                  f"content hash differs): give the rig it was trained on, or another --resume folder")
        try:
            settings = TrainSettings.from_dict(d["settings"])
        except (KeyError, TypeError, ValueError) as exc:
            raise ControllerError(f"{path}: damaged checkpoint: settings: {exc}") from None
        if expect is not None:
            diffs = settings_differences(settings, expect)
            if diffs:
                raise SettingsError(f"{path}: this checkpoint was made with other settings (checkpoint vs now): "
                                    f"{'; '.join(diffs)}; give the same settings, or another --resume folder")
        try:
            t = cls(spec, settings, checkpoint_dir=checkpoint_dir, sim=SimSettings.from_dict(d["sim"]), **kw)
            t._restore(d)
        except (KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:
            what = f"missing {exc}" if isinstance(exc, KeyError) else str(exc)
            raise ControllerError(f"{path}: damaged checkpoint: {what}") from None
        return t

    def _restore(self, d: dict) -> None:
        """Frozen modules, stage, history, population and final pool from a checkpoint dict."""
        settings = self.settings
        for m in d["frozen"]:
            task = TaskSettings.from_dict(m["task"])
            neat_settings = self.neat_settings(m["name"])
            config = make_neat_config(self.layout.n_inputs, self.layout.n_outputs, neat_settings)
            self.frozen.append(Module(name=m["name"], task=task, genome=genome_from_dict(m["genome"], config),
                                      inputs=m["inputs"], neat=neat_settings, history=m.get("history", [])))
        stage_index = d["stage_index"]
        if not is_int(stage_index) or \
                not 0 <= stage_index <= len(settings.stages()) or len(self.frozen) != stage_index:
            raise ValueError(f"stage_index {stage_index!r} does not fit its {len(self.frozen)} frozen module(s)")
        self.stage_index = stage_index
        self.history = list(d.get("history", []))
        config = make_neat_config(self.layout.n_inputs, self.layout.n_outputs, self.neat_settings())
        if d.get("evolution") is not None:
            stage = settings.stages()[self.stage_index][0]
            self.evolution = Evolution.from_dict(d["evolution"], self.stage_config(stage))
            config = make_neat_config(self.layout.n_inputs, self.layout.n_outputs, self.neat_settings(stage))
        self.final_pool = [genome_from_dict(g, config) for g in d.get("final_pool", [])]
        best_check = d.get("best_check")     # absent in checkpoints from before it existed
        if best_check is not None:
            if not isinstance(best_check, dict) or self.evolution is None:
                raise ValueError("best_check is not a check of the running module")
            genome_from_dict(best_check["genome"], config)         # a damaged genome fails here, not later
            if not (is_int(best_check["generation"]) and isinstance(best_check["check"], dict)
                    and isinstance(best_check["check"].get("figures"), dict)):
                raise ValueError("best_check: damaged")
        self.best_check = best_check


def local_fitness(runner: EpisodeRunner, frozen: Sequence[Module], genomes: list, task: TaskSettings,
                  seeds: Sequence[int], cancel: Optional[threading.Event] = None) -> np.ndarray:
    """The evaluation every backend must reproduce: each genome with the frozen modules
    (:func:`..control.controller.build_network`), one lock-stepped episode per seed
    (``make_schedule(task, hz, seed)``) on ``runner``, mean fitness, shape (len(genomes),).

    A genome's fitness does not depend on which other genomes share its batch (bitwise),
    so chunks may go anywhere (the Ray worker calls this on its own runner)."""
    net = build_network(runner.layout, frozen, candidates=genomes,
                        candidate_inputs=task_inputs(runner.layout, task))
    total = np.zeros(len(genomes))
    for sd in seeds:
        if cancel is not None and cancel.is_set():
            raise Cancelled()
        sched = make_schedule(task, runner.control_hz, sd)
        total += runner.run(net, len(genomes), task, sched, cancel=cancel).fitness
    return total / len(seeds)


def install_stop_handlers(trainer: Trainer, watch_stdin: bool = False) -> None:
    """SIGTERM / SIGINT (and stdin closing, if watched) ask the trainer to stop cleanly."""

    def stop(signum, frame):
        trainer.cancel_requested.set()

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    if watch_stdin:
        # the parent is gone: ask the trainer to stop, give it a few seconds to checkpoint, then go
        on_stdin_closed(trainer.cancel_requested.set, grace_seconds=30.0)


def on_file_created(path: str, then, poll_seconds: float = 0.5) -> None:
    """When ``path`` exists, call ``then()`` once. A daemon thread; returns at once."""
    def watch():
        while not os.path.exists(path):
            time.sleep(poll_seconds)
        then()

    threading.Thread(target=watch, daemon=True).start()


def on_stdin_closed(then, grace_seconds: float = 0.0) -> None:
    """When stdin closes (the parent that holds its other end, e.g. Blender, is gone), call ``then()``,
    wait ``grace_seconds`` and exit with code 3. A daemon thread; returns at once."""
    def watch():
        try:
            while sys.stdin.read(4096):
                pass
        except (OSError, ValueError):
            pass
        then()
        time.sleep(grace_seconds)
        os._exit(3)

    threading.Thread(target=watch, daemon=True).start()
