"""Evolution end to end on tiny budgets: improvement, reproducibility, resume, playback, bad files, CLI."""

import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from blender_hierneat.sim.control.controller import Controller
from blender_hierneat.sim.training.events import EventLog, read_events
from blender_hierneat.sim.neat.genome import ControllerError
from blender_hierneat.sim.control.controller import build_network
from blender_hierneat.sim.control.playback import PlaybackRequest, ZeroNet, evaluate_controller, play
from blender_hierneat.sim.physics.episodes import EpisodeRunner
from blender_hierneat.sim.rig.spec import RigSpec
from blender_hierneat.sim.physics.tasks import make_schedule
from blender_hierneat.sim.training.trainer import Trainer, TrainSettings
from conftest import DEFAULT_RIG, ROOT


@pytest.fixture(scope="module")
def spec():
    return RigSpec.load(DEFAULT_RIG)


def tiny(modules=("posing", "standing"), gens=2, **kw):
    tasks = {"standing": {**__import__("blender_hierneat.sim.physics.tasks", fromlist=["x"]).default_task("standing").to_dict(),
                          "seconds": 2.0}}
    kw.setdefault("validation_trials", 3)
    return TrainSettings(modules=list(modules), population=12, generations={m: gens for m in modules},
                         final_candidates=2, final_episodes=2, tasks=tasks, **kw)


def plain():
    """tiny() without target checks: with 3 validation episodes of 2 s the standing module that adds
    nothing can win the cap's check (see _best_checked), and the tests of ``trained`` need a
    standing module that acts."""
    return tiny(stop_at_targets=False)


@pytest.fixture(scope="module")
def trained(spec, tmp_path_factory):
    d = tmp_path_factory.mktemp("run")
    t = Trainer(spec, plain(), workers=1, events=EventLog(str(d / "events.jsonl"), progress=False),
                checkpoint_dir=str(d / "ck"))
    ctl = t.run()
    path = d / "controller.json"
    ctl.save(str(path))
    return t, ctl, path, d


def test_short_run_improves_fitness(spec):
    t = Trainer(spec, TrainSettings(modules=["posing"], population=24, generations={"posing": 6},
                                    final_candidates=2, final_episodes=1), workers=1)
    t.run()
    best = [row["best"] for row in t.frozen[0].history]
    assert best[-1] > best[0]
    assert all(b2 >= b1 - 1e-9 for b1, b2 in zip(best, best[1:]))  # elitism, deterministic task


def test_events_stream(trained):
    t, ctl, path, d = trained
    events, _ = read_events(str(d / "events.jsonl"))
    types = [e["type"] for e in events]
    assert types[0] == "start"
    gens = [e for e in events if e["type"] == "generation"]
    assert [(e["module"], e["generation"]) for e in gens] == [("posing", 0), ("posing", 1), ("standing", 0),
                                                              ("standing", 1)]
    for e in gens:
        assert {"best", "mean", "species", "evaluations", "seconds", "fitness_max"} <= set(e)
    assert [e["module"] for e in events if e["type"] == "module_done"] == ["posing", "standing"]


def test_same_controller_with_1_and_2_workers(spec, trained):
    _, ctl1, _, _ = trained
    ctl2 = Trainer(spec, plain(), workers=2).run()
    assert ctl1.to_json() == ctl2.to_json()


def test_resume_continues_exactly(spec, trained, tmp_path):
    _, straight, _, _ = trained

    class StopAfter(EventLog):
        def emit(self, type_, **f):
            ev = super().emit(type_, **f)
            if type_ == "generation" and f["module"] == "standing" and f["generation"] == 0:
                trainer.cancel_requested.set()
            return ev

    from blender_hierneat.sim.training.trainer import Cancelled

    trainer = Trainer(spec, plain(), workers=1, events=StopAfter(progress=False), checkpoint_dir=str(tmp_path))
    with pytest.raises(Cancelled):
        trainer.run()
    resumed = Trainer.resume(spec, str(tmp_path), workers=2)
    assert resumed.stage_index == 1 and resumed.evolution.generation == 1
    assert resumed.run().to_json() == straight.to_json()


