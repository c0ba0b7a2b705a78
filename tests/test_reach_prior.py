"""The kinematic reach prior (sim/physics/reach_prior.py): what reaching's seed connections start with.

Its weights come from the compiled model alone; a reaching module of those connections alone, on
the shipped posing and standing modules, must already bring the hand to its targets without
falling (measured here on episodes no training used), and training must start every genome of a
reaching population from them (and from 0 with ``seed_weights: "zero"``).
"""

import json

import numpy as np
import pytest

from blender_hierneat.sim.control.controller import Controller, task_inputs
from blender_hierneat.sim.control.playback import DEFAULT_TARGETS, controller_network, reaching_figures
from blender_hierneat.sim.physics.episodes import EpisodeRunner
from blender_hierneat.sim.physics.layout import CONTROL_INPUTS
from blender_hierneat.sim.physics.reach_prior import reach_prior
from blender_hierneat.sim.physics.tasks import RIGHT_ARM_OUTPUTS, TaskSettings, default_task, match_dofs
from blender_hierneat.sim.training.settings import TrainSettings
from blender_hierneat.sim.training.trainer import Trainer, seed_pairs
from conftest import PRETRAINED


@pytest.fixture(scope="module")
def shipped():
    return Controller.load(PRETRAINED)


@pytest.fixture(scope="module")
def prior(shipped):
    cm = shipped.compiled_model()
    runner = EpisodeRunner(cm, shipped.layout)
    return reach_prior(cm, default_task("reaching"), runner.scale.reach, shipped.layout.inputs)


def test_it_covers_every_reach_input_to_every_right_arm_dof(shipped, prior):
    arm = match_dofs(shipped.spec, RIGHT_ARM_OUTPUTS)
    assert len(arm) == 4
    assert set(prior.weights) == {(i, d) for i in CONTROL_INPUTS for d in arm}
    assert all(np.isfinite(w) and round(w, 4) == w for w in prior.weights.values())
    assert any(abs(w) > 0.5 for w in prior.weights.values())     # not "change nothing"


def test_it_is_the_same_every_time(shipped, prior):
    cm = shipped.compiled_model()
    again = reach_prior(cm, default_task("reaching"), EpisodeRunner(cm, shipped.layout).scale.reach,
                        shipped.layout.inputs)
    assert again.weights == prior.weights


def test_its_linear_map_fits_the_reach_range(prior):
    """Kinematics only: the hand where the linear map's angles put it, against the held posture."""
    assert np.median(prior.fit_error) < 0.10
    assert np.median(prior.fit_error) < 0.2 * np.median(prior.held_error)


def test_a_module_of_the_prior_alone_reaches_without_falling(shipped, prior):
    d = json.loads(open(PRETRAINED, encoding="utf-8").read())
    module = next(m for m in d["modules"] if m["name"] == "reaching")
    ins, outs = shipped.layout.inputs, list(shipped.spec.dof_names)
    n_out = len(outs)
    module["genome"]["nodes"] = [n for n in module["genome"]["nodes"] if n["key"] < n_out]
    module["genome"]["connections"] = [
        {"in": -(ins.index(i) + 1), "out": outs.index(dof), "weight": w, "enabled": True, "innovation": k}
        for k, ((i, dof), w) in enumerate(sorted(prior.weights.items()))]
    ctl = Controller.from_dict(d)
    runner = EpisodeRunner(ctl.compiled_model(), ctl.layout)
    task = next(m.task for m in ctl.modules if m.name == "reaching")
    seeds = [777001 + 1000 * i for i in range(6)]           # no training run uses these
    fig = reaching_figures(runner, controller_network(ctl, copies=len(seeds)), task, seeds)
    assert fig["reach_falls"] == 0
    assert fig["reach_cycles_completed"] == 3 * len(seeds)
    assert fig["reach_error_m"] <= DEFAULT_TARGETS["reach_error_m"]
    # and without it (every reach weight 0) the hand stays far from its targets
    for c in module["genome"]["connections"]:
        c["weight"] = 0.0
    zero = reaching_figures(runner, controller_network(Controller.from_dict(d), copies=len(seeds)), task, seeds)
    assert zero["reach_error_m"] > 5 * fig["reach_error_m"]


def _first_population(shipped, seed_weights: str):
    """A reaching stage's first population, as training makes it; the seed_weights events."""
    s = TrainSettings(tasks={"reaching": {"seed_weights": seed_weights}})
    t = Trainer(shipped.spec, s)
    events = []
    t.reporter.seed_weights_set = lambda module, **f: events.append((module, f))
    t.new_population("reaching")
    task = s.stage_task("reaching")
    return t, seed_pairs(shipped.spec, t.layout, task, task_inputs(t.layout, task)), events


def test_training_starts_every_reaching_genome_from_it(shipped, prior):
    t, pairs, events = _first_population(shipped, "kinematic")
    ins, outs = t.layout.inputs, list(shipped.spec.dof_names)
    expect = {(-(ins.index(i) + 1), outs.index(d)): w for (i, d), w in prior.weights.items()}
    assert set(expect) == set(pairs)
    for _, g in t.evolution.genomes():
        assert {k: g.connections[k].weight for k in pairs} == expect
    assert events and events[0][0] == "reaching" and events[0][1]["connections"] == len(expect)
    t0, _, events0 = _first_population(shipped, "zero")
    for _, g in t0.evolution.genomes():     # 0, but where a random initial connection was there already
        assert sum(g.connections[k].weight != 0.0 for k in pairs) <= 0.1 * len(pairs)
    assert events0 == []


def test_a_task_without_reach_cannot_ask_for_it():
    d = default_task("standing").to_dict()
    d["seed_weights"] = "kinematic"
    with pytest.raises(ValueError, match="needs reach settings"):
        TaskSettings.from_dict(d)
    d["seed_weights"] = "ik"
    with pytest.raises(ValueError, match="seed_weights must be one of zero, kinematic"):
        TaskSettings.from_dict(d)


def test_reaching_seeds_that_miss_the_right_arm_start_at_zero_without_a_prior(shipped):
    """A user's own reaching seeds into other joints: nothing for the prior to set, no event."""
    s = TrainSettings(tasks={"reaching": {"seed_connections": [[["reach"], ["@legs"]]]}})
    t = Trainer(shipped.spec, s)
    events = []
    t.reporter.seed_weights_set = lambda module, **f: events.append((module, f))
    t.new_population("reaching")
    task = s.stage_task("reaching")
    pairs = seed_pairs(shipped.spec, t.layout, task, task_inputs(t.layout, task))
    assert pairs and events == []
    for _, g in t.evolution.genomes():
        assert all(g.connections[k].weight == 0.0 for k in pairs)
