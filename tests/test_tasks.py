"""Objectives, fitness (eq. 6), pushes and the reach FSM on hand-computed cases."""

import math

import numpy as np
import pytest

from blender_hierneat.sim.physics.tasks import (PHASE_REACH, PHASE_RETURN, ReachSettings, TaskSettings,
                                        default_task, fitness_fw, fitness_max, fsm_phase, make_schedule,
                                        sample_reach_target)


def test_fitness_eq6_by_hand():
    task = TaskSettings(name="standing", seconds=1.0, weights={"com": 2.0, "feet": 1.0},
                        scales={"com": 0.5, "feet": 1.0})
    errors = {"com": np.array([0.0, 0.5, 1.0]), "feet": np.array([0.0, 1.0, 3.0])}
    f = fitness_fw(errors, task, survived_steps=[10, 10, 5], total_steps=10)
    # f = 100 * dt/T * (1 + 2/(1 + com/0.5)) * (1 + 1/(1 + feet))
    expected = [100 * 1.0 * 3.0 * 2.0, 100 * 1.0 * 2.0 * 1.5, 100 * 0.5 * (1 + 2 / 3) * 1.25]
    np.testing.assert_allclose(f, expected, rtol=1e-12)
    assert fitness_max(task) == pytest.approx(600.0)


def test_fitness_nonfinite_errors_earn_no_bonus_and_never_a_nan():
    """A NaN or infinite error gives its objective the factor 1 (no bonus), never a NaN fitness.
    (Episodes that go non-finite fail as diverged with fitness 0: tests/test_train.py.)"""
    task = default_task("posing")      # weights rest_pose 1, rest_pose_end 2
    errors = {"rest_pose": np.array([np.nan, np.inf, 0.0]), "rest_pose_end": np.array([0.0, 0.0, np.nan])}
    f = fitness_fw(errors, task, [150, 150, 150], 150)
    assert np.all(np.isfinite(f))
    assert f[0] == f[1] == pytest.approx(100 * 1 * (1 + 2.0))      # rest_pose: no bonus; rest_pose_end: full
    assert f[2] == pytest.approx(100 * (1 + 1.0) * 1)                # rest_pose: full; rest_pose_end: no bonus


def test_each_task_adds_to_its_predecessor():
    posing, standing, reaching = (default_task(n) for n in ("posing", "standing", "reaching"))
    assert set(posing.weights) == {"rest_pose", "rest_pose_end"}
    assert set(standing.weights) == set(posing.weights) | {"com", "feet"}
    assert set(reaching.weights) == set(standing.weights) | {"reach", "torque"}
    assert standing.pushes is not None and posing.pushes is None
    assert reaching.reach is not None
    # the posing target is not the starting (rest) pose
    assert any(abs(v) > 0.1 for v in posing.target_pose.values())


def test_fsm_alternates_reach_and_return():
    r = ReachSettings(reach_seconds=1.0, return_seconds=0.5, first_phase_seconds=0.2)
    hz = 10
    phases = [fsm_phase(k, hz, r) for k in range(40)]
    assert phases[:2] == [PHASE_RETURN] * 2
    assert phases[2:12] == [PHASE_REACH] * 10
    assert phases[12:17] == [PHASE_RETURN] * 5
    assert phases[17:27] == [PHASE_REACH] * 10


def test_schedule_is_seeded_and_targets_are_reachable():
    task = default_task("reaching")
    a = make_schedule(task, 50, seed=7, seconds=12.5)
    b = make_schedule(task, 50, seed=7, seconds=12.5)
    c = make_schedule(task, 50, seed=8, seconds=12.5)
    np.testing.assert_array_equal(a.phase, b.phase)
    np.testing.assert_array_equal(a.target_rel, b.target_rel)
    assert not np.array_equal(a.target_rel, c.target_rel)
    starts = [k for k in range(1, len(a.phase)) if a.phase[k] == PHASE_REACH and a.phase[k - 1] != PHASE_REACH]
    assert len(starts) == 3
    rng = np.random.default_rng(0)
    r = task.reach
    for _ in range(200):
        t = sample_reach_target(rng, r)
        assert r.distance_min - 1e-9 <= np.linalg.norm(t) <= r.distance_max + 1e-9
        assert t[1] < 0  # in front of the character (it faces -y)