@pytest.fixture(scope="module")
def stopped_early(spec, tmp_path_factory):
    """Posing's target loosened so that it is met at the first check (generation 2 of a cap of 6)."""
    d = tmp_path_factory.mktemp("early")
    settings = tiny(gens=6, check_every=2, targets={"posing_rms_rad": 0.5})
    settings.generations["standing"] = 1
    t = Trainer(spec, settings, workers=1, events=EventLog(str(d / "events.jsonl"), progress=False))
    return settings, t.run(), d


def test_a_module_stops_when_it_meets_its_target(stopped_early):
    settings, ctl, d = stopped_early
    posing = ctl.modules[0]
    assert len(posing.history) == 2 < settings.generations["posing"]
    check = posing.history[-1]["target_check"]
    assert check["met"] and check["figures"]["posing_rms_rad"] <= 0.5
    events, _ = read_events(str(d / "events.jsonl"))
    done = [e for e in events if e["type"] == "module_done"]
    assert done[0]["module"] == "posing" and done[0]["target_met"] and done[0]["generations_run"] == 2
    # standing ran its whole (1-generation) cap and says whether it met its target
    assert done[1]["generations_run"] == 1 and isinstance(done[1]["target_met"], bool)
    from blender_hierneat.sim.training.events import target_line

    assert target_line(done[0]).startswith("posing: target met at generation 2 (posing_rms_rad ")


def test_an_early_stop_is_the_same_with_2_workers_and_resumed(spec, stopped_early, tmp_path):
    settings, straight, _ = stopped_early
    assert Trainer(spec, TrainSettings.from_dict(settings.to_dict()), workers=2).run().to_json() == straight.to_json()

    class StopAfter(EventLog):
        def emit(self, type_, **f):
            ev = super().emit(type_, **f)
            if type_ == "generation" and f["module"] == "posing" and f["generation"] == 1:
                trainer.cancel_requested.set()     # cancelled just before the check that stops posing
            return ev

    from blender_hierneat.sim.training.trainer import Cancelled

    trainer = Trainer(spec, TrainSettings.from_dict(settings.to_dict()), workers=1,
                      events=StopAfter(progress=False), checkpoint_dir=str(tmp_path))
    with pytest.raises(Cancelled):
        trainer.run()
    resumed = Trainer.resume(spec, str(tmp_path), workers=2)
    assert resumed.stage_index == 0 and resumed.evolution.generation == 2
    assert resumed.run().to_json() == straight.to_json()


@pytest.fixture(scope="module")
def missed(spec, tmp_path_factory):
    """Posing alone with a target it cannot meet (RMS 0): checks at generations 2 and 4, the cap at 6."""
    d = tmp_path_factory.mktemp("missed")
    settings = tiny(modules=("posing",), gens=6, check_every=2, targets={"posing_rms_rad": 0.0})
    t = Trainer(spec, settings, workers=1, events=EventLog(str(d / "events.jsonl"), progress=False))
    return settings, t.run(), read_events(str(d / "events.jsonl"))[0]


def test_a_missed_target_ships_the_best_checked_choice(missed):
    settings, ctl, events = missed
    checks = [e for e in events if e["type"] == "target_check"]
    regular = [e for e in checks if "choice" not in e]
    assert [e["generation"] for e in regular] == [2, 4, 6]
    assert not [e for e in checks if "choice" in e]       # a first module is never "adds nothing" (PD alone)
    assert not any(e["met"] for e in checks)
    rms = {e["generation"]: e["figures"]["posing_rms_rad"] for e in regular}
    best = min(rms.values())
    best_gen = min(g for g in rms if rms[g] == best)        # ties: the earliest best is kept
    (done,) = [e for e in events if e["type"] == "module_done"]
    posing = ctl.modules[0]
    shipped = posing.history[-1]["target_check"]["figures"]["posing_rms_rad"]
    assert done["figures"]["posing_rms_rad"] == shipped == best
    assert done["generations_run"] == 6 and len(posing.history) == 6
    from blender_hierneat.sim.training.events import target_line

    if best_gen != 6:
        assert done["kept"] == {"generation": best_gen, "choice": "best check"}
        assert f"kept generation {best_gen}'s choice" in target_line(done)
    else:
        assert "kept" not in done


