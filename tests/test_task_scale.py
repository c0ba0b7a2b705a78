"""Training that adapts to the rig: reach distances by arm length, push forces by body mass,
and the default humanoid's episodes exactly as before (its training is bit for bit unchanged)."""

import numpy as np
import pytest

import rig_variants
from blender_hierneat.sim.control.playback import ZeroNet
from blender_hierneat.sim.physics.episodes import EpisodeRunner
from blender_hierneat.sim.physics.layout import make_layout
from blender_hierneat.sim.physics.mjcf import compile_model
from blender_hierneat.sim.physics.tasks import (REFERENCE_ARM_M, REFERENCE_DOFS, REFERENCE_HEAD_M, REFERENCE_MASS_KG,
                                                Schedule, TaskScale, default_task, make_schedule, task_scale)
from blender_hierneat.sim.rig.spec import RigSpec
from conftest import DEFAULT_RIG


def runner_for(spec):
    cm = compile_model(spec)
    return EpisodeRunner(cm, make_layout(spec.dof_names))


def test_the_default_humanoid_is_the_reference():
    runner = runner_for(RigSpec.load(DEFAULT_RIG))
    assert runner.scale == TaskScale(reach=1.0, push=1.0, size=1.0, dofs=1.0)
    task = default_task("standing")
    assert runner.scale.task(task) is task                          # nothing rescaled, not even by x 1.0


def test_scale_follows_arm_length_mass_height_and_joints():
    for height in (1.5, 2.1):
        spec = rig_variants.scaled(height)
        s = runner_for(spec).scale
        k = height / rig_variants.DEFAULT_HEIGHT
        assert s.reach == pytest.approx(k, abs=1e-4)                 # arm length: the rig's, scaled
        assert s.push == pytest.approx(spec.total_mass / REFERENCE_MASS_KG, abs=1e-4) == pytest.approx(k ** 3,
                                                                                                     abs=1e-3)
        assert s.size == pytest.approx(k, abs=1e-3) and s.dofs == 1.0
        task = s.task(default_task("standing"))
        base = default_task("standing")
        assert task.fall_head_drop == pytest.approx(base.fall_head_drop * s.size)
        assert task.max_com_error == pytest.approx(base.max_com_error * s.size)
        assert task.scales["com"] == pytest.approx(base.scales["com"] * s.size ** 2)
        assert task.scales["rest_pose"] == base.scales["rest_pose"]
    assert REFERENCE_ARM_M == 0.66
    large = rig_variants.large_as_user_rig()
    s = task_scale(large, REFERENCE_HEAD_M)
    assert s.size == 1.0 and s.dofs == pytest.approx(len(large.dofs) / REFERENCE_DOFS, abs=1e-4)
    rest = s.task(default_task("posing")).scales["rest_pose"]
    assert rest == pytest.approx(default_task("posing").scales["rest_pose"] * s.dofs)   # the same RMS per joint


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


def _mean_initial_connections(spec, scaled: bool) -> float:
    from blender_hierneat.sim.neat.evolution import Evolution
    from blender_hierneat.sim.neat.genome import make_neat_config
    from blender_hierneat.sim.training.trainer import neat_for_rig
    from blender_hierneat.sim.training.settings import TrainSettings

    layout = make_layout(spec.dof_names)
    neat = TrainSettings(population=60).neat_settings("posing")
    if scaled:
        neat = neat_for_rig(neat, layout)
    evo = Evolution.create(make_neat_config(layout.n_inputs, layout.n_outputs, neat), seed=5)
    return float(np.mean([len(g.connections) for _, g in evo.genomes()]))


def test_neat_rates_follow_the_number_of_joints():
    """A rig with more joints starts with as many random connections per genome as the default
    humanoid (not ~DoFs^2 more) and mutates as many connections per offspring; the default
    humanoid's NEAT settings are the very same object (its training bit for bit unchanged)."""
    from blender_hierneat.sim.training.trainer import REFERENCE_DOFS, Trainer, neat_for_rig
    from blender_hierneat.sim.training.settings import TrainSettings

    default = RigSpec.load(DEFAULT_RIG)
    assert len(default.dofs) == REFERENCE_DOFS
    settings = TrainSettings(modules=["posing", "standing"], population=8)
    for stage in ("posing", "standing"):
        neat = settings.neat_settings(stage)
        assert neat_for_rig(neat, make_layout(default.dof_names)) is neat
        assert Trainer(default, settings).neat_settings(stage) == neat
    large = rig_variants.large_as_user_rig()
    n = len(large.dofs)
    assert n > 1.5 * REFERENCE_DOFS
    neat = settings.neat_settings("standing")
    big = neat_for_rig(neat, make_layout(large.dof_names))
    assert big.weight_mutate_rate == pytest.approx(neat.weight_mutate_rate * REFERENCE_DOFS / n)
    assert big.enabled_mutate_rate == pytest.approx(neat.enabled_mutate_rate * REFERENCE_DOFS / n)
    reference = _mean_initial_connections(default, scaled=True)
    assert _mean_initial_connections(large, scaled=False) > 2.0 * reference
    assert _mean_initial_connections(large, scaled=True) == pytest.approx(reference, rel=0.25)


