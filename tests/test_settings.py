"""The one settings merge and the one TrainRequest builder: deep, validated, the same for the CLI,
the panel's request (worker command) and job.json; resume checks the request against the checkpoint."""

import json
import math
import os
import subprocess
import sys

import pytest

from blender_hierneat.sim.cli import build_parser
from blender_hierneat.sim.control.controller import Controller
from blender_hierneat.sim.physics.tasks import default_task
from blender_hierneat.sim.rig.spec import RigSpec
from blender_hierneat.sim.training import jobs
from blender_hierneat.sim.training.settings import (SettingsError, TrainSettings, load_settings_file,
                                                    merge_settings, settings_differences)
from blender_hierneat.sim.training.trainer import Trainer
from conftest import DEFAULT_RIG, ROOT

TINY = {"population": 8, "final_candidates": 1, "final_episodes": 1, "stop_at_targets": False}


def _write(tmp_path, data, name="s.json"):
    p = tmp_path / name
    p.write_text(data if isinstance(data, str) else json.dumps(data))
    return str(p)


def test_a_partial_task_is_merged_onto_its_defaults():
    s = merge_settings({"tasks": {"posing": {"weights": {"rest_pose": 3.0}}}})
    posing, default = s.task("posing"), default_task("posing")
    assert posing.weights == {**default.weights, "rest_pose": 3.0}
    assert (posing.seconds, posing.target_pose, posing.scales) == (default.seconds, default.target_pose,
                                                                    default.scales)
    assert s.task("standing") == default_task("standing")
    # a second merge onto that result keeps the first one's change
    s2 = merge_settings({"tasks": {"posing": {"seconds": 2.0}}}, s)
    assert s2.task("posing").weights["rest_pose"] == 3.0 and s2.task("posing").seconds == 2.0


def test_partial_generations_and_nested_optional_parts_merge():
    s = merge_settings({"generations": {"posing": 5}})
    assert s.generations == {**TrainSettings().generations, "posing": 5}
    s = merge_settings({"tasks": {"posing": {"pushes": {"force_max": 20.0}}, "standing": {"pushes": None}}})
    assert s.task("posing").pushes.force_max == 20.0 and s.task("posing").pushes.force_min == 50.0
    assert s.task("standing").pushes is None
    s = merge_settings({"neat": {"conn_add_prob": 0.5}, "module_neat": {"posing": {"node_add_prob": 0.1}}})
    assert s.neat_settings("posing").conn_add_prob == 0.5 and s.neat_settings("posing").node_add_prob == 0.1
    assert s.neat_settings("standing").enabled_mutate_rate == 0.01         # the default module_neat stays
    assert s.neat["weight_init_stdev"] == 0.1                               # the default neat stays


@pytest.mark.parametrize("overrides, message", [
    ({"populaton": 12}, "s.json: populaton: unknown key (did you mean 'population'?)"),
    ({"tasks": {"posing": {"weights": {"rest_pos": 1.0}}}},
     "s.json: tasks.posing.weights.rest_pos: unknown key (did you mean 'rest_pose'?)"),
    ({"tasks": {"walking": {}}}, "s.json: tasks.walking: unknown key; tasks are posing, standing, reaching"),
    ({"generations": {"posing": "five"}}, "s.json: generations.posing: must be a whole number, got 'five'"),
    ({"generations": {"posing": 0}}, "s.json: generations for posing must be an integer >= 1, got 0"),
    ({"neat": {"conn_add_probb": 0.1}}, "s.json: neat.conn_add_probb: unknown key (did you mean 'conn_add_prob'?)"),
    ({"neat": {"conn_add_prob": 2.0}}, "s.json: neat: NeatSettings.conn_add_prob: must be in [0, 1]"),
    ({"tasks": {"standing": {"pushes": {"forcemax": 1.0}}}},
     "s.json: tasks.standing.pushes.forcemax: unknown key (did you mean 'force_max'?)"),
    ({"tasks": {"reaching": {"reach": {"azimuth_deg": [1, 2, 3]}}}},
     "s.json: tasks.reaching.reach.azimuth_deg: must be a list of 2, got 3 item(s)"),
    ({"tasks": {"posing": {"seconds": "3"}}}, "s.json: tasks.posing.seconds: must be a number, got '3'"),
    ({"tasks": {"posing": {"seconds": math.nan}}}, "s.json: tasks.posing.seconds: must be finite, got nan"),
    ({"tasks": {"posing": {"weights": {"com": math.inf}}}},
     "s.json: tasks.posing.weights.com: must be finite, got inf"),
    ({"tasks": {"posing": {"name": "standing"}}}, "s.json: tasks.posing.name: must be 'posing'"),
    ({"baseline": "yes"}, "s.json: baseline: must be true or false, got 'yes'"),
    ({"modules": "posing"}, "s.json: modules: must be a list, got 'posing'"),
    ({"population": 2}, "s.json: population must be an integer >= 4, got 2"),
    ([1, 2], "s.json: settings must be a JSON object, got list"),
])
def test_bad_overrides_name_the_key_path(overrides, message):
    with pytest.raises(SettingsError) as err:
        merge_settings(overrides, source="s.json")
    assert str(err.value).startswith(message) and "\n" not in str(err.value)


