"""The paper's Figure 2, measured over seeds: hierarchical vs baseline (docs/paper.md, docs/paper_fig2.png).

    .venv/bin/python benchmarks/paper_study.py --seeds 1,2,3,4,5 [--population 40]
        [--generations posing=8,standing=12,reaching=20] [--full] [--budget wall|cpu] [--arm NAME=settings.json ...]
        [--json docs/paper_study.json] [--from-json docs/paper_study.json]

Per seed, in turn (so that the machine's load hits both alike): the hierarchy
(posing -> standing -> reaching, the given budget), then the baseline (one
network evolved from scratch on the final, reaching objectives) for at least
the generations and CPU time the hierarchy used (and with ``--budget wall``, the
default, generation times adding up to the hierarchy's whole-run wall time), and
at most 3x the hierarchy's generation caps. ``--full`` is the default training budget (population 100,
30/50/80 generations). ``--arm`` adds a hierarchical arm whose settings are
the study's plus the overrides in a JSON file (e.g. NEAT compatibility
settings), run on the same seeds.

After each run, and not charged to its time: every generation's best genome
(with the modules frozen under it, all switched on) is scored on the *final*
task (the reaching task's objectives, ``--score-episodes`` held-out episodes,
the same for every run), so all curves share one y-axis; every
``--check-every`` generations (and at each module's last) the controller so far
is checked against the behaviour targets on ``--check-trials`` held-out trials
(posing RMS <= 0.05 rad; standing >= 90 % survival under the default pushes
and above PD alone; reaching median <= 5 cm with no falls), which gives the
time and generations to each target.  Held-out seeds are small integers from
700000 up; training derives its episode seeds by sha256.

``--from-json`` only rewrites docs/paper.md and the figure from saved raw
figures (it also folds in docs/robustness.json, docs/push_study.json and docs/push_limits.json when
they exist).
"""
from __future__ import annotations

import argparse
import copy
import json
import os
import platform
import sys
import time
from dataclasses import replace

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
sys.path.insert(0, ROOT)

import numpy as np  # noqa: E402

from blender_hierneat.sim.control.controller import build_network, task_inputs  # noqa: E402
from blender_hierneat.sim.control.playback import ZeroNet  # noqa: E402
from blender_hierneat.sim.physics.tasks import PushSettings, ReachSettings, fitness_max, make_schedule  # noqa: E402
from blender_hierneat.sim.rig.files import find_rig  # noqa: E402
from blender_hierneat.sim.rig.spec import RigSpec  # noqa: E402
from blender_hierneat.sim.util.jsonio import atomic_write_text  # noqa: E402
from blender_hierneat.sim.training.events import EventLog  # noqa: E402
from blender_hierneat.sim.training.plot import save_figure  # noqa: E402
from blender_hierneat.sim.training.trainer import Cancelled, Trainer, TrainSettings  # noqa: E402

DOCS = os.path.join(ROOT, "docs")
HELD_OUT = 700000                  # first held-out episode seed
TARGETS = {"posing_rms_rad": 0.05, "standing_survival": 0.90, "reach_error_m": 0.05}
BASELINE_CAP = 3                   # the baseline runs at most this many times the hierarchy's generation caps


# ---------------------------------------------------------------- training with a record
class StudyLog(EventLog):
    """An event file that also keeps the generation events and the CPU time at each."""

    def __init__(self, path, on_generation=None):
        super().__init__(path, progress=False)
        self.rows = []
        self.on_generation = on_generation
        self.cpu0 = time.process_time()

    def emit(self, type_, **fields):
        ev = super().emit(type_, **fields)
        if type_ == "generation":
            self.rows.append({**ev, "cpu": time.process_time() - self.cpu0})
            if self.on_generation is not None:
                self.on_generation(self.rows)
        return ev


class RecordingTrainer(Trainer):
    """A Trainer that keeps every generation's best genome (and how many modules were frozen under it)."""

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.record = []

    def _fitness_function(self, stage, task):
        inner = super()._fitness_function(stage, task)

        def fitness(items, config):
            inner(items, config)
            self.record.append({"stage": stage, "task": task.name, "n_frozen": len(self.frozen),
                                "genome": copy.deepcopy(self.final_pool[0])})
        return fitness


def train_arm(spec, settings: TrainSettings, events_path: str, workers: int, budget=None):
    """Run one arm; ``budget``: (generations, wall s or None, cpu s) the run must reach before it stops
    (then it stops after the generation that reaches all three, or at its generation cap)."""
    holder = {}

    def on_generation(rows):
        if budget is None:
            return
        gens, wall, cpu = budget
        if len(rows) >= gens and (wall is None or sum(r["seconds"] for r in rows) >= wall) and rows[-1]["cpu"] >= cpu:
            holder["trainer"].cancel_requested.set()

    if os.path.exists(events_path):
        os.remove(events_path)
    log = StudyLog(events_path, on_generation)
    t = RecordingTrainer(spec, settings, workers=workers, events=log)
    holder["trainer"] = t
    t0, c0 = time.monotonic(), time.process_time()
    load0 = os.getloadavg()[0]
    try:
        ctl = t.run()
        stopped = "budget"
    except Cancelled:
        ctl = t.controller(partial=True)
        stopped = "matched the hierarchy"
    log.close()
    run = {"wall_s": round(time.monotonic() - t0, 2), "cpu_s": round(time.process_time() - c0, 2),
           "loadavg_start": round(load0, 2), "loadavg_end": round(os.getloadavg()[0], 2), "stopped": stopped,
           "generations": [{k: r[k] for k in ("module", "generation", "best", "mean", "species", "best_hidden",
                                              "best_connections", "seconds", "fitness_max")}
                           | {"cpu": round(r["cpu"], 3)} for r in log.rows]}
    return t, ctl, run


# ---------------------------------------------------------------- scoring (not charged to the runs)
def _networks(trainer, record, final_modules=None):
    """(net, count) per group of generations that share their frozen modules, in record order."""
    groups, order = {}, []
    for i, r in enumerate(record):
        key = (r["stage"], r["n_frozen"])
        if key not in groups:
            groups[key] = []
            order.append(key)
        groups[key].append(i)
    return [(key, groups[key]) for key in order]