def test_target_pose_follows_roles_and_axes_on_a_rig_named_otherwise():
    """The posing target ("arms lowered, elbows and neck a little bent") is written in the default
    humanoid's DoF names; a rig that names its joints otherwise gets it on the DoFs of the same
    bodies (by role) about the same world axes, the sign following the axis (a flipped elbow axis
    bends the other way in its own numbers: the same motion)."""
    import dataclasses

    from blender_hierneat.sim.physics.tasks import DEFAULT_TARGET_POSE, REFERENCE_POSE_DOFS, resolve_target_pose
    from blender_hierneat.sim.util.geometry import forward_kinematics, quat_to_mat

    default = RigSpec.load(DEFAULT_RIG)
    assert resolve_target_pose(default, DEFAULT_TARGET_POSE) == DEFAULT_TARGET_POSE
    _, xquat = forward_kinematics(default.bodies)
    world = {d.name: quat_to_mat(q) @ np.asarray(d.axis) for b, q in zip(default.bodies, xquat) for d in b.dofs}
    for name, (_, axis) in REFERENCE_POSE_DOFS.items():          # the table is the default humanoid's
        np.testing.assert_allclose(world[name], axis, atol=1e-3)

    renamed = RigSpec.load(DEFAULT_RIG)
    for b in renamed.bodies:
        b.dofs = [dataclasses.replace(d, name="mixamorig:" + d.name) for d in b.dofs]
        if b.name == "forearm_l":                                 # its hinge axis flipped, range with it
            b.dofs = [dataclasses.replace(d, axis=tuple(-a for a in d.axis), range=(-d.range[1], -d.range[0]))
                      for d in b.dofs]
    pose = resolve_target_pose(renamed.validate(), DEFAULT_TARGET_POSE)
    expected = {"mixamorig:" + k: v for k, v in DEFAULT_TARGET_POSE.items()}
    expected["mixamorig:elbow_l"] = -expected["mixamorig:elbow_l"]
    assert pose == expected
    runner = runner_for(renamed)
    assert runner.target_pose(default_task("posing")) == expected
    np.testing.assert_allclose(runner.rest_hand_rel(default_task("posing")),
                               runner_for(default).rest_hand_rel(default_task("posing")), atol=1e-9)


def test_on_a_large_rig_posing_scales_its_neat_settings_in_the_earlier_pins():
    """A stage that evolves in the earlier layout's pins (Trainer.stage_config) counts input-output
    pairs there too: its initial-connection fraction is what it was before the inputs added last
    (the reference humanoid's earlier pairs / this rig's), while reaching counts every input
    (given random initial connections: by default it starts with its seed connections alone)."""
    from blender_hierneat.sim.physics.layout import earlier_inputs
    from blender_hierneat.sim.training.trainer import REFERENCE_DOFS, Trainer
    from blender_hierneat.sim.training.settings import TrainSettings

    large = rig_variants.large_as_user_rig()
    settings = TrainSettings(modules=["posing", "standing", "reaching"], population=8)
    settings.module_neat["reaching"]["initial_connection"] = "partial_direct 0.02"
    t = Trainer(large, settings)
    ref = make_layout([f"d{i}" for i in range(REFERENCE_DOFS)])
    got = {}
    for stage, n_ref, n_rig in (("posing", len(earlier_inputs(ref)), len(earlier_inputs(t.layout))),
                                ("reaching", ref.n_inputs, t.layout.n_inputs)):
        kind, fraction = settings.neat_settings(stage).initial_connection.split()
        scaled = float(fraction) * n_ref * REFERENCE_DOFS / (n_rig * len(large.dofs))
        got[stage] = t.neat_settings(stage).initial_connection
        assert got[stage] == f"{kind} {min(1.0, scaled):.6g}", stage
    assert got["posing"] != got["reaching"]     # the same 0.02, counted in other pins
    assert t.neat_settings("standing").initial_connection == "unconnected"