def test_settings_file_strict_json(tmp_path):
    with pytest.raises(SettingsError, match=r"s\.json.*NaN is not allowed"):
        load_settings_file(_write(tmp_path, '{"tasks": {"posing": {"seconds": NaN}}}'))
    with pytest.raises(SettingsError, match=r"s\.json.*Infinity is not allowed"):
        load_settings_file(_write(tmp_path, '{"population": Infinity}'))
    with pytest.raises(SettingsError, match=r"s\.json.*truncated"):
        load_settings_file(_write(tmp_path, '{"population": 12'))
    with pytest.raises(SettingsError, match=r"cannot read settings file .*nope\.json"):
        load_settings_file(str(tmp_path / "nope.json"))


def test_the_request_merges_file_then_options(tmp_path):
    path = _write(tmp_path, {"generations": {"posing": 5}, "population": 40, "seed": 9})
    r = jobs.train_request(modules="posing,standing", population=12, settings_path=path)
    s = r.train_settings()
    assert (s.modules, s.population, s.seed) == (["posing", "standing"], 12, 9)   # options win, file fills in
    assert r.stages() == [("posing", 5), ("standing", 50)]
    assert jobs.train_request(modules=["posing"], generations=3, settings_path=path).stages() == [("posing", 3)]
    with pytest.raises(ValueError, match="unknown module 'flying'"):
        jobs.train_request(modules="posing,flying")
    with pytest.raises(ValueError, match="modules: none given"):
        jobs.train_request(modules=" , ")


def test_panel_request_worker_command_and_job_file_resolve_to_the_same_settings(tmp_path):
    """The panel's request -> the worker's command line -> the CLI's request: one builder, same settings;
    job.json (what Resume starts again) round-trips too."""
    path = _write(tmp_path, {"tasks": {"posing": {"weights": {"rest_pose": 1.5}}}, "generations": {"posing": 5}})
    panel = jobs.train_request(modules=["posing", "standing"], baseline=False, population=16, generations=0,
                               seed=3, workers=1, settings_path=path)
    cmd = jobs.worker_command("python", str(tmp_path), panel)
    args = build_parser().parse_args(cmd[3:])
    cli = jobs.train_request(modules=args.modules, baseline=args.baseline, population=args.population,
                             generations=args.generations or 0, seed=args.seed, workers=args.workers,
                             settings_path=args.settings or "")
    assert cli.train_settings() == panel.train_settings()
    assert jobs.TrainRequest.from_dict(json.loads(json.dumps(panel.to_dict()))) == panel
    assert panel.train_settings().task("posing").weights["rest_pose"] == 1.5
    with pytest.raises(ValueError, match="unknown train request field"):
        jobs.TrainRequest.from_dict({**panel.to_dict(), "colour": "red"})


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "blender_hierneat.sim", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize("overrides", [
    {"tasks": {"posing": {"weights": {"rest_pose": 1.0}}}, "generations": {"posing": 1}},
    {"generations": {"posing": 1}},
], ids=["partial task", "partial generations"])
def test_cli_trains_with_partial_settings(tmp_path, overrides):
    settings = _write(tmp_path, {**TINY, **overrides})
    out = tmp_path / "c.json"
    r = _cli("train", "--modules", "posing", "--settings", settings, "--out", out, "--quiet", "--workers", 1)
    assert r.returncode == 0, r.stderr[-2000:]
    ctl = Controller.load(str(out))
    assert len(ctl.modules[0].history) == 1 and ctl.training["population"] == 8
    assert ctl.modules[0].task.weights == {**default_task("posing").weights,
                                           **overrides.get("tasks", {}).get("posing", {}).get("weights", {})}


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    """A finished one-generation posing run's checkpoint folder and its settings."""
    d = tmp_path_factory.mktemp("ck")
    settings = merge_settings({**TINY, "modules": ["posing"], "generations": {"posing": 1}})
    Trainer(RigSpec.load(DEFAULT_RIG), settings, workers=1, checkpoint_dir=str(d)).run()
    return d, settings


