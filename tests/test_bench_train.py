"""bench-train's bookkeeping on a tiny budget (the figures themselves come from the benchmark, not a test)."""

import json

import pytest

from blender_hierneat.sim.bench.training import run_bench_train
from blender_hierneat.sim.rig.spec import RigSpec
from blender_hierneat.sim.training.settings import TrainSettings
from conftest import DEFAULT_RIG


def test_bench_train_reports_each_seed_and_module_and_writes_their_files(tmp_path, capsys):
    import sys

    spec = RigSpec.load(DEFAULT_RIG)
    settings = TrainSettings(modules=["posing"], population=8, generations={"posing": 2}, validation_trials=2,
                             final_candidates=1, final_episodes=1, check_every=1, targets={"posing_rms_rad": 0.5})
    r = run_bench_train(spec, [3, 4], workers=1, settings=settings, out=sys.stdout, out_dir=str(tmp_path))
    assert r["runs"] == 2 and r["targets_met"] == 2
    for run in r["per_seed"]:
        (posing,) = run["modules"]
        assert posing["module"] == "posing" and posing["target_met"] and posing["generations"] == 1
        # at most 8 genomes x 3 s of posing (a failed one stops early), the choice (1 x 1 episode),
        # and the 2 validation episodes (full length: the posing figure is taken at the end)
        assert 2 * 600 < posing["physics_steps"] <= (8 + 1 + 2) * 600
        assert posing["simulated_s"] == round(posing["physics_steps"] * 0.005, 1)
        assert run["raw_rollout_s"] > 0
        # the report rounds wall_s and raw_rollout_s to 0.01 s: allow exactly that rounding (tiny runs)
        ratio = run["wall_s"] / run["raw_rollout_s"]
        slack = ratio * (0.005 / run["wall_s"] + 0.005 / run["raw_rollout_s"]) + 0.0005
        assert run["over_raw_rollout"] == pytest.approx(ratio, abs=slack)
        assert (tmp_path / f"controller_seed{run['seed']}.json").exists()
    lines = capsys.readouterr().out.splitlines()
    assert [l.split(":")[0] for l in lines if l.startswith("seed ")] == ["seed 3", "seed 4"]
    json.dumps(r)   # one JSON line's worth


def test_the_baseline_clock_stops_a_run_as_its_cap_does():
    from blender_hierneat.sim.training.trainer import Trainer

    spec = RigSpec.load(DEFAULT_RIG)
    s = TrainSettings(modules=["posing"], population=8, generations={"posing": 5}, stop_at_targets=False,
                      final_candidates=1, final_episodes=1)
    ctl = Trainer(spec, s, workers=1, time_limit_s=0.0).run()
    assert len(ctl.modules[0].history) == 1      # one generation, then the clock


def test_a_reaching_check_that_misses_its_reach_target_skips_the_standing_episodes():
    from blender_hierneat.sim.training.events import EventLog, target_line
    from blender_hierneat.sim.training.trainer import Trainer

    spec = RigSpec.load(DEFAULT_RIG)
    s = TrainSettings(modules=["posing", "reaching"], population=8, generations={"posing": 1, "reaching": 1},
                      validation_trials=2, final_candidates=1, final_episodes=1,
                      tasks={"reaching": {"seed_weights": "zero"}})    # from the kinematic prior it would reach
    done = []

    class Log(EventLog):
        def emit(self, type_, **f):
            if type_ == "module_done":
                done.append(f)
            return super().emit(type_, **f)

    Trainer(spec, s, workers=1, events=Log(progress=False)).run()
    reaching = done[-1]
    assert reaching["module"] == "reaching" and not reaching["target_met"]
    assert reaching["figures"]["reach_error_m"] > 0.05       # one generation does not reach
    assert "standing_survival" not in reaching["figures"]
    assert "standing_survival not measured (target >= 0.9" in target_line(reaching)


def test_a_stop_file_ends_a_cli_run_at_its_next_generation_as_done(tmp_path):
    """The main job's baseline runs beside the hierarchy and stops when the hierarchy is done."""
    from blender_hierneat.sim import cli
    from blender_hierneat.sim.control.controller import Controller

    stop = tmp_path / "stop"
    stop.write_text("now\n")
    out, events = tmp_path / "c.json", tmp_path / "e.jsonl"
    code = cli.main(["train", "--baseline", "--modules", "posing,standing", "--population", "8",
                     "--generations", "5", "--workers", "1", "--out", str(out), "--events", str(events),
                     "--stop-file", str(stop), "--quiet"])
    assert code == 0
    ctl = Controller.load(str(out))
    assert [m.name for m in ctl.modules] == ["baseline_standing"]
    # the watcher is a thread: generation 0 may finish before it sees the file, but never a 10-generation budget
    assert 1 <= len(ctl.modules[0].history) <= 2
    types = [json.loads(l)["type"] for l in events.read_text().splitlines()]
    assert types[-1] == "done"


def test_a_reach_error_must_clear_its_target_by_the_margin_as_a_survival_must():
    from blender_hierneat.sim.control.playback import target_met

    from blender_hierneat.sim.control.playback import DEFAULT_TARGETS

    t = DEFAULT_TARGETS["reach_error_m"]
    figs = {"reach_error_m": t - 0.002, "reach_error_se_m": 0.004, "reach_falls": 0, "standing_survival": 1.0}
    assert target_met("reaching", figs)                                  # evaluate: the figure itself
    assert not target_met("reaching", figs, trials=40, margin_se=1.0)   # training's check: t + 0.002 > t
    assert target_met("reaching", {**figs, "reach_error_m": t - 0.005}, trials=40, margin_se=1.0)
    assert not target_met("reaching", {**figs, "reach_falls": 1})