def test_pushes_every_interval_within_ranges():
    task = default_task("standing")
    p = task.pushes
    s = make_schedule(task, 50, seed=3, seconds=10.0)
    starts = [q.start_step for q in s.pushes]
    assert starts == [50, 150, 250, 350, 450]
    for q in s.pushes:
        mag = math.hypot(q.force[0], q.force[1])
        assert p.force_min <= mag <= p.force_max and q.force[2] == 0.0
        assert round(p.duration_min * 50) <= q.steps <= round(p.duration_max * 50)
    k = s.pushes[0].start_step
    assert np.allclose(s.force_at(k), s.pushes[0].force)
    assert np.allclose(s.force_at(k - 1), 0.0)


def test_task_settings_round_trip_and_validation():
    t = default_task("reaching")
    again = TaskSettings.from_dict(t.to_dict())
    assert again == t
    bad = t.to_dict()
    bad["weights"]["wobble"] = 1.0
    with pytest.raises(ValueError, match="unknown objective 'wobble'"):
        TaskSettings.from_dict(bad)
    with pytest.raises(ValueError, match="unknown task"):
        TaskSettings.from_dict({**t.to_dict(), "name": "dancing"})
    with pytest.raises(ValueError, match="unknown pushes setting.*nonsense"):
        TaskSettings.from_dict({**default_task("standing").to_dict(), "pushes": {"force_min": 1.0, "nonsense": 2}})
    with pytest.raises(ValueError, match="unknown task setting.*colour"):
        TaskSettings.from_dict({**t.to_dict(), "colour": "red"})


def test_dof_groups_follow_the_roles():
    from blender_hierneat.sim.rig.spec import RigSpec
    from blender_hierneat.sim.physics.tasks import dof_groups, match_dofs
    from conftest import DEFAULT_RIG

    spec = RigSpec.load(DEFAULT_RIG)
    g = dof_groups(spec)
    assert g["@right_arm"] == ["elbow_r", "shoulder_r_x", "shoulder_r_y", "shoulder_r_z"]
    assert "knee_l" in g["@legs"] and "toes_r" in g["@legs"] and "abdomen_x" not in g["@legs"]
    assert set(g["@trunk"]) == {f"{b}_{a}" for b in ("abdomen", "chest") for a in "xyz"}
    J = match_dofs(spec, ["*", "!@right_arm"])
    assert len(J) == 31 - 4 and "elbow_l" in J and "elbow_r" not in J
    assert match_dofs(spec, ["knee_*"]) == ["knee_l", "knee_r"]
    with pytest.raises(ValueError, match="unknown DoF group"):
        match_dofs(spec, ["@tail"])


def test_trunk_ends_at_the_chest_the_arms_hang_from():
    """A rig with a neck of its own (four-segment spine, clavicles, neck, head): its trunk is the
    spine up to the chest the clavicles hang from, not the neck (the default humanoid's head
    sits on its chest, so its trunk is abdomen and chest)."""
    import rig_variants
    from blender_hierneat.sim.physics.tasks import dof_groups

    spec = rig_variants.large_as_user_rig()
    assert spec.body("clavicle_r").parent == "thorax_upper" and spec.body("neck").parent == "thorax_upper"
    trunk = dof_groups(spec)["@trunk"]
    assert {d.rsplit("_", 1)[0] for d in trunk} == {"lumbar", "thorax_lower", "thorax_upper"}