def test_resume_with_other_settings_refuses_naming_each_difference(tmp_path, checkpoint):
    d, settings = checkpoint
    settings_file = _write(tmp_path, {**TINY, "generations": {"posing": 1}})
    before = (d / "checkpoint.json").read_bytes()
    r = _cli("train", "--modules", "posing", "--settings", settings_file, "--population", 12, "--seed", 4,
             "--resume", d, "--out", tmp_path / "c.json", "--events", tmp_path / "ev.jsonl", "--quiet")
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert "checkpoint was made with other settings" in lines[0]
    assert "population 8 vs 12" in lines[0] and "seed 1 vs 4" in lines[0]
    assert not (tmp_path / "c.json").exists() and not (tmp_path / "ev.jsonl").exists()
    assert (d / "checkpoint.json").read_bytes() == before
    # a settings file that changes one task weight is named by its key path
    other = merge_settings({"tasks": {"posing": {"weights": {"rest_pose": 2.0}}}}, settings)
    assert settings_differences(settings, other) == ["tasks.posing.weights.rest_pose 1.0 vs 2.0"]


def test_resume_with_the_same_settings_continues(tmp_path, checkpoint):
    d, settings = checkpoint
    settings_file = _write(tmp_path, {**TINY, "generations": {"posing": 1}})
    r = _cli("train", "--modules", "posing", "--settings", settings_file, "--resume", d,
             "--out", tmp_path / "c.json", "--quiet")
    assert r.returncode == 0 and "resuming from" in r.stderr, r.stderr
    assert Controller.load(str(tmp_path / "c.json")).training == settings.to_dict()


def test_a_baseline_starts_with_every_modules_seeds_and_the_plain_neat_settings():
    """One network for every skill: the seeds of posing, standing and reaching, and TRAINING_NEAT without
    any one module's overrides (not reaching's faster weight mutation, made for its ~28 seeds)."""
    from blender_hierneat.sim.control.controller import task_inputs
    from blender_hierneat.sim.physics.layout import make_layout
    from blender_hierneat.sim.rig.spec import RigSpec
    from blender_hierneat.sim.training.settings import TRAINING_NEAT
    from blender_hierneat.sim.training.trainer import seed_pairs
    from conftest import DEFAULT_RIG

    spec = RigSpec.load(DEFAULT_RIG)
    layout = make_layout(spec.dof_names)
    hier, base = TrainSettings(), TrainSettings(baseline=True)
    (stage,) = base.stages()
    stage = stage[0]
    assert base.is_baseline_stage(stage) and not hier.is_baseline_stage("reaching")
    assert [t.name for t in base.stage_seed_tasks(stage)] == ["posing", "standing", "reaching"]
    assert [t.name for t in hier.stage_seed_tasks("reaching")] == ["reaching"]
    pairs = lambda t: set(seed_pairs(spec, layout, t, task_inputs(layout, "reaching")))
    reaching = pairs(hier.task("reaching"))
    # reaching alone: the reach inputs to the right arm, nothing from the bias
    assert reaching and all(layout.inputs[-i - 1] != "bias" for i, _ in reaching)
    union = set().union(*(pairs(t) for t in base.stage_seed_tasks(stage)))
    assert reaching < union and pairs(hier.task("standing")) < union
    assert base.neat_settings(stage).weight_mutate_rate == TRAINING_NEAT["weight_mutate_rate"]
    assert hier.neat_settings("reaching").weight_mutate_rate > TRAINING_NEAT["weight_mutate_rate"]


def test_a_module_population_overrides_the_population_for_that_module_only(tmp_path):
    s = merge_settings({"populations": {"posing": 6, "baseline": 9}, "population": 8})
    assert [s.neat_settings(m).pop_size for m in s.modules] == [6, 8, 8]
    assert s.neat_settings().pop_size == 8
    b = merge_settings({"baseline": True}, s)
    assert b.neat_settings(b.stages()[0][0]).pop_size == 9
    assert TrainSettings.from_dict(s.to_dict()) == s
    # none set: the settings (and so controllers and checkpoints) are written as before the key existed
    assert "populations" not in TrainSettings().to_dict()
    # resume compares what each module really evolves with
    assert settings_differences(s, merge_settings({"populations": {"posing": 6, "standing": 8}}, s)) == []
    assert settings_differences(s, merge_settings({"populations": {"posing": 7}}, s)) == ["populations.posing 6 vs 7"]
    with pytest.raises(SettingsError, match="populations.walking: unknown key; modules are"):
        merge_settings({"populations": {"walking": 6}})
    with pytest.raises(SettingsError, match="populations.posing must be an integer >= 4, got 2"):
        merge_settings({"populations": {"posing": 2}})
    # a run evolves each module at its own size
    settings = merge_settings({**TINY, "modules": ["posing", "standing"], "generations": {"posing": 1, "standing": 1},
                               "populations": {"posing": 6}})
    from blender_hierneat.sim.training.trainer import local_fitness
    sizes = []

    class Counting:
        def evaluate(self, frozen, genomes, task, seeds):
            sizes.append((task.name, len(genomes)))
            return local_fitness(t.runner, frozen, genomes, task, seeds)

    t = Trainer(RigSpec.load(DEFAULT_RIG), settings, workers=1, evaluator=Counting())
    t.run()
    assert sizes[0] == ("posing", 6) and ("standing", 8) in sizes