def score_final_task(trainer, record, final_task, episodes: int) -> list:
    """Each record's genome (with its frozen modules, all on) on the final task: fitness / max, mean of episodes."""
    hz, fmax = trainer.sim.control_hz, fitness_max(final_task)
    scores = [None] * len(record)
    for (stage, n_frozen), idx in _networks(trainer, record):
        genomes = [record[i]["genome"] for i in idx]
        net = build_network(trainer.layout, trainer.frozen[:n_frozen], candidates=genomes,
                            candidate_inputs=task_inputs(trainer.layout, trainer.settings.stage_task(stage)))
        total = np.zeros(len(idx))
        for e in range(episodes):
            sched = make_schedule(final_task, hz, HELD_OUT + e)
            total += trainer.runner.run(net, len(idx), final_task, sched).fitness
        for j, i in enumerate(idx):
            scores[i] = round(float(total[j] / episodes / fmax), 5)
    return scores


def behaviour(trainer, frozen, genomes, task, trials: int, pd_survival: float) -> list:
    """Behaviour figures of each genome on top of ``frozen`` (all on), as evaluate_controller
    measures them: posing RMS (median), standing survival (10 s, default pushes), reach error
    (median of the reach ends, 3 cycles) and falls while reaching; and which targets are met.
    ``task``: the genomes' own task (it says which inputs they read)."""
    s, hz, n = trainer.settings, trainer.sim.control_hz, len(genomes)
    net = build_network(trainer.layout, frozen, candidates=[g for _ in range(trials) for g in genomes],
                        candidate_inputs=task_inputs(trainer.layout, task))
    seeds = [HELD_OUT + 1000 + t for t in range(trials)]

    def run(task, seconds, offset, terminate=True):
        scheds = [make_schedule(task, hz, sd + offset, seconds=seconds) for sd in seeds for _ in range(n)]
        return trainer.runner.run(net, n * trials, task, scheds, terminate=terminate)

    posing = s.task("posing")
    rms = run(posing, posing.seconds, 0, terminate=False).pose_rms_end.reshape(trials, n)
    standing = replace(s.task("standing"), pushes=s.task("standing").pushes or PushSettings())
    stood = (run(standing, 10.0, 1).failure == 0).reshape(trials, n)
    reaching = s.task("reaching")
    r = reaching.reach or ReachSettings()
    res = run(replace(reaching, reach=r, pushes=None), r.first_phase_seconds + 3 * (r.reach_seconds + r.return_seconds), 2)
    out = []
    for i in range(n):
        ends = [e for t in range(trials) for e in res.reach_end_errors[t * n + i]]
        falls = int(sum(res.failure[t * n + i] != 0 for t in range(trials)))
        fig = {"posing_rms_rad": round(float(np.median(rms[:, i])), 5),
               "standing_survival": round(float(stood[:, i].mean()), 4),
               "reach_error_m": round(float(np.median(ends)), 4) if ends else None, "reach_falls": falls}
        fig["met"] = {"posing": fig["posing_rms_rad"] <= TARGETS["posing_rms_rad"],
                      "standing": fig["standing_survival"] >= TARGETS["standing_survival"]
                      and fig["standing_survival"] > pd_survival,
                      "reaching": fig["reach_error_m"] is not None and fig["reach_error_m"] <= TARGETS["reach_error_m"]
                      and falls == 0}
        out.append(fig)
    return out


def pd_alone_survival(trainer, trials: int) -> float:
    s, hz = trainer.settings, trainer.sim.control_hz
    standing = replace(s.task("standing"), pushes=s.task("standing").pushes or PushSettings())
    scheds = [make_schedule(standing, hz, HELD_OUT + 1000 + t + 1, seconds=10.0) for t in range(trials)]
    res = trainer.runner.run(ZeroNet(trainer.layout.n_outputs), trials, standing, scheds)
    return round(float(np.mean(res.failure == 0)), 4)


def check_targets(trainer, record, trials: int, every: int, pd_survival: float) -> dict:
    """Behaviour figures of the generations checked (every ``every``-th and each module's last)."""
    checked = {}
    for (stage, n_frozen), idx in _networks(trainer, record):
        pick = [i for k, i in enumerate(idx) if (k + 1) % every == 0 or k == len(idx) - 1]
        figs = behaviour(trainer, trainer.frozen[:n_frozen], [record[i]["genome"] for i in pick],
                         trainer.settings.stage_task(stage), trials, pd_survival)
        checked.update({i: f for i, f in zip(pick, figs)})
    return checked


def network_size(genome, n_outputs: int) -> dict:
    return {"hidden": len(genome.nodes) - n_outputs,
            "connections": sum(1 for c in genome.connections.values() if c.enabled)}


# The paper's start, for every arm: reaching's seed connections at weight 0 (not the kinematic prior
# that is the product's default since 2026-12-17), so the study measures the paper's method.
PAPER_START = {"tasks": {"reaching": {"seed_weights": "zero"}}}


