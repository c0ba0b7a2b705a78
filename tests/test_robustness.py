"""Push-recovery and reach-map measurements (sim/bench/robustness.py) on the shipped controller."""

import os

import pytest

from blender_hierneat.sim.bench.robustness import PD_ALONE, push_survival, reach_map, reach_summary
from blender_hierneat.sim.control.controller import Controller
from conftest import RIGS

PRETRAINED = os.path.join(RIGS, "humanoid16_controller.json")


@pytest.fixture(scope="module")
def ctl():
    return Controller.load(PRETRAINED)


def test_push_survival_falls_under_a_huge_push_and_stands_a_tiny_one(ctl):
    rows = push_survival(ctl, forces=[20.0, 2000.0], durations=[0.2], variants=[None, PD_ALONE], trials=2,
                         seconds=2.0, first=0.5, workers=1)
    got = {(r["variant"], r["force_n"]): r for r in rows}
    assert set(got) == {("all modules", 20.0), ("all modules", 2000.0), (PD_ALONE, 20.0), (PD_ALONE, 2000.0)}
    for variant in ("all modules", PD_ALONE):
        assert got[(variant, 20.0)]["survival"] == 1.0
        assert got[(variant, 2000.0)]["survival"] == 0.0      # 400 N s knocks anything over
        assert got[(variant, 2000.0)]["mean_survived_s"] < 2.0
    assert got[(PD_ALONE, 2000.0)]["impulse_ns"] == pytest.approx(400.0)


def test_reach_map_marks_the_trained_range_and_is_closer_inside(ctl):
    tr = next(m.task.reach for m in ctl.modules if m.task.name == "reaching")
    mid_d = 0.5 * (tr.distance_min + tr.distance_max)
    mid_az = 0.5 * sum(tr.azimuth_deg)
    mid_el = 0.5 * sum(tr.elevation_deg)
    m = reach_map(ctl, distances=[mid_d, 1.2], azimuths=[mid_az], elevations=[mid_el], cycles=1, workers=1)
    inside = [c for c in m["cells"] if c["inside"]]
    outside = [c for c in m["cells"] if not c["inside"]]
    assert len(inside) == 1 and len(outside) == 1 and outside[0]["distance_m"] == 1.2
    # a target 1.2 m from the shoulder is out of the arm's reach (0.66 m): leaning towards it (the shoulder
    # moves; today's controller gets within 0.34 m) the hand still stays far from it
    assert outside[0]["error_m"] > 0.15 and outside[0]["error_m"] > 3 * inside[0]["error_m"]
    assert inside[0]["error_m"] < outside[0]["error_m"]
    s = reach_summary(m["cells"])
    assert s["inside"]["targets"] == 1 and s["inside"]["median_m"] == pytest.approx(inside[0]["error_m"], abs=1e-4)