def test_a_missed_target_is_the_same_resumed_after_a_check(spec, missed, tmp_path):
    settings, straight, _ = missed

    class StopAfter(EventLog):
        def emit(self, type_, **f):
            ev = super().emit(type_, **f)
            if type_ == "generation" and f["generation"] == 3:
                trainer.cancel_requested.set()     # after the check at 2: its best choice is in the checkpoint
            return ev

    from blender_hierneat.sim.training.trainer import Cancelled

    trainer = Trainer(spec, TrainSettings.from_dict(settings.to_dict()), workers=1,
                      events=StopAfter(progress=False), checkpoint_dir=str(tmp_path))
    with pytest.raises(Cancelled):
        trainer.run()
    saved = json.loads((tmp_path / "checkpoint.json").read_text())
    assert saved["best_check"]["generation"] == 2 and saved["evolution"] is not None
    resumed = Trainer.resume(spec, str(tmp_path), workers=2)
    assert resumed.best_check == saved["best_check"]
    assert resumed.run().to_json() == straight.to_json()


class FakedStandingChecks(Trainer):
    """Standing's checks say ``survival(generation, null)`` (null: the check of the module with every
    weight 0, the second check of the cap's generation; a trained choice may have every weight 0 too,
    since standing starts from weight-0 seeds); the genome of each checked choice is recorded."""
    survival = None

    def check_target(self, stage, module):
        check = super().check_target(stage, module)
        if stage == "standing":
            gen = self.evolution.generation
            null = gen in self.checked
            if not null:
                self.checked[gen] = json.dumps(module.to_dict(self.config_of(module))["genome"], sort_keys=True)
            check = {**check, "met": False,
                     "figures": {**check["figures"], "standing_survival": type(self).survival(gen, null)}}
        return check

    def config_of(self, module):
        from blender_hierneat.sim.neat.genome import make_neat_config

        return make_neat_config(self.layout.n_inputs, self.layout.n_outputs, module.neat)


def faked_run(spec, tmp_path, survival):
    cls = type("Faked", (FakedStandingChecks,), {"survival": staticmethod(survival)})
    events_path = tmp_path / "events.jsonl"
    t = cls(spec, tiny(gens=3, check_every=1), workers=1, events=EventLog(str(events_path), progress=False))
    t.checked = {}
    ctl = t.run()
    events, _ = read_events(str(events_path))
    return t, ctl, [e for e in events if e["type"] == "module_done"][1]


def test_a_module_that_does_worse_than_none_ships_adding_nothing(spec, tmp_path):
    """Faked checks: the hierarchy without standing survives more often on the validation episodes
    than every trained choice. Standing ships with every weight 0, adds exactly 0 to the hierarchy's
    outputs, and the module_done event and its line say so."""
    t, ctl, done = faked_run(spec, tmp_path, lambda gen, null: 0.9 if null else 0.5 - 0.01 * gen)
    standing = ctl.modules[1]
    assert standing.genome.connections and all(c.weight == 0.0 for c in standing.genome.connections.values())
    assert done["kept"]["choice"] == "adds nothing" and done["figures"]["standing_survival"] == 0.9
    assert done["kept"]["trained_figures"]["standing_survival"] == 0.49     # the best check, generation 1
    from blender_hierneat.sim.training.events import target_line

    assert "it ships adding nothing" in target_line(done)
    # the event carries the check's trials (its line words reaching's floor from them); the
    # controller's stored checks do not, so a controller's bytes do not depend on the event's wording
    assert done["target"]["trials"] == t.settings.validation_trials
    assert all("trials" not in row["target_check"]["target"] for m in ctl.modules for row in m.history
               if "target_check" in row)
    x = np.random.default_rng(0).normal(size=(3, ctl.layout.n_inputs))
    on = build_network(ctl.layout, ctl.modules, copies=3).activate(x)
    off = build_network(ctl.layout, ctl.modules, enabled=[True, False], copies=3).activate(x)
    assert np.array_equal(on, off) and np.any(on != 0.0)


def test_a_missed_target_ships_the_best_check_not_the_last(spec, tmp_path):
    """Faked checks: standing's choice at generation 1 validates best (0.6; 0.5 at 2 and 3, the
    module without weights 0.1). That genome (not the cap's, another one) ships, and the event
    names its generation."""
    t, ctl, done = faked_run(spec, tmp_path, lambda gen, null: 0.1 if null else (0.6 if gen == 1 else 0.5))
    assert sorted(t.checked) == [1, 2, 3] and t.checked[1] != t.checked[3]
    standing = ctl.modules[1]
    assert json.dumps(standing.to_dict(t.config_of(standing))["genome"], sort_keys=True) == t.checked[1]
    assert done["kept"] == {"generation": 1, "choice": "best check"} and done["figures"]["standing_survival"] == 0.6
    assert standing.history[-1]["target_check"]["figures"]["standing_survival"] == 0.6 and len(standing.history) == 3


