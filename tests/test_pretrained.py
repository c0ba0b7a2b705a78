"""The shipped controller (blender_hierneat/rigs/humanoid16_controller.json) loads and still behaves.

Regenerate it with the command in rigs/README.md; these figures are re-measured
here from scratch (20 trials, seeds not used in training), never copied.
"""

import pytest

from blender_hierneat.sim.control.controller import Controller
from blender_hierneat.sim.control.playback import DEFAULT_TARGETS, evaluate_controller
from conftest import PRETRAINED


@pytest.fixture(scope="module")
def ctl():
    return Controller.load(PRETRAINED)


@pytest.fixture(scope="module")
def figures(ctl):
    return evaluate_controller(ctl, trials=20, seed=424242)


def test_it_is_the_default_hierarchy(ctl):
    assert ctl.module_names() == ["posing", "standing", "reaching"]
    assert not ctl.baseline
    assert ctl.spec.name == "humanoid16"
    ctl.compiled_model()  # the MJCF rebuilt from its rig matches the hash it was trained with


def test_posing(figures):
    assert figures["posing_rms_rad"] <= DEFAULT_TARGETS["posing_rms_rad"]


def test_standing_survives_pushes_better_than_pd_alone(figures):
    assert figures["standing_survival"] >= 0.9
    assert figures["standing_survival"] > figures["pd_only_standing_survival"]


def test_reaching_module_brings_the_hand_closer(ctl, figures):
    without = evaluate_controller(ctl, enabled=["posing", "standing"], trials=20, seed=424242,
                                  include_pd_baseline=False)
    assert figures["reach_error_m"] <= DEFAULT_TARGETS["reach_error_m"]   # median over >= 3 cycles per trial
    assert figures["reach_cycles_completed"] >= 3 * 20
    assert figures["reach_falls"] == 0
    assert without["reach_error_m"] > 5 * figures["reach_error_m"]
