"""benchmarks/paper_study.py's analysis of saved raw figures (no training): the curves over seeds of runs
that stop at their targets after different numbers of generations, the module boundaries, and the page and
figure ``--from-json`` writes."""

import importlib.util
import json
import os

import numpy as np
import pytest

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")


@pytest.fixture(scope="module")
def study():
    spec = importlib.util.spec_from_file_location("paper_study", os.path.join(ROOT, "benchmarks", "paper_study.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _run(modules_gens, scores, baseline=False, seconds=2.0):
    """A run's raw figures: ``modules_gens`` [(module, generations)], one final-task score a generation."""
    gens, cpu = [], 0.0
    mods = [m for m, n in modules_gens for _ in range(n)]
    assert len(mods) == len(scores)
    for k, (m, y) in enumerate(zip(mods, scores)):
        cpu += seconds / 2
        gens.append({"module": m, "generation": k, "best": y, "mean": y / 2, "species": 1 + k % 2,
                     "best_hidden": 0, "best_connections": 80 + k, "seconds": seconds, "fitness_max": 1.0,
                     "cpu": cpu, "final_task": y})
    final = {"posing_rms_rad": 0.03, "standing_survival": 0.95, "reach_error_m": 0.02, "reach_falls": 0}
    return {"name": "baseline" if baseline else "hierarchy", "baseline": baseline, "generations": gens,
            "wall_s": seconds * len(gens) + 5, "cpu_s": cpu, "loadavg_start": 1.0, "loadavg_end": 1.2,
            "stopped": "budget", "final": final, "pd_alone_survival": 0.5,
            "modules": [{"name": m, "hidden": 0, "connections": 80} for m, _ in modules_gens]}


def test_a_run_that_stopped_is_held_at_its_last_value_so_the_median_is_over_every_seed(study):
    short = _run([("posing", 1), ("standing", 1)], [0.1, 0.2])
    long = _run([("posing", 2), ("standing", 2)], [0.1, 0.3, 0.5, 0.7])
    x, med, q1, q3 = study.curves([short, long], "generation")
    assert list(x) == [1, 2, 3, 4]
    assert med.tolist() == pytest.approx([0.1, 0.25, 0.35, 0.45])     # the short run stays at 0.2
    x, med, _, _ = study.curves([short, long], "time")
    assert x[-1] == pytest.approx(8.0)                                   # to the longest run's end
    assert med[-1] == pytest.approx(0.45)
    x, med, _, _ = study.band([short, long], "best_connections")
    assert med.tolist() == pytest.approx([80, 81, 81.5, 82])            # 81 held, against 82 and 83


def test_module_boundaries_are_each_runs_own_then_the_median(study):
    a = _run([("posing", 1), ("standing", 2), ("reaching", 1)], [0.1] * 4)
    b = _run([("posing", 3), ("standing", 2), ("reaching", 1)], [0.1] * 6)
    bounds = study.module_boundaries([a, b])
    assert [m for m, *_ in bounds] == ["standing", "reaching"]
    (_, k1, t1, c1), (_, k2, t2, c2) = bounds
    assert (k1, k2) == (2.0, 4.0)               # after generation 1 and 3; after 3 and 5
    assert (t1, t2) == (4.0, 8.0)               # 2 s generations
    assert (c1, c2) == (2.0, 4.0)


def test_from_json_writes_the_page_and_the_figure_of_runs_of_different_lengths(study, tmp_path):
    seeds = []
    for seed, (hg, bg) in enumerate(((3, 9), (5, 10)), start=1):
        h = _run([("posing", 1), ("standing", 1), ("reaching", hg - 2)], list(np.linspace(0.1, 0.5, hg)))
        b = _run([("baseline_reaching", bg)], list(np.linspace(0.05, 0.4, bg)), baseline=True)
        seeds.append({"seed": seed, "arms": {"hierarchy": h, "baseline": b}})
    raw = {"command": "paper_study.py --full", "full": True, "population": 100,
           "generations": {"posing": 30, "standing": 50, "reaching": 80}, "budget_label": "population 100",
           "arms": ["hierarchy", "baseline"], "arm_settings": {}, "base_overrides": {}, "score_episodes": 3,
           "check_every": 4, "check_trials": 10, "final_trials": 20, "machine": "test", "seeds": seeds}
    src = tmp_path / "raw.json"
    src.write_text(json.dumps(raw))
    md, png, out = tmp_path / "page.md", tmp_path / "fig.png", tmp_path / "merged.json"
    study.main(["--from-json", str(src), "--json", str(out), "--md", str(md), "--png", str(png), "--study-only"])
    text = md.read_text()
    assert text.startswith("# The paper, measured: hierarchical vs baseline over seeds\n")
    assert f"--from-json {out} --md {md} --png {png} --study-only" in text
    assert "![Figure 2 over seeds](fig.png)" in text
    assert "Push recovery" not in text                                  # --study-only
    assert "This is the default training budget." in text
    assert png.stat().st_size > 10_000
    merged = json.loads(out.read_text())
    assert merged["summary"]["hierarchy"]["generations"] == [3, 5]
    assert merged["summary"]["baseline"]["final_task_end"] == pytest.approx([0.4, 0.4])


def test_an_arm_run_on_fewer_seeds_is_named_with_its_seed_count_and_compared_on_its_own_seeds(study, tmp_path):
    def raw_of(seeds, arms):
        return {"command": "paper_study.py --full --seeds " + ",".join(map(str, seeds)), "full": True, "population": 100,
                "generations": {"posing": 30, "standing": 50, "reaching": 80}, "budget_label": "population 100",
                "arms": list(arms), "arm_settings": {}, "base_overrides": {}, "score_episodes": 3,
                "check_every": 4, "check_trials": 10, "final_trials": 20, "machine": "test",
                "seeds": [{"seed": s, "arms": {n: f(s) for n, f in arms.items()}} for s in seeds]}

    def hier(score):
        return lambda s: _run([("posing", 1), ("standing", 1), ("reaching", 2)], [0.1, 0.2, 0.3, score * s])

    main = raw_of([1, 2, 3], {"hierarchy": hier(0.1),
                              "baseline": lambda s: _run([("baseline_reaching", 5)], [0.1] * 5, baseline=True)})
    extra = raw_of([1, 2], {"speciated": hier(0.2)})
    lone = raw_of([3], {"slow": hier(0.05)})
    extra["arm_settings"] = {"speciated": {"neat": {"compatibility_threshold": 2.0}}}
    a, b, c = tmp_path / "a.json", tmp_path / "b.json", tmp_path / "c.json"
    a.write_text(json.dumps(main))
    b.write_text(json.dumps(extra))
    c.write_text(json.dumps(lone))
    md, png, out = tmp_path / "page.md", tmp_path / "fig.png", tmp_path / "merged.json"
    study.main(["--from-json", f"{a},{b},{c}", "--json", str(out), "--md", str(md), "--png", str(png), "--study-only"])
    text = md.read_text()
    assert "- Seeds 1, 2, 3 (`speciated` on seeds 1, 2 only; `slow` on seed 3 only);" in text
    assert "| | hierarchy (3 seeds) | baseline (3 seeds) | speciated (2 seeds) | slow (1 seed) |" in text
    assert "| target | hierarchy (3 seeds) | baseline (3 seeds) | speciated (2 seeds) | slow (1 seed) |" in text
    # against the hierarchy on the seeds both ran: 0.1, 0.2 against 0.2, 0.4
    assert "**Hierarchy vs speciated** on the final task (fitness / max, 2 seeds)" in text
    assert "The hierarchy is ahead in 0 of 2 seeds at equal time" in text
    assert "**Hierarchy vs slow** on the final task (fitness / max, 1 seed):" in text
    merged = json.loads(out.read_text())
    assert merged["commands"] == ["paper_study.py --full --seeds 1,2,3", "paper_study.py --full --seeds 1,2",
                                  "paper_study.py --full --seeds 3"]
    assert merged["summary"]["speciated"]["seeds"] == 2