def test_controller_round_trip_and_bitwise_playback(trained):
    t, ctl, path, _ = trained
    loaded = Controller.load(str(path))
    assert loaded.to_json() == ctl.to_json()
    # the final standing genome scored in training inside a batch with other genomes ...
    task = t.settings.stage_task("standing")
    g = ctl.modules[-1].genome
    others = [m.genome for m in ctl.modules[:1]]  # any differently shaped genomes
    t.frozen = ctl.modules[:-1]
    sched = make_schedule(task, t.sim.control_hz, seed=99)
    net = build_network(t.layout, t.frozen, candidates=[others[0], g, others[0]],
                        candidate_inputs=ctl.modules[-1].inputs)
    in_batch = t.runner.run(net, 3, task, sched)
    # ... and the loaded controller, alone, on the same episode
    from blender_hierneat.sim.physics.episodes import EpisodeRunner

    runner = EpisodeRunner(loaded.compiled_model(), loaded.layout, nthread=1)
    alone = runner.run(build_network(loaded.layout, loaded.modules), 1, task, sched)
    assert alone.fitness[0].tobytes() == in_batch.fitness[1].tobytes()
    assert alone.survived[0] == in_batch.survived[1]


def test_empty_new_module_changes_nothing(trained):
    import copy

    t, ctl, _, _ = trained
    task = t.settings.stage_task("standing")
    sched = make_schedule(task, t.sim.control_hz, seed=5)
    frozen_only = t.runner.run(build_network(t.layout, ctl.modules), 1, task, sched, record=True)
    empty = copy.deepcopy(ctl.modules[0].genome)
    empty.connections.clear()
    for k in [k for k in empty.nodes if k >= t.layout.n_outputs]:
        del empty.nodes[k]
    net = build_network(t.layout, ctl.modules, candidates=[empty], candidate_inputs=ctl.modules[-1].inputs)
    with_empty = t.runner.run(net, 1, task, sched, record=True)
    assert frozen_only.record["qpos"].tobytes() == with_empty.record["qpos"].tobytes()
    assert frozen_only.fitness.tobytes() == with_empty.fitness.tobytes()


def test_modules_switch_off_at_playback(trained):
    """A module switched off contributes nothing: "posing only" plays bit for bit what a
    controller holding only the posing module plays, and "none" what PD alone plays."""
    from dataclasses import replace

    _, ctl, _, _ = trained
    req = PlaybackRequest(pushes=True, seed=1, seconds=2.0, fps=25)
    on, _ = play(ctl, req)
    off, _ = play(ctl, replace(req, modules=("posing",)))
    none, res_none = play(ctl, replace(req, modules=()))
    assert on.frame_count == off.frame_count == none.frame_count == 50
    posing_only, _ = play(replace(ctl, modules=ctl.modules[:1]), req)
    assert off.to_json() == posing_only.to_json()
    _, task, sched = req.episode(ctl)
    runner = EpisodeRunner(ctl.compiled_model(), ctl.layout, nthread=1)
    pd_alone = runner.run(ZeroNet(ctl.layout.n_outputs), 1, task, sched, record=True, terminate=False)
    assert res_none.record["qpos"].tobytes() == pd_alone.record["qpos"].tobytes()
    assert not np.array_equal(on.rotations["upper_arm_r"], off.rotations["upper_arm_r"])   # standing acts
    assert not np.array_equal(off.rotations["upper_arm_r"], none.rotations["upper_arm_r"])  # posing acts
    with pytest.raises(ControllerError, match="unknown module"):
        play(ctl, replace(req, modules=("dancing",), seconds=1.0))


def test_modules_are_switched_by_their_task_not_their_name(trained):
    from dataclasses import replace

    _, ctl, _, _ = trained
    assert [m.task.name for m in ctl.modules] == ["posing", "standing"]
    assert ctl.enabled_flags(["standing", "reaching"]) == [False, True]      # no reaching module: nothing more
    renamed = replace(ctl, modules=[replace(m, name=f"baseline_{m.name}") for m in ctl.modules])
    assert renamed.enabled_flags(["posing"]) == [True, False]
    assert renamed.enabled_flags(["baseline_standing"]) == [False, True]
    assert renamed.enabled_flags(None) == [True, True]