def with_overrides(settings: dict, overrides: dict) -> dict:
    """TrainSettings dict + overrides; the dict-valued settings (neat, module_neat, tasks) are merged key by key."""
    out = dict(settings)
    for k, v in overrides.items():
        out[k] = {**out[k], **v} if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def study_seed(spec, base: TrainSettings, seed: int, arms: list, a, out_dir: str) -> dict:
    """All arms of one seed: hierarchy first (its time is the baseline's budget)."""
    result = {"seed": seed, "arms": {}}
    hier_budget = None
    for name, overrides in arms:
        d = with_overrides(base.to_dict(), overrides)
        d["seed"] = seed
        is_baseline = name == "baseline"
        if is_baseline:
            d["baseline"] = True
        settings = TrainSettings.from_dict(d)
        budget = None
        if is_baseline:
            gens, wall, cpu = hier_budget
            # at least the generations, training time and CPU time the hierarchy used (it may stop at its
            # targets before its caps), at most BASELINE_CAP times the hierarchy's generation caps
            settings.generations = {m: base.generations[m] * BASELINE_CAP for m in base.modules}
            budget = (gens, wall if a.budget == "wall" else None, cpu)
        print(f"seed {seed} {name}: training", file=sys.stderr, flush=True)
        t, ctl, run = train_arm(spec, settings, os.path.join(out_dir, f"events_{name}_seed{seed}.jsonl"),
                                a.workers, budget)
        if name == "hierarchy":
            hier_budget = (len(run["generations"]), run["wall_s"], run["cpu_s"])
        t1 = time.monotonic()
        final_task = settings.stage_task(settings.stages()[-1][0])
        scores = score_final_task(t, t.record, final_task, a.score_episodes)
        pd = pd_alone_survival(t, a.check_trials)
        checks = check_targets(t, t.record, a.check_trials, a.check_every, pd)
        for i, row in enumerate(run["generations"]):
            row["final_task"] = scores[i]
            row["n_frozen"] = t.record[i]["n_frozen"]
            if i in checks:
                row["behaviour"] = checks[i]
        # the run's own result: the chosen modules (hierarchy) / the best genome (stopped baseline)
        modules = ctl.modules
        last = modules[-1]
        final_fig = behaviour(t, modules[:-1], [last.genome], last.task, a.final_trials, pd)[0]
        if is_baseline:
            run["budget_rule"] = a.budget
        run.update(name=name, baseline=is_baseline, pd_alone_survival=pd, final=final_fig,
                   modules=[{"name": m.name, **network_size(m.genome, t.layout.n_outputs)} for m in modules],
                   scoring_s=round(time.monotonic() - t1, 1), settings=settings.to_dict())
        ctl.save(os.path.join(out_dir, f"controller_{name}_seed{seed}.json"))
        result["arms"][name] = run
        print(f"seed {seed} {name}: {len(run['generations'])} generations, {run['wall_s']:.0f} s wall, "
              f"{run['cpu_s']:.0f} s cpu, final task {scores[-1]:.3f}, final {json.dumps(final_fig)}",
              file=sys.stderr, flush=True)
    return result


# ---------------------------------------------------------------- analysis
def time_to_targets(run: dict) -> dict:
    """Per target (and all three at once): the first checked generation that meets it, with its wall/cpu time."""
    out = {}
    wall = np.cumsum([g["seconds"] for g in run["generations"]])
    for target in ("posing", "standing", "reaching", "all"):
        hit = None
        for i, g in enumerate(run["generations"]):
            b = g.get("behaviour")
            if b and (all(b["met"].values()) if target == "all" else b["met"][target]):
                hit = {"generation": i + 1, "wall_s": round(float(wall[i]), 1), "cpu_s": round(g["cpu"], 1)}
                break
        out[target] = hit
    return out


def _held(values: list, n: int) -> np.ndarray:
    """``values`` extended to length ``n`` by repeating the last one (a run that stopped keeps its result)."""
    v = np.asarray(values, float)
    return np.concatenate([v, np.full(n - len(v), v[-1])]) if len(v) < n else v[:n]


def curves(runs: list, key: str):
    """(x grid, median, q25, q75) of final-task fitness over runs against generation or wall time;
    a run that stopped (at its targets or its budget) is held at its last value up to the longest run."""
    ys = [np.array([g["final_task"] for g in r["generations"]]) for r in runs]
    if key == "generation":
        n = max(len(y) for y in ys)
        x = np.arange(1, n + 1)
        m = np.stack([_held(y, n) for y in ys])
    else:
        ts = [np.cumsum([g["seconds"] for g in r["generations"]]) if key == "time"
              else np.array([g["cpu"] for g in r["generations"]]) for r in runs]
        x = np.linspace(min(t[0] for t in ts), max(t[-1] for t in ts), 200)
        m = np.stack([y[np.clip(np.searchsorted(t, x, side="right") - 1, 0, len(y) - 1)] for y, t in zip(ys, ts)])
    return x, np.median(m, axis=0), np.percentile(m, 25, axis=0), np.percentile(m, 75, axis=0)


def band(runs: list, field: str):
    n = max(len(r["generations"]) for r in runs)
    m = np.stack([_held([g[field] for g in r["generations"]], n) for r in runs])
    return np.arange(1, n + 1), np.median(m, axis=0), np.percentile(m, 25, axis=0), np.percentile(m, 75, axis=0)


def module_boundaries(runs: list) -> list:
    """Per module change of a hierarchical arm (the same sequence in every run): (module started, median over the
    runs of the generation it started after, of the training time and of the CPU time at that point). Runs that stop
    at their targets change module at different generations; each run's own boundary counts."""
    per_run = []
    for r in runs:
        mods = [g["module"] for g in r["generations"]]
        per_run.append([(k, mods[k]) for k in range(1, len(mods)) if mods[k] != mods[k - 1]])
    out = []
    for j in range(min(len(b) for b in per_run)):
        ks = [b[j][0] for b in per_run]
        out.append((per_run[0][j][1], float(np.median(ks)),
                    float(np.median([sum(g["seconds"] for g in r["generations"][:k]) for r, k in zip(runs, ks)])),
                    float(np.median([r["generations"][k - 1]["cpu"] for r, k in zip(runs, ks)]))))
    return out


COLORS = {"hierarchy": "#1f77b4", "baseline": "#d62728"}
EXTRA_COLORS = ["#2ca02c", "#9467bd", "#ff7f0e"]


def arm_color(name, names):
    if name in COLORS:
        return COLORS[name]
    return EXTRA_COLORS[[n for n in names if n not in COLORS].index(name) % len(EXTRA_COLORS)]


