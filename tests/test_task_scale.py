"""Training that adapts to the rig: reach distances by arm length, push forces by body mass,
and the default humanoid's episodes exactly as before (its training is bit for bit unchanged)."""

import numpy as np
import pytest

import rig_variants
from blender_hierneat.sim.control.playback import ZeroNet
from blender_hierneat.sim.physics.episodes import EpisodeRunner
from blender_hierneat.sim.physics.layout import make_layout
from blender_hierneat.sim.physics.mjcf import compile_model
from blender_hierneat.sim.physics.tasks import (REFERENCE_ARM_M, REFERENCE_MASS_KG, Schedule, TaskScale,
                                                default_task, make_schedule, task_scale)
from blender_hierneat.sim.rig.spec import RigSpec
from conftest import DEFAULT_RIG


def runner_for(spec):
    cm = compile_model(spec)
    return EpisodeRunner(cm, make_layout(spec.dof_names))


def test_the_default_humanoid_is_the_reference():
    assert task_scale(RigSpec.load(DEFAULT_RIG)) == TaskScale(reach=1.0, push=1.0)


def test_scale_follows_arm_length_and_mass():
    for height in (1.5, 2.1):
        spec = rig_variants.scaled(height)
        s = task_scale(spec)
        k = height / rig_variants.DEFAULT_HEIGHT
        assert s.reach == pytest.approx(k, abs=1e-4)                 # arm length: the rig's, scaled
        assert s.push == pytest.approx(spec.total_mass / REFERENCE_MASS_KG, abs=1e-4) == pytest.approx(k ** 3,
                                                                                                     abs=1e-3)
    assert REFERENCE_ARM_M == 0.66


def test_default_rig_episodes_are_bit_for_bit_the_unscaled_ones(monkeypatch):
    """The runner scales every schedule; on the default humanoid that changes no bit: the same
    standing episode (pushes) and reaching episode (targets) with the scaling bypassed."""
    runner = runner_for(RigSpec.load(DEFAULT_RIG))
    net = ZeroNet(len(runner.cm.spec.dofs))
    out = {}
    for label in ("scaled", "bypassed"):
        if label == "bypassed":
            monkeypatch.setattr(Schedule, "scaled", lambda self, scale: self)
        for name in ("standing", "reaching"):
            task = default_task(name)
            res = runner.run(net, 2, task, [make_schedule(task, runner.control_hz, s) for s in (3, 4)],
                             record=True, terminate=False)
            out[label, name] = res
    for name in ("standing", "reaching"):
        a, b = out["scaled", name], out["bypassed", name]
        assert np.array_equal(a.fitness, b.fitness) and np.array_equal(a.record["qpos"], b.record["qpos"])
        assert np.array_equal(a.record["force"], b.record["force"])
        assert np.array_equal(a.record["target"], b.record["target"])


def test_a_tall_heavy_rig_is_pushed_harder_and_reaches_further():
    spec = rig_variants.scaled(2.1)
    runner = runner_for(spec)
    scale = runner.scale
    task = default_task("reaching")
    task.pushes = default_task("standing").pushes
    sched = make_schedule(task, runner.control_hz, 11)
    res = runner.run(ZeroNet(len(spec.dofs)), 1, task, sched, record=True, terminate=False)
    nominal = np.array([sched.force_at(k) for k in range(sched.control_steps)])
    pushed = np.abs(nominal).sum(axis=1) > 0
    assert pushed.any()
    np.testing.assert_allclose(res.record["force"][:, 0][pushed], nominal[pushed] * scale.push, rtol=1e-12)
    reach = sched.phase == 1
    shoulder_to_target = np.linalg.norm(sched.scaled(scale).target_rel[reach], axis=1)
    np.testing.assert_allclose(shoulder_to_target, np.linalg.norm(sched.target_rel[reach], axis=1) * scale.reach)
    assert scale.push > 1.7 and scale.reach > 1.19