def test_evaluate_reports_the_figures(trained):
    """Each figure is what its docstring says, re-measured here episode by episode."""
    from dataclasses import replace

    from blender_hierneat.sim.control.playback import controller_network
    from blender_hierneat.sim.physics.tasks import PushSettings, ReachSettings, default_task

    _, ctl, _, _ = trained
    trials, seed = 3, 12345
    out = evaluate_controller(ctl, trials=trials, seed=seed, standing_seconds=2.0, reach_cycles=1)
    runner = EpisodeRunner(ctl.compiled_model(), ctl.layout, nthread=1)
    hz, net = ctl.sim.control_hz, controller_network(ctl)
    seeds = [seed + 1000 * i for i in range(trials)]
    posing = ctl.modules[0].task
    rms = [runner.run(net, 1, posing, make_schedule(posing, hz, s), terminate=False).pose_rms_end[0] for s in seeds]
    assert out["posing_rms_rad"] == round(float(np.median(rms)), 5)            # median RMS at the end
    standing = replace(ctl.modules[1].task, pushes=ctl.modules[1].task.pushes or PushSettings())
    upright = [runner.run(net, 1, standing, make_schedule(standing, hz, s + 1, seconds=2.0)).failure[0] == 0
               for s in seeds]
    alone = [runner.run(ZeroNet(ctl.layout.n_outputs), 1, standing,
                        make_schedule(standing, hz, s + 1, seconds=2.0)).failure[0] == 0 for s in seeds]
    assert out["standing_survival"] == round(float(np.mean(upright)), 4)       # pushed episodes without a fall
    assert out["pd_only_standing_survival"] == round(float(np.mean(alone)), 4)
    reaching = default_task("reaching")                                         # this controller has none
    r = reaching.reach or ReachSettings()
    reach_s = r.first_phase_seconds + r.reach_seconds + r.return_seconds
    res = [runner.run(net, 1, reaching, make_schedule(reaching, hz, s + 2, seconds=reach_s)) for s in seeds]
    ends = [e for x in res for e in x.reach_end_errors[0]]
    assert out["reach_cycles_completed"] == len(ends)
    assert out["reach_error_m"] == (round(float(np.median(ends)), 4) if ends else None)
    assert out["reach_falls"] == sum(int(x.failure[0] != 0) for x in res)


def _bad(path, tmp_path, fn):
    d = json.loads(open(path).read())
    fn(d)
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(d))
    return p


def _genome(d, i=-1):
    return d["modules"][i]["genome"]


BAD_CONTROLLERS = {
    "nan weight": (lambda d: _genome(d)["connections"][0].__setitem__("weight", float("nan")), "NaN|not finite|finite"),
    "unknown activation": (lambda d: _genome(d)["nodes"].append({**_genome(d)["nodes"][0], "key": 9999,
                                                                   "activation": "wobble"}), "wobble"),
    "dangling": (lambda d: _genome(d)["connections"].append({**_genome(d)["connections"][0], "in": 777777,
                                                             "innovation": 99999}), "dangling|777777"),
    "wrong layout": (lambda d: d["layout"]["inputs"].pop(), "layout"),
    "wrong format": (lambda d: d.__setitem__("format", "hierneat-controller/0"), "unsupported controller format"),
    "unknown module input": (lambda d: d["modules"][0]["inputs"].append("sixth_sense"), "inputs"),
    "bad seed": (lambda d: d.__setitem__("seed", "one"), "seed"),
}


@pytest.mark.parametrize("case", sorted(BAD_CONTROLLERS))
def test_bad_controller_files_are_rejected(trained, tmp_path, case):
    _, _, path, _ = trained
    fn, pattern = BAD_CONTROLLERS[case]
    with pytest.raises(ControllerError, match=pattern):
        Controller.load(str(_bad(path, tmp_path, fn)))


def _written_before_hand_error_sum(d):
    """The same controller as a version before the hand_error_sum inputs would have written it."""
    from blender_hierneat.sim.physics.layout import INPUTS_ADDED_LAST

    d["layout"]["inputs"] = [n for n in d["layout"]["inputs"] if n not in INPUTS_ADDED_LAST]
    n = len(d["layout"]["inputs"])
    for m in d["modules"]:
        m["genome"]["num_inputs"] = n
        # connections from the new inputs (random initial ones: masked, as no module reads them)
        m["genome"]["connections"] = [c for c in m["genome"]["connections"] if c["in"] >= -n]