def plot_figure2(raw: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = raw["arms"]
    fig, axes = plt.subplots(2, 3, figsize=(16, 8.4))
    (ax_g, ax_t, ax_c), (ax_s, ax_n, ax_m) = axes
    for name in names:
        runs = [s["arms"][name] for s in raw["seeds"] if name in s["arms"]]
        c = arm_color(name, names)
        for r in runs:   # each seed thin, its whole length
            t = np.cumsum([g["seconds"] for g in r["generations"]])
            y = [g["final_task"] for g in r["generations"]]
            ax_g.plot(np.arange(1, len(y) + 1), y, color=c, alpha=0.18, lw=0.8)
            ax_t.plot(t, y, color=c, alpha=0.18, lw=0.8)
            ax_c.plot([g["cpu"] for g in r["generations"]], y, color=c, alpha=0.18, lw=0.8)
        for ax, key in ((ax_g, "generation"), (ax_t, "time"), (ax_c, "cpu")):
            x, med, q1, q3 = curves(runs, key)
            ax.plot(x, med, color=c, lw=2, label=f"{name}: median of {len(runs)} seeds" if len(runs) > 1 else f"{name}: 1 seed")
            ax.fill_between(x, q1, q3, color=c, alpha=0.2, lw=0)
        x, med, q1, q3 = band(runs, "species")
        ax_s.plot(x, med, color=c, lw=1.8, label=name)
        ax_s.fill_between(x, q1, q3, color=c, alpha=0.2, lw=0)
        x, med, q1, q3 = band(runs, "best_connections")
        ax_n.plot(x, med, color=c, lw=1.8, label=f"{name}: enabled connections")
        ax_n.fill_between(x, q1, q3, color=c, alpha=0.2, lw=0)
        x, med, q1, q3 = band(runs, "best_hidden")
        ax_n.plot(x, med * 10, color=c, lw=1.2, ls=":", label=f"{name}: hidden nodes x 10")
        if not runs[0]["baseline"]:   # module boundaries (median over seeds)
            for module, k, tb, cb in module_boundaries(runs):
                for ax, xb in ((ax_g, k + 0.5), (ax_t, tb), (ax_c, cb), (ax_s, k + 0.5), (ax_n, k + 0.5)):
                    ax.axvline(xb, color=c, alpha=0.45, lw=0.9, ls="--")
                ax_g.text(k + 1, 0.02, module, color=c, fontsize=8, rotation=90, va="bottom")
    ax_g.set_xlabel("generation (all modules)")
    ax_t.set_xlabel("training time (s, sum of generation times; shared machine)")
    ax_c.set_xlabel("CPU time of the training process (s)")
    for ax in (ax_g, ax_t, ax_c):
        ax.set_ylabel("best genome on the final task / perfect fitness")
        ax.set_ylim(0, None)
        ax.legend(fontsize=8, loc="upper left")
    ax_s.set_xlabel("generation")
    ax_s.set_ylabel("species")
    ax_s.legend(fontsize=8)
    ax_n.set_xlabel("generation")
    ax_n.set_ylabel("the generation's best genome (module being evolved)")
    ax_n.legend(fontsize=7)
    # final networks: hidden nodes and enabled connections per module (median over seeds)
    labels, hidden, conns, colors = [], [], [], []
    for name in names:
        runs = [s["arms"][name] for s in raw["seeds"] if name in s["arms"]]
        for k, m in enumerate(runs[0]["modules"]):
            labels.append(f"{name}\n{m['name']}".replace("baseline_", ""))
            hidden.append(np.median([r["modules"][k]["hidden"] for r in runs]))
            conns.append(np.median([r["modules"][k]["connections"] for r in runs]))
            colors.append(arm_color(name, names))
    xs = np.arange(len(labels))
    ax_m.bar(xs, conns, color=colors, alpha=0.75)
    for x, h, cn in zip(xs, hidden, conns):
        ax_m.text(x, cn, f"{cn:.0f}\n{h:.0f} hidden", ha="center", va="bottom", fontsize=7)
    ax_m.set_xticks(xs, labels, fontsize=7)
    ax_m.set_ylabel("enabled connections of the final module (median)")
    ax_m.set_ylim(0, max(conns) * 1.25 if conns else 1)
    fig.suptitle(f"Hierarchical vs baseline, {len(raw['seeds'])} seeds (median, interquartile band; thin: each seed). "
                 f"Budget: {raw['budget_label']}", fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, dpi=90)


def _q(values, fmt="{:.3f}"):
    v = [x for x in values if x is not None]
    if not v:
        return "–"
    if len(v) == 1:
        return fmt.format(v[0])
    return f"{fmt.format(np.median(v))} [{fmt.format(np.percentile(v, 25))}–{fmt.format(np.percentile(v, 75))}]"


def summary(raw: dict) -> dict:
    """Headline numbers per arm (medians over seeds), also written into the JSON."""
    out = {}
    for name in raw["arms"]:
        runs = [s["arms"][name] for s in raw["seeds"] if name in s["arms"]]
        hier = [s["arms"].get("hierarchy") for s in raw["seeds"] if name in s["arms"]]

        def at_time(r, t):   # final-task fitness of run r's last generation finished by wall time t
            ts = np.cumsum([g["seconds"] for g in r["generations"]])
            k = int(np.searchsorted(ts, t, side="right")) - 1
            return r["generations"][k]["final_task"] if k >= 0 else None

        tt = [time_to_targets(r) for r in runs]
        out[name] = {
            "seeds": len(runs),
            "generations": [len(r["generations"]) for r in runs],
            "wall_s": [round(sum(g["seconds"] for g in r["generations"]), 1) for r in runs],
            "run_wall_s": [r["wall_s"] for r in runs],
            "cpu_s": [r["generations"][-1]["cpu"] for r in runs],
            "final_task_end": [r["generations"][-1]["final_task"] for r in runs],
            "final_task_at_hierarchy_end": [at_time(r, sum(g["seconds"] for g in h["generations"])) if h else None
                                            for r, h in zip(runs, hier)],
            "final": [r["final"] for r in runs],
            "time_to_targets": tt,
            "targets_all_met": sum(1 for x in tt if x["all"]),
            "species_max": [max(g["species"] for g in r["generations"]) for r in runs],
            "species_mean": [round(float(np.mean([g["species"] for g in r["generations"]])), 2) for r in runs],
            "modules": [r["modules"] for r in runs],
            "loadavg": [(r["loadavg_start"], r["loadavg_end"]) for r in runs],
        }
    return out


def _tt_cell(runs_tt, target, key, limit):
    vals = [x[target][key] if x[target] else None for x in runs_tt]
    got = [v for v in vals if v is not None]
    miss = len(vals) - len(got)
    text = _q(got, "{:.0f}") if got else f"not reached within {limit}"
    return text + (f" ({miss} of {len(vals)} seeds not reached)" if got and miss else "")


def _rel(path: str) -> str:
    """``path`` as the page's commands spell it (relative to the repository when inside it)."""
    rel = os.path.relpath(os.path.abspath(path), os.path.abspath(ROOT))
    return path if rel.startswith("..") else rel


def _wall_rule(raw: dict) -> str:
    """What the seeds' baselines had to match of the hierarchy's wall time (``--budget``)."""
    rules = {s["seed"]: s["arms"]["baseline"].get("budget_rule", "wall") for s in raw["seeds"] if "baseline" in s["arms"]}
    wall = sorted(k for k, v in rules.items() if v == "wall")
    cpu = sorted(set(rules) - set(wall))
    text = ("generation times (target checks not counted) adding up to the hierarchy's whole-run wall time "
            "(target checks and final choices counted)")
    if not cpu:
        return f", and {text}"
    why = "`--budget cpu`: a shared machine's load changes wall time"
    if not wall:
        return f" ({why})"
    return (f"; seeds {', '.join(map(str, wall))} also {text}; seeds {', '.join(map(str, cpu))} not ({why})")


def _n_seeds(n: int) -> str:
    """'1 seed', '5 seeds'."""
    return f"{n} seed{'s' if n != 1 else ''}"


def _arm_headers(names: list, S: dict) -> list:
    """The tables' arm columns: with each arm's seed count when the arms ran on different numbers of seeds
    (an extra arm run on fewer seeds than the main study)."""
    counts = {S[n]["seeds"] for n in names}
    return list(names) if len(counts) == 1 else [f"{n} ({_n_seeds(S[n]['seeds'])})" for n in names]


def _arm_seeds(raw: dict) -> str:
    """Which seeds an arm ran on, for each arm that did not run on every seed."""
    parts = []
    for n in raw["arms"]:
        mine = [s["seed"] for s in raw["seeds"] if n in s["arms"]]
        if len(mine) < len(raw["seeds"]):
            parts.append(f"`{n}` on seed{'s' if len(mine) > 1 else ''} {', '.join(map(str, mine))} only")
    return f" ({'; '.join(parts)})" if parts else ""


def write_markdown(raw: dict, path: str, json_path: str, png_path: str, study_only: bool = False) -> None:
    """The study's page. ``study_only``: without the sections of the other study scripts (robustness, push
    study, push limits, speciation probe), for a second page such as a reduced-budget run."""
    S = summary(raw)
    png = os.path.relpath(os.path.abspath(png_path), os.path.dirname(os.path.abspath(path)))
    names = raw["arms"]
    title = "hierarchical vs baseline over seeds" + (
        "" if study_only else ", push recovery, reach accuracy") + ("" if raw["full"] else " (reduced budget)")
    L = [f"# The paper, measured: {title}", "",
         "Regenerate everything on this page from the saved raw figures (no training):", "",
         f"    .venv/bin/python benchmarks/paper_study.py --from-json {_rel(json_path)} --md {_rel(path)} "
         f"--png {_rel(png_path)}" + (" --study-only" if study_only else ""),
         *([] if study_only else ["    .venv/bin/python benchmarks/robustness.py --from-json docs/robustness.json"]),
         "",
         "Measure again (the commands that made the study; seeds in separate processes are merged by "
         "`--from-json a.json,b.json`):", ""] + [f"    {c}" for c in raw.get("commands") or [raw["command"]]] + ["",
         "## Setup", "",
         f"- Seeds {', '.join(str(s['seed']) for s in raw['seeds'])}{_arm_seeds(raw)}; **budget: {raw['budget_label']}**. "
         f"{'This is the default training budget.' if raw['full'] else 'This is a reduced budget (the default is population 100, 30/50/80 generations: `--full`), the same for both approaches, chosen so that the study fits a shared 2-core machine; absolute fitness is lower than with the full budget.'}",
         "- Every arm starts reaching's seed connections at weight 0, as the paper's networks start "
         f"(`{json.dumps(PAPER_START)}`); the product's default since 2026-12-17 starts them from a kinematic "
         "prior instead (README, How it works), which this study does not measure.",
         *([f"- Training settings changed for every arm: `{json.dumps(raw['base_overrides'])}`."]
           if raw.get("base_overrides") else []),
         "- The baseline runs after the hierarchy of the same seed, for at least the generations and the CPU "
         "time the hierarchy used" + _wall_rule(raw) + f"; and at most {BASELINE_CAP}x the hierarchy's "
         "generation caps.",
         f"- Every generation's best genome (with the modules frozen under it, all on) is scored on the final task "
         f"(the reaching objectives, {raw['score_episodes']} held-out episodes, the same for every run): one y-axis "
         f"for both approaches. Behaviour targets (this study's own: posing RMS <= {TARGETS['posing_rms_rad']} rad; "
         f"standing >= {TARGETS['standing_survival']:.0%} of 10 s under the default pushes and above PD alone; "
         f"reaching median <= {100 * TARGETS['reach_error_m']:.0f} cm with no falls; training's own reaching target "
         f"is stricter) are checked every {raw['check_every']} generations and at each "
         f"module's last, on {raw['check_trials']} held-out trials; the final controllers on {raw['final_trials']}.",
         f"- Machine: {raw['machine']}; shared with other jobs (load average at the runs' starts and ends: "
         f"{min(x for n in names for p in S[n]['loadavg'] for x in p):.1f}–{max(x for n in names for p in S[n]['loadavg'] for x in p):.1f}), "
         "so wall times are pessimistic and noisy; CPU times are less affected by the load.", ""]
    heads = _arm_headers(names, S)
    L += ["## Headline (median [interquartile range] over seeds)", "",
          "| | " + " | ".join(heads) + " |", "|---" * (len(names) + 1) + "|"]
    rows = [("generations", "generations", "{:.0f}"), ("sum of generation times (s)", "wall_s", "{:.0f}"),
            ("whole run, wall (s; with model set-up and each module's final choice)", "run_wall_s", "{:.0f}"),
            ("CPU time (s)", "cpu_s", "{:.0f}"),
            ("final-task fitness / max at the end", "final_task_end", "{:.3f}"),
            ("final-task fitness / max at the hierarchy's end time", "final_task_at_hierarchy_end", "{:.3f}")]
    for label, key, fmt in rows:
        L.append(f"| {label} | " + " | ".join(_q(S[n][key], fmt) for n in names) + " |")
    for label, key, fmt in (("posing RMS (rad), final controller", "posing_rms_rad", "{:.3f}"),
                            ("standing survival, default pushes", "standing_survival", "{:.2f}"),
                            ("reach error median (m)", "reach_error_m", "{:.3f}"),
                            ("falls while reaching (of trials)", "reach_falls", "{:.0f}")):
        L.append(f"| {label} | " + " | ".join(_q([f[key] for f in S[n]["final"]], fmt) for n in names) + " |")
    L.append("| seeds meeting all three targets | " + " | ".join(f"{S[n]['targets_all_met']} of {S[n]['seeds']}"
                                                             for n in names) + " |")
    L.append("| species (max over the run) | " + " | ".join(_q(S[n]["species_max"], "{:.0f}") for n in names) + " |")
    L += comparison_lines(raw)
    L += ["", f"![Figure 2 over seeds]({png})", "",
          f"Figure 2 (`{_rel(png_path)}`, made by the commands above): top, the best genome of every generation "
          "scored on the final task, against generation, against training time (the sum of generation times) and "
          "against the training process's CPU time (which also counts each module's final choice); dashed "
          "verticals: the hierarchy's module boundaries (posing | standing | reaching; median over the seeds of where "
          "each seed's module ended). A run that stopped (at its targets or its budget) is held at its last value "
          "up to the longest run, so a median is over all seeds everywhere. Bottom: species per "
          "generation; the size of each generation's best genome (the module being evolved; the hierarchy's "
          "network is the sum of its modules); the final modules' sizes.", ""]
    L += ["## Time and generations to the behaviour targets", "",
          "First checked generation whose controller (all modules so far on) meets the target: generations, sum of "
          "generation times (s) and CPU time (s), median [IQR] over the seeds that reached it.", "",
          "| target | " + " | ".join(heads) + " |", "|---" * (len(names) + 1) + "|"]
    for target in ("posing", "standing", "reaching", "all"):
        cells = []
        for n in names:
            tts = S[n]["time_to_targets"]
            got = [x[target] for x in tts if x[target]]
            limit = (f"not reached within {np.median(S[n]['generations']):.0f} generations / "
                     f"{np.median(S[n]['run_wall_s']) / 60:.1f} min")
            if not got:
                cells.append(limit)
                continue
            text = (f"generation {_q([g['generation'] for g in got], '{:.0f}')}, "
                    f"{_q([g['wall_s'] for g in got], '{:.0f}')} s, CPU {_q([g['cpu_s'] for g in got], '{:.0f}')} s")
            if len(got) < len(tts):
                text += f"; {len(tts) - len(got)} of {len(tts)} seeds not reached"
            cells.append(text)
        L.append(f"| {target} | " + " | ".join(cells) + " |")
    L += ["", "Per seed:", "", "| seed | arm | generations | wall s | final task | posing RMS | standing | reach (m) "
          "| falls | time to all targets |", "|---|---|---|---|---|---|---|---|---|---|"]
    for s in raw["seeds"]:
        for n in names:
            if n not in s["arms"]:
                continue
            r = s["arms"][n]
            tt = time_to_targets(r)["all"]
            f = r["final"]
            L.append(f"| {s['seed']} | {n} | {len(r['generations'])} | "
                     f"{sum(g['seconds'] for g in r['generations']):.0f} | {r['generations'][-1]['final_task']:.3f} | "
                     f"{f['posing_rms_rad']:.3f} | {f['standing_survival']:.2f} | "
                     f"{f['reach_error_m'] if f['reach_error_m'] is not None else '–'} | {f['reach_falls']} | "
                     f"{'generation %d, %.0f s' % (tt['generation'], tt['wall_s']) if tt else 'not reached'} |")
    L += ["", "## Network sizes (final genomes: hidden nodes / enabled connections, median over seeds)", "",
          "| arm | module | hidden nodes | enabled connections |", "|---|---|---|---|"]
    for n in names:
        mods = S[n]["modules"]
        for k, m in enumerate(mods[0]):
            hid = [ms[k]["hidden"] for ms in mods if len(ms) > k]
            con = [ms[k]["connections"] for ms in mods if len(ms) > k]
            L.append(f"| {n} | {m['name']} | {_q(hid, '{:.0f}')} | {_q(con, '{:.0f}')} |")
        if len(mods[0]) > 1:
            L.append(f"| {n} | all modules | {_q([sum(m['hidden'] for m in ms) for ms in mods], '{:.0f}')} | "
                     f"{_q([sum(m['connections'] for m in ms) for ms in mods], '{:.0f}')} |")
    L += ["", "## Species", "", "| arm | species, mean over generations | max |", "|---|---|---|"]
    for n in names:
        L.append(f"| {n} | {_q(S[n]['species_mean'], '{:.2f}')} | {_q(S[n]['species_max'], '{:.0f}')} |")
    for extra in raw.get("arm_settings", {}):
        L.append(f"\nArm `{extra}` overrides: `{json.dumps(raw['arm_settings'][extra])}`")
    L += [""]
    if study_only:
        atomic_write_text(path, "\n".join(L) + "\n")
        return
    toy = os.path.join(os.path.dirname(path), "paper_toy.md")
    if os.path.exists(toy) and os.path.abspath(toy) != os.path.abspath(path):
        L += ["The same study at a reduced budget, with a third arm (the hierarchy with a lower compatibility "
              "threshold, several species): [paper_toy.md](paper_toy.md).", ""]
    L += json_markdown(os.path.join(os.path.dirname(path), "speciation_probe.json"))
    L += robustness_section(os.path.join(os.path.dirname(path), "robustness.json"))
    L += push_study_section(os.path.join(os.path.dirname(path), "push_study.json"))
    L += json_markdown(os.path.join(os.path.dirname(path), "push_limits.json"))
    atomic_write_text(path, "\n".join(L) + "\n")


def robustness_section(path: str) -> list:
    if not os.path.exists(path):
        return []
    with open(path, encoding="utf-8") as fh:
        rob = json.load(fh)
    variants = list(dict.fromkeys(r["variant"] for r in rob["pushes"]))
    L = ["## Push recovery", "",
         f"`{rob['controller']}` (modules {', '.join(rob['modules'])}): survival over 10 s, one push every 2 s "
         f"(first at 1 s) of the given force and duration, horizontal, random direction, at the pelvis; "
         f"{rob['trials']} trials per point from seeds {rob['seed']}–{rob['seed'] + rob['trials'] - 1} (not used in "
         "training). Posing only: the same controller with only its posing module on. PD alone: every output 0.", "",
         "    .venv/bin/python benchmarks/robustness.py --trials 50", "",
         "![push recovery](push_recovery.png)", "",
         "| force × duration (impulse) | " + " | ".join(variants) + " |", "|---" * (len(variants) + 1) + "|"]
    points = list(dict.fromkeys((r["force_n"], r["duration_s"]) for r in rob["pushes"]))
    for f, d in points:
        cells = [next(f"{100 * r['survival']:.0f} %" for r in rob["pushes"]
                      if r["variant"] == v and r["force_n"] == f and r["duration_s"] == d) for v in variants]
        L.append(f"| {f:.0f} N × {d:.1f} s ({f * d:.0f} N·s) | " + " | ".join(cells) + " |")
    s = rob["reach_summary"]
    tr = rob["reach"]["trained"]
    L += ["", "## Reach accuracy", "",
          f"Hand-target distance at the end of the reach phase (mean of {rob['reach']['cycles']} cycles to the same "
          f"target, no pushes) on a grid of distance × azimuth × elevation from the right shoulder; the trained range "
          f"is {tr['distance_m'][0]}–{tr['distance_m'][1]} m, azimuth {tr['azimuth_deg'][0]}–{tr['azimuth_deg'][1]}°, "
          f"elevation {tr['elevation_deg'][0]}–{tr['elevation_deg'][1]}° (red boxes).", "",
          "![reach map](reach_map.png)", "",
          "| targets | count | median | 90th percentile | falls |", "|---|---|---|---|---|"]
    for k in ("inside", "outside"):
        L.append(f"| {k} the trained range | {s[k]['targets']} | {100 * s[k]['median_m']:.1f} cm | "
                 f"{100 * s[k]['p90_m']:.1f} cm | {s[k]['falls']} |")
    L += ["", "By distance, for targets in the trained directions (azimuth and elevation inside the trained range):", "",
          "| distance (m) | " + " | ".join(f"{d:.2f}" for d in sorted({c["distance_m"] for c in rob["reach"]["cells"]}))
          + " |", "|---" * (1 + len({c["distance_m"] for c in rob["reach"]["cells"]})) + "|"]
    med, p90 = [], []
    for d in sorted({c["distance_m"] for c in rob["reach"]["cells"]}):
        e = [c["error_m"] for c in rob["reach"]["cells"] if c["distance_m"] == d and not c["fell"]
             and tr["azimuth_deg"][0] <= c["azimuth_deg"] <= tr["azimuth_deg"][1]
             and tr["elevation_deg"][0] <= c["elevation_deg"] <= tr["elevation_deg"][1]]
        med.append(f"{100 * np.median(e):.1f}" if e else "–")
        p90.append(f"{100 * np.percentile(e, 90):.1f}" if e else "–")
    L += ["| median error (cm) | " + " | ".join(med) + " |", "| 90th percentile (cm) | " + " | ".join(p90) + " |"]
    L.append(f"\nMeasured in {rob['seconds']['pushes']:.0f} s (pushes) and {rob['seconds']['reach']:.0f} s (reach) "
             f"at load average {rob['loadavg'][0]}.\n")
    return L


def json_markdown(path: str) -> list:
    """The markdown lines another study script kept in its raw-figures JSON (none if it has not run)."""
    if not os.path.exists(path):
        return []
    with open(path, encoding="utf-8") as fh:
        return json.load(fh).get("markdown", [])


push_study_section = json_markdown


def comparison_lines(raw: dict) -> list:
    """The hierarchy against each other arm, seed by seed, on the final task."""
    L = []
    pairs = [(s["arms"]["hierarchy"], s["arms"][n], n) for s in raw["seeds"] if "hierarchy" in s["arms"]
             for n in s["arms"] if n != "hierarchy"]
    for name in dict.fromkeys(n for _, _, n in pairs):
        hs = [(h, o) for h, o, n in pairs if n == name]
        h_end = [h["generations"][-1]["final_task"] for h, _ in hs]
        o_end = [o["generations"][-1]["final_task"] for _, o in hs]
        o_at = []
        for h, o in hs:
            t = sum(g["seconds"] for g in h["generations"])
            ts = np.cumsum([g["seconds"] for g in o["generations"]])
            k = int(np.searchsorted(ts, t, side="right")) - 1
            o_at.append(o["generations"][k]["final_task"] if k >= 0 else 0.0)
        ahead_end = sum(1 for a, b in zip(h_end, o_end) if a > b)
        ahead_at = sum(1 for a, b in zip(h_end, o_at) if a > b)
        L += ["", f"**Hierarchy vs {name}** on the final task (fitness / max, {_n_seeds(len(hs))}): the hierarchy ends at "
              f"{np.median(h_end):.3f} (median; seeds {', '.join(f'{x:.3f}' for x in h_end)}); {name} at the same "
              f"training time {np.median(o_at):.3f} ({', '.join(f'{x:.3f}' for x in o_at)}) and at the end of its own "
              f"run {np.median(o_end):.3f} ({', '.join(f'{x:.3f}' for x in o_end)}). The hierarchy is ahead in "
              f"{ahead_at} of {len(hs)} seeds at equal time and in {ahead_end} of {len(hs)} against {name}'s whole run."]
    return L


# ---------------------------------------------------------------- main
def load_merged(paths: list) -> dict:
    """Raw figures of one or more runs of this script (e.g. seeds run in two processes, or an extra arm
    run on its own), merged by seed: the first file's setup, every file's seeds and arms."""
    raw = None
    for path in paths:
        with open(path, encoding="utf-8") as fh:
            part = json.load(fh)
        part.pop("summary", None)
        if raw is None:
            raw = part
            raw["commands"] = raw.get("commands") or [raw["command"]]
            continue
        for key in ("population", "generations", "score_episodes", "check_trials", "check_every", "final_trials"):
            if part[key] != raw[key]:
                raise ValueError(f"{path}: {key} is {part[key]!r}, {paths[0]} has {raw[key]!r}; cannot merge")
        raw["commands"] += [c for c in part.get("commands") or [part["command"]] if c not in raw["commands"]]
        raw["arms"] += [n for n in part["arms"] if n not in raw["arms"]]
        raw["arm_settings"].update(part.get("arm_settings", {}))
        by_seed = {s["seed"]: s for s in raw["seeds"]}
        for s in part["seeds"]:
            if s["seed"] in by_seed:
                by_seed[s["seed"]]["arms"].update(s["arms"])
            else:
                raw["seeds"].append(s)
    raw["seeds"].sort(key=lambda s: s["seed"])
    return raw


def parse_generations(text: str) -> dict:
    out = {}
    for part in text.split(","):
        k, _, v = part.partition("=")
        out[k.strip()] = int(v)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="1,2,3,4,5")
    ap.add_argument("--population", type=int, default=40)
    ap.add_argument("--generations", default="posing=8,standing=12,reaching=20")
    ap.add_argument("--full", action="store_true", help="the default training budget (population 100, 30/50/80)")
    ap.add_argument("--arm", action="append", default=[], metavar="NAME=SETTINGS.json",
                    help="an extra hierarchical arm: the study's settings plus these overrides")
    ap.add_argument("--base", metavar="SETTINGS.json",
                    help="overrides of the default TrainSettings for every arm (e.g. a smaller final choice)")
    ap.add_argument("--arms-only", action="store_true",
                    help="run only the --arm arms (merge with the main study's JSON by --from-json)")
    ap.add_argument("--budget", choices=("wall", "cpu"), default="wall",
                    help="the baseline runs at least the hierarchy's generations and CPU time, and with 'wall' "
                         "(for an idle machine) also generation times adding up to the hierarchy's whole-run wall time")
    ap.add_argument("--score-episodes", type=int, default=3)
    ap.add_argument("--check-every", type=int, default=4)
    ap.add_argument("--check-trials", type=int, default=10)
    ap.add_argument("--final-trials", type=int, default=20)
    ap.add_argument("--workers", type=int, default=0)
    ap.add_argument("--runs-dir", default=os.path.join(ROOT, "out", "paper_study"),
                    help="event files and controllers of every run")
    ap.add_argument("--json", default=os.path.join(DOCS, "paper_study.json"))
    ap.add_argument("--md", default=os.path.join(DOCS, "paper.md"))
    ap.add_argument("--png", default=os.path.join(DOCS, "paper_fig2.png"))
    ap.add_argument("--study-only", action="store_true",
                    help="write only the study's own sections (not robustness, push study, push limits)")
    ap.add_argument("--from-json", help="only rewrite docs/paper.md and the figure from saved raw figures")
    a = ap.parse_args(argv)
    if a.from_json:
        raw = load_merged(a.from_json.split(","))
        atomic_write_text(a.json, json.dumps({**raw, "summary": summary(raw)}, indent=1) + "\n")
    else:
        base = TrainSettings.from_dict(with_overrides(TrainSettings().to_dict(), PAPER_START))
        base_overrides = {}
        if a.base:
            with open(a.base, encoding="utf-8") as fh:
                base_overrides = json.load(fh)
            base = TrainSettings.from_dict(with_overrides(base.to_dict(), base_overrides))
        if not a.full:
            base.population = a.population
            base.generations = parse_generations(a.generations)
        base.validate()
        arms = [] if a.arms_only else [("hierarchy", {}), ("baseline", {})]
        arm_settings = {}
        for spec_arg in a.arm:
            name, _, file = spec_arg.partition("=")
            with open(file, encoding="utf-8") as fh:
                arm_settings[name] = json.load(fh)
            TrainSettings.from_dict(with_overrides(base.to_dict(), arm_settings[name]))   # fail early on a bad file
            arms.append((name, arm_settings[name]))
        if not arms:
            raise SystemExit("error: --arms-only needs at least one --arm NAME=SETTINGS.json")
        spec = RigSpec.load(find_rig())
        os.makedirs(a.runs_dir, exist_ok=True)
        gens = base.generations
        raw = {"command": "nice -n 10 .venv/bin/python benchmarks/paper_study.py " + " ".join(argv or sys.argv[1:]),
               "full": a.full, "population": base.population, "generations": gens,
               "budget_label": f"population {base.population}, "
                               f"{'/'.join(str(gens[m]) for m in base.modules)} generations "
                               f"({'/'.join(base.modules)})",
               "arms": [n for n, _ in arms], "arm_settings": arm_settings, "base_overrides": base_overrides,
               "score_episodes": a.score_episodes, "check_every": a.check_every, "check_trials": a.check_trials,
               "final_trials": a.final_trials,
               "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, {platform.python_version()}",
               "seeds": []}
        for seed in [int(x) for x in a.seeds.split(",")]:
            raw["seeds"].append(study_seed(spec, base, seed, arms, a, a.runs_dir))
            atomic_write_text(a.json, json.dumps(raw, indent=1) + "\n")   # after every seed: a cut run keeps its seeds
        raw["summary"] = summary(raw)
        atomic_write_text(a.json, json.dumps(raw, indent=1) + "\n")
    plot_figure2(raw, a.png)
    write_markdown(raw, a.md, a.json, a.png, a.study_only)
    S = summary(raw)
    print(json.dumps({n: {"final_task_end_median": float(np.median(S[n]["final_task_end"])),
                          "final_task_at_hierarchy_end_median": float(np.median(
                              [x for x in S[n]["final_task_at_hierarchy_end"] if x is not None] or [0])),
                          "targets_all_met": S[n]["targets_all_met"], "seeds": S[n]["seeds"]} for n in S}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
