"""Fitness against generation and against wall time, from job event files (the paper's Figure 2).

Each run's ``generation`` events give the best fitness of the module being
evolved; it is drawn as a fraction of that task's perfect fitness, against
generations and against training time (the running sum of the generations'
own ``seconds`` and the target checks' ``seconds``, so a paused or queued job is
not charged for the wait), so a
hierarchical run (posing, then standing, then reaching) and a baseline run (the
final task from scratch) share axes. Module boundaries are marked.
"""

from __future__ import annotations

import os
from typing import Sequence

from ..util.jsonio import atomic_path
from .events import iter_events


def series(path: str) -> dict:
    """Per run: label, and lists generation, seconds, best_frac, mean_frac, module; boundaries."""
    out = {"gen": [], "sec": [], "best": [], "mean": [], "module": [], "boundaries": [], "label": None}
    n = 0
    spent = 0.0
    last_module = None
    for ev in iter_events(path):
        if ev["type"] == "start":
            out["label"] = "baseline" if ev.get("baseline") else "hierarchical"
        if ev["type"] == "target_check":     # choosing and validating a module's genome is training time
            spent += float(ev.get("seconds", 0.0))
        if ev["type"] != "generation":
            continue
        if last_module is not None and ev["module"] != last_module:
            out["boundaries"].append((n, spent, ev["module"]))
        spent += float(ev.get("seconds", 0.0))
        last_module = ev["module"]
        fmax = ev.get("fitness_max") or 1.0
        out["gen"].append(n)
        out["sec"].append(spent)
        out["best"].append(ev["best"] / fmax)
        out["mean"].append(ev["mean"] / fmax)
        out["module"].append(ev["module"])
        n += 1
    out["label"] = out["label"] or os.path.basename(path)
    return out


def plot_runs(event_files: Sequence[str], out_png: str, title: str = "Evolutionary progress",
              note: str = "") -> str:
    """Write a PNG with two panels (fitness vs generation, vs wall time); returns its path.
    ``note``: a line (wrapped) under the panels, e.g. which run met which behaviour targets."""
    import textwrap

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    colors = {"hierarchical": "#1f77b4", "baseline": "#d62728"}
    for path in event_files:
        s = series(path)
        if not s["gen"]:
            raise ValueError(f"{path}: no generation events")
        c = colors.get(s["label"], None)
        for ax, x, b in ((axes[0], s["gen"], 0), (axes[1], s["sec"], 1)):
            ax.plot(x, s["best"], color=c, label=f"{s['label']} best")
            ax.plot(x, s["mean"], color=c, alpha=0.35, linestyle="--", label=f"{s['label']} mean")
            for bd in s["boundaries"]:
                ax.axvline(bd[b], color=c, alpha=0.3, linewidth=0.8)
                ax.text(bd[b], 1.01, bd[2], color=c, fontsize=7, rotation=90, va="bottom")
    axes[0].set_xlabel("generation (all modules)")
    axes[1].set_xlabel("training time (s, sum of generation and target-check times)")
    axes[0].set_ylabel("fitness / the task's perfect fitness")
    axes[0].set_ylim(0, 1.1)
    # the legend in one row between the title and the panels, where no curve can run under it
    handles, labels = axes[0].get_legend_handles_labels()
    fig.suptitle(title, y=0.995)
    fig.legend(handles, labels, fontsize=8, loc="upper center", ncol=max(len(labels), 1),
               bbox_to_anchor=(0.5, 0.945), frameon=False)
    if note:
        fig.text(0.01, 0.01, "\n".join(textwrap.wrap(note, 150)), fontsize=8, va="bottom")
    fig.tight_layout(rect=(0, 0.11 if note else 0, 1, 0.90))
    return save_figure(fig, out_png, dpi=110)


def save_figure(fig, out_png: str, dpi: int = 110) -> str:
    """Write a matplotlib figure as a PNG atomically (temp file, then rename), close it; returns the path."""
    import matplotlib.pyplot as plt

    try:
        with atomic_path(out_png, ".tmp.png") as tmp:
            fig.savefig(tmp, dpi=dpi)
    finally:
        plt.close(fig)
    return out_png