def test_a_controller_written_before_hand_error_sum_loads_as_the_same_controller(trained, tmp_path):
    _, ctl, path, _ = trained
    old = _bad(path, tmp_path, _written_before_hand_error_sum)
    loaded = Controller.load(str(old))
    assert loaded.layout == ctl.layout
    assert [m.inputs for m in loaded.modules] == [m.inputs for m in ctl.modules]
    x = np.random.default_rng(2).normal(size=(5, ctl.layout.n_inputs))
    assert build_network(loaded.layout, loaded.modules, copies=5).activate(x).tobytes() == \
        build_network(ctl.layout, ctl.modules, copies=5).activate(x).tobytes()
    assert Controller.from_json(loaded.to_json()).to_json() == loaded.to_json()   # saved in today's layout
    n_old = len(json.loads(old.read_text())["layout"]["inputs"])
    # but nothing of it may read an input its layout did not have
    def reads_new_input(d):
        _written_before_hand_error_sum(d)
        d["modules"][0]["inputs"].append("hand_error_sum:x")

    def connects_new_input(d):
        _written_before_hand_error_sum(d)
        _genome(d, 0)["connections"].append({**_genome(d, 0)["connections"][0], "in": -(n_old + 1),
                                             "innovation": 99999})

    with pytest.raises(ControllerError, match="inputs must be names"):
        Controller.load(str(_bad(path, tmp_path, reads_new_input)))
    with pytest.raises(ControllerError, match="dangling|input|layout"):
        Controller.load(str(_bad(path, tmp_path, connects_new_input)))


def test_only_a_module_that_reads_the_inputs_added_last_has_pins_for_them(spec):
    """Posing and standing evolve in the earlier layout's pins (as before the hand-error sum), so
    adding reach inputs reshuffles no other module's random connections; reaching has them all."""
    from blender_hierneat.sim.physics.layout import INPUTS_ADDED_LAST, earlier_inputs

    t = Trainer(spec, tiny(modules=("posing", "standing", "reaching")), workers=1)
    n_early = len(earlier_inputs(t.layout))
    assert n_early == t.layout.n_inputs - len(INPUTS_ADDED_LAST)
    for stage, pins in (("posing", n_early), ("standing", n_early), ("reaching", t.layout.n_inputs)):
        gc = t.stage_config(stage).genome_config
        assert gc.num_inputs == pins
        assert sorted(gc.input_keys) == list(range(-pins, 0))      # what mutations draw new inputs from
    base = Trainer(spec, tiny(modules=("reaching",), baseline=True), workers=1)
    assert base.stage_config(base.settings.stages()[0][0]).genome_config.num_inputs == base.layout.n_inputs


def test_cyclic_and_truncated_and_oversized_controllers(trained, tmp_path):
    _, ctl, path, _ = trained
    d = json.loads(open(path).read())
    g = _genome(d)
    hidden = 5000
    g["nodes"].append({**g["nodes"][0], "key": hidden, "activation": "tanh"})
    g["connections"] += [{"in": 0, "out": hidden, "weight": 1.0, "enabled": True, "innovation": 90001},
                         {"in": hidden, "out": 0, "weight": 1.0, "enabled": True, "innovation": 90002}]
    p = tmp_path / "cyc.json"
    p.write_text(json.dumps(d))
    with pytest.raises(ControllerError):
        Controller.load(str(p))
    text = open(path).read()
    p.write_text(text[: len(text) // 3])
    with pytest.raises(ControllerError, match="truncated|invalid|JSON"):
        Controller.load(str(p))
    from blender_hierneat.sim.control import controller as cmod

    old = cmod.MAX_CONTROLLER_BYTES
    cmod.MAX_CONTROLLER_BYTES = 1000
    try:
        with pytest.raises(ControllerError, match="larger than"):
            Controller.load(str(path))
    finally:
        cmod.MAX_CONTROLLER_BYTES = old


def test_bad_checkpoint_is_rejected(spec, trained, tmp_path):
    _, _, _, d = trained
    text = open(d / "ck" / "checkpoint.json").read()
    (tmp_path / "checkpoint.json").write_text(text[:5000])
    with pytest.raises(ControllerError):
        Trainer.resume(spec, str(tmp_path))
    (tmp_path / "checkpoint.json").write_text(json.dumps({"format": "pickle-me"}))
    with pytest.raises(ControllerError, match="not a hierneat-checkpoint/1"):
        Trainer.resume(spec, str(tmp_path))


def _cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "blender_hierneat.sim", *args], cwd=ROOT, capture_output=True,
                          text=True, **kw)