def test_seed_connections_start_every_genome_at_zero():
    from blender_hierneat.sim.control.controller import build_network, task_inputs
    from blender_hierneat.sim.neat import Evolution, make_neat_config
    from blender_hierneat.sim.physics.layout import make_layout
    from blender_hierneat.sim.rig.spec import RigSpec
    from blender_hierneat.sim.training.settings import TrainSettings
    from blender_hierneat.sim.training.trainer import add_seed_connections, seed_pairs
    from conftest import DEFAULT_RIG

    spec = RigSpec.load(DEFAULT_RIG)
    layout = make_layout(spec.dof_names)
    reach = seed_pairs(spec, layout, default_task("reaching"), task_inputs(layout, "reaching"))
    arm = {spec.dof_names.index(d) for d in ("elbow_r", "shoulder_r_x", "shoulder_r_y", "shoulder_r_z")}
    non_bias = [(i, o) for i, o in reach if i != -1]
    assert {o for _, o in non_bias} == arm
    assert {layout.inputs[-i - 1] for i, _ in non_bias} == {"reach", "target:x", "target:y", "target:z",
                                                           "hand_error:x", "hand_error:y", "hand_error:z",
                                                           "hand_error_sum:x", "hand_error_sum:y",
                                                           "hand_error_sum:z"}
    stand = seed_pairs(spec, layout, default_task("standing"), task_inputs(layout, "standing"))
    # posing and standing never read the reach inputs
    assert not any(layout.inputs[-i - 1].startswith(("reach", "target:", "hand_error")) for i, _ in stand)
    # every genome of a fresh population gets them, enabled, at weight 0 -- except where its own
    # random initial connections (TRAINING_NEAT "partial_direct 0.02") already hold that pair:
    # that connection keeps its random weight (add_seed_connections adds only missing pairs)
    settings = TrainSettings(population=10)
    evo = Evolution.create(make_neat_config(layout.n_inputs, layout.n_outputs, settings.neat_settings("reaching")), 3)
    before = {g.key: set(g.connections) for _, g in evo.genomes()}
    add_seed_connections(evo, reach)
    genomes = [g for _, g in evo.genomes()]
    assert len(genomes) == 10
    for g in genomes:
        for key in reach:
            assert g.connections[key].enabled
            assert (g.connections[key].weight == 0.0) == (key not in before[g.key])
    # so the added seeds, on their own, change nothing: they add exactly 0 to every output
    for g in genomes:
        for key in [k for k in g.connections if k not in set(reach) or k in before[g.key]]:
            del g.connections[key]
    x = np.random.default_rng(0).normal(size=(len(genomes), layout.n_inputs))
    out = build_network(layout, [], candidates=genomes, candidate_inputs=task_inputs(layout, "reaching")).activate(x)
    assert np.all(out == 0.0)


def test_reaching_reads_only_the_reach_inputs_so_it_adds_nothing_outside_a_reach_phase():
    from blender_hierneat.sim.control.controller import build_network, task_inputs
    from blender_hierneat.sim.neat import Evolution, make_neat_config
    from blender_hierneat.sim.physics.layout import CONTROL_INPUTS, make_layout
    from blender_hierneat.sim.rig.spec import RigSpec
    from blender_hierneat.sim.training.settings import TrainSettings
    from conftest import DEFAULT_RIG

    spec = RigSpec.load(DEFAULT_RIG)
    layout = make_layout(spec.dof_names)
    reaching = default_task("reaching")
    assert task_inputs(layout, reaching) == list(CONTROL_INPUTS)
    assert task_inputs(layout, "reaching") == list(layout.inputs)            # a task without inputs: all
    base = TrainSettings(baseline=True)
    assert task_inputs(layout, base.stage_task(base.stages()[0][0])) == list(layout.inputs)
    # genomes with random initial connections from every kind of input (partial_direct 0.5)
    s = TrainSettings(population=6, neat={"initial_connection": "partial_direct 0.5"})
    s.module_neat["reaching"]["initial_connection"] = "partial_direct 0.5"     # its default: seeds alone
    evo = Evolution.create(make_neat_config(layout.n_inputs, layout.n_outputs, s.neat_settings("reaching")), 5)
    genomes = [g for _, g in evo.genomes()]
    assert all(any(layout.inputs[-i - 1] not in CONTROL_INPUTS for i, _ in g.connections if i < 0) for g in genomes)
    x = np.random.default_rng(1).normal(size=(len(genomes), layout.n_inputs))
    x[:, [layout.index(n) for n in CONTROL_INPUTS]] = 0.0                    # not reaching: all 0
    net = build_network(layout, [], candidates=genomes, candidate_inputs=task_inputs(layout, reaching))
    assert np.all(net.activate(x) == 0.0)
    x[:, layout.index("hand_error:x")] = 1.0
    assert np.any(net.activate(x) != 0.0)
    # and with hidden nodes: they have no bias in a reaching module, so 0 in is still 0 out
    reach_neat = s.neat_settings("reaching")
    assert reach_neat.bias_init_stdev == reach_neat.bias_mutate_rate == reach_neat.bias_replace_rate == 0.0
    config = make_neat_config(layout.n_inputs, layout.n_outputs, reach_neat)
    evo = Evolution.create(config, 6)
    grown = []
    for _, g in evo.genomes():
        for _ in range(6):
            g.mutate_add_node(config.genome_config)
            g.mutate(config.genome_config)
        grown.append(g)
    assert any(len(g.nodes) > layout.n_outputs for g in grown)
    x[:, layout.index("hand_error:x")] = 0.0
    net = build_network(layout, [], candidates=grown, candidate_inputs=task_inputs(layout, reaching))
    assert np.all(net.activate(x) == 0.0)
    with pytest.raises(ValueError, match="match none"):
        task_inputs(layout, TaskSettings(name="reaching", seconds=1.0, inputs=["nothing:*"]))
