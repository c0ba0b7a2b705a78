"""Placed pushes (PlaybackRequest.scene_pushes): applied at their time, reported per push."""

import numpy as np
import pytest

from blender_hierneat.sim.control.controller import Controller
from blender_hierneat.sim.control.playback import PlaybackRequest, ScenePush, describe, play, push_outcomes
from blender_hierneat.sim.rig.files import default_controller


@pytest.fixture(scope="module")
def ctl():
    return Controller.load(default_controller())


def test_a_placed_push_acts_at_its_time_and_the_report_says_how_it_went(ctl):
    quiet = PlaybackRequest(modules=("posing", "standing"), seconds=4.0, fps=30.0)
    traj0, res0 = play(ctl, quiet)
    assert res0.fall_step[0] < 0                                   # stands without pushes
    shove = ScenePush(time=1.0, force=(0.0, 600.0, 0.0), duration=0.3)
    nudge = ScenePush(time=3.0, force=(40.0, 0.0, 0.0), duration=0.1)
    pushed = PlaybackRequest(modules=("posing", "standing"), seconds=4.0, fps=30.0, scene_pushes=(shove,))
    traj1, res1 = play(ctl, pushed)
    before = int(1.0 * traj0.fps)                                  # identical until the push begins
    assert np.allclose(traj0.root_translation[:before], traj1.root_translation[:before], atol=1e-12)
    assert not np.allclose(traj0.root_translation[-1], traj1.root_translation[-1], atol=1e-3)
    pushes = [e for e in traj1.events if e["type"] == "push"]
    assert [(e["frame"], e["force"]) for e in pushes] == [(30, [0.0, 600.0, 0.0])]
    assert push_outcomes(ctl, pushed, res1) == ["fell"]
    assert "placed pushes: 1.00 s 600 N fell" in describe(ctl, traj1, res1, pushed)
    gentle = PlaybackRequest(modules=("posing", "standing"), seconds=4.0, fps=30.0, scene_pushes=(nudge,))
    _, res2 = play(ctl, gentle)
    assert push_outcomes(ctl, gentle, res2) == ["survived"]


@pytest.mark.parametrize("kw,msg", [({"time": -1.0, "force": (1, 0, 0)}, "time"),
                                    ({"time": 1.0, "force": (1, 0)}, "force"),
                                    ({"time": 1.0, "force": (1, 0, float("nan"))}, "force"),
                                    ({"time": 1.0, "force": (1, 0, 0), "duration": 0.0}, "duration")])
def test_a_bad_placed_push_is_refused_naming_the_field(kw, msg):
    with pytest.raises(ValueError, match=msg):
        ScenePush(**kw)