def test_cli_rejects_a_bad_seed_and_unknown_module(tmp_path):
    r = _cli("train", "--seed", "abc", "--out", str(tmp_path / "c.json"))
    assert r.returncode == 2 and "seed must be a whole number" in r.stderr
    r = _cli("train", "--modules", "posing,flying", "--out", str(tmp_path / "c.json"))
    assert r.returncode == 2 and "unknown module 'flying'" in r.stderr
    assert not (tmp_path / "c.json").exists()


def test_cli_sigterm_writes_checkpoint_and_best_so_far(tmp_path):
    out = tmp_path / "c.json"
    events = tmp_path / "ev.jsonl"
    p = subprocess.Popen([sys.executable, "-m", "blender_hierneat.sim", "train", "--modules", "posing",
                          "--population", "12", "--generations", "200", "--out", str(out), "--events", str(events),
                          "--resume", str(tmp_path / "ck"), "--quiet", "--workers", "1"], cwd=ROOT,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.time() + 120
        while time.time() < deadline:
            if events.exists() and '"generation"' in events.read_text():
                break
            time.sleep(0.2)
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 130, err
    assert Controller.load(str(out)).module_names() == ["posing"]
    assert (tmp_path / "ck" / "checkpoint.json").exists()
    evs, _ = read_events(str(events))
    assert evs[-1]["type"] == "cancelled"


def test_row_sums_do_not_depend_on_the_batch():
    from blender_hierneat.sim.physics.episodes import row_sums

    rng = np.random.default_rng(3)
    a = rng.normal(size=(7, 31)) * 10.0 ** rng.integers(-8, 8, size=(7, 31))
    together = row_sums(a)
    for i in range(len(a)):
        assert row_sums(a[i:i + 1])[0].tobytes() == together[i].tobytes()


def test_a_diverging_or_nan_individual_fails_with_fitness_zero_and_the_others_go_on(trained):
    from blender_hierneat.sim.physics.episodes import FAIL_DIVERGED

    t, ctl, _, _ = trained
    good = build_network(t.layout, ctl.modules)

    class HalfNaN:
        """Individuals 0 and 2 command NaN targets; 1 and 3 play the trained controller."""

        def activate(self, x):
            y = np.repeat(good.activate(x[:1]), len(x), axis=0)
            y[::2] = np.nan
            return y

    task = t.settings.stage_task("standing")
    res = t.runner.run(HalfNaN(), 4, task, make_schedule(task, t.sim.control_hz, seed=1))
    assert list(res.failure[::2]) == [FAIL_DIVERGED] * 2
    assert np.all(res.fitness[::2] == 0.0)
    assert np.all(res.fitness[1::2] > 0.0) and np.all(np.isfinite(res.fitness))
    assert res.survived[1] == res.survived[3] > res.survived[0]


def test_a_standing_module_worse_than_the_modules_before_it_alone_misses_its_target():
    from blender_hierneat.sim.control.playback import target_met

    figs = {"standing_survival": 0.95, "pd_only_standing_survival": 0.5}
    assert target_met("standing", figs, trials=40, margin_se=1.0)
    assert target_met("standing", {**figs, "below_only_standing_survival": 0.95}, trials=40, margin_se=1.0)
    assert not target_met("standing", {**figs, "below_only_standing_survival": 0.975}, trials=40, margin_se=1.0)


def test_a_standing_check_measures_the_modules_before_it_alone_on_its_episodes():
    """below_only_standing_survival is the frozen posing module's survival (PD under it) on the very
    validation episodes the check uses, measured once per stage."""
    from blender_hierneat.sim.control.playback import standing_figures
    from blender_hierneat.sim.training.trainer import derive_seed

    ctl = Controller.load(f"{ROOT}/blender_hierneat/rigs/humanoid16_controller.json")
    posing, standing = ctl.modules[:2]
    tr = Trainer(ctl.spec, TrainSettings(seed=5, modules=["posing", "standing"], validation_trials=4), workers=1)
    tr.frozen = [posing]
    figs = tr.check_target("standing", standing)["figures"]
    seeds = [derive_seed(5, "standing", "validate_standing", i) for i in range(4)]
    alone = standing_figures(tr.runner, build_network(ctl.layout, [posing], copies=4), standing.task, seeds,
                             pd_baseline=False)["standing_survival"]
    assert figs["below_only_standing_survival"] == alone
    runs = []
    real = tr.runner.run
    tr.runner.run = lambda *a, **k: runs.append(1) or real(*a, **k)
    assert tr.check_target("standing", standing)["figures"] == figs
    assert len(runs) == 1       # only the module itself: PD alone and the modules below are cached


def test_reaching_is_checked_for_standing_on_the_episodes_standing_was_checked_on(monkeypatch):
    """"Reaching must not undo standing" compares like with like: the reaching check's pushed
    episodes are the standing check's (until 2026-12-17 they were other ones: on a Mixamo-style rig
    PD alone stood 60 % of the one set and 67.5 % of the other)."""
    from blender_hierneat.sim.training import trainer as trainer_module

    ctl = Controller.load(f"{ROOT}/blender_hierneat/rigs/humanoid16_controller.json")
    posing, standing, reaching = ctl.modules
    tr = Trainer(ctl.spec, TrainSettings(seed=5, validation_trials=3), workers=1)
    seen = []
    real = trainer_module.standing_figures
    monkeypatch.setattr(trainer_module, "standing_figures",
                        lambda runner, net, task, seeds, **k: seen.append(list(seeds)) or real(runner, net, task, seeds, **k))
    tr.frozen = [posing]
    tr.check_target("standing", standing)
    tr.frozen = [posing, standing]
    check = tr.check_target("reaching", reaching)
    assert "standing_survival" in check["figures"]          # the reach part passed, so standing was measured
    assert seen and all(s == seen[0] for s in seen)
    assert check["figures"]["below_only_standing_survival"] is not None


def test_reaching_on_a_rig_whose_modules_below_stand_less_than_the_target_is_held_to_what_they_do():
    from blender_hierneat.sim.control.playback import target_met

    figs = {"reach_error_m": 0.005, "reach_error_se_m": 0.001, "reach_falls": 0, "standing_survival": 0.8}
    assert not target_met("reaching", figs, trials=40, margin_se=1.0)      # below the 90 % target
    assert target_met("reaching", {**figs, "below_only_standing_survival": 0.825}, trials=40, margin_se=1.0)
    assert not target_met("reaching", {**figs, "below_only_standing_survival": 0.85}, trials=40, margin_se=1.0)
    # where they meet the target, the target stays the bar
    assert not target_met("reaching", {**figs, "standing_survival": 0.875, "below_only_standing_survival": 0.95},
                          trials=40, margin_se=1.0)
    assert target_met("reaching", {**figs, "standing_survival": 0.9, "below_only_standing_survival": 0.95},
                      trials=40, margin_se=1.0)
    # and its line says so, instead of "0.8 >= 0.9" next to "target met"
    from blender_hierneat.sim.training.events import target_line
    ev = {"module": "reaching", "target_met": True, "generations_run": 5,
          "figures": {**figs, "below_only_standing_survival": 0.825},
          "target": {"standing_survival": 0.9, "margin_se": 1.0, "reach_error_m": 0.025, "reach_falls": 0}}
    assert "standing_survival 0.8 >= 0.9 or no worse than the modules before it alone, less one episode" in target_line(ev)
    # with the trials in the event (since 2026-12-17), the line names the floor itself ...
    ev["target"]["trials"] = 40
    assert "standing_survival 0.8 >= 0.8 (no worse than the modules before it alone, less one episode)" \
        in target_line(ev)
    # ... also where the modules below stand just above the target, 90 % to 92.5 %: 0.875, not ">= 0.9"
    ev["figures"].update(standing_survival=0.875, below_only_standing_survival=0.9)
    assert target_met("reaching", ev["figures"], trials=40, margin_se=1.0)
    assert "standing_survival 0.875 >= 0.875 (no worse than" in target_line(ev)
    # and where they stand well above it, the target is the bar, worded plainly
    ev["figures"].update(standing_survival=0.9, below_only_standing_survival=0.975)
    assert "standing_survival 0.9 >= 0.9," in target_line(ev) and "no worse than" not in target_line(ev)
