"""Push-recovery curve and reach-accuracy map of a saved controller (docs/push_recovery.png, docs/reach_map.png).

    .venv/bin/python benchmarks/robustness.py [--controller blender_hierneat/rigs/humanoid16_controller.json]
        [--trials 50] [--json docs/robustness.json] [--from-json docs/robustness.json]

Survival over 10 s against push impulse: pushes of 50-300 N for 0.1 or 0.2 s,
horizontal, random direction, at the pelvis every 2 s (first at 1 s), for the
controller with all modules on, with posing only, and PD alone; ``--trials``
episodes per point from seeds no training run uses. Reach map: the hand-target
distance at the end of each reach phase (2 cycles, same target) for targets on
a distance x azimuth x elevation grid around the trained range. ``--from-json``
only redraws the figures from saved raw figures.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
sys.path.insert(0, ROOT)

import numpy as np  # noqa: E402

from blender_hierneat.sim.bench.robustness import PD_ALONE, push_survival, reach_map, reach_summary  # noqa: E402
from blender_hierneat.sim.control.controller import Controller  # noqa: E402
from blender_hierneat.sim.rig.files import default_controller  # noqa: E402
from blender_hierneat.sim.training.plot import save_figure  # noqa: E402
from blender_hierneat.sim.util.jsonio import atomic_write_text  # noqa: E402

FORCES = [50, 100, 150, 200, 250, 300]
DURATIONS = [0.1, 0.2]
DISTANCES = [0.25, 0.30, 0.35, 0.40, 0.45, 0.50, 0.55, 0.60, 0.65, 0.70]
AZIMUTHS = list(range(-70, 51, 10))
ELEVATIONS = list(range(-70, 51, 15))


def measure(controller: str, trials: int, workers: int, seed: int) -> dict:
    ctl = Controller.load(controller)
    names = ctl.module_names()
    variants = [None] + ([["posing"]] if "posing" in names and len(names) > 1 else []) + [PD_ALONE]
    t0 = time.monotonic()
    pushes = push_survival(ctl, forces=FORCES, durations=DURATIONS, variants=variants, trials=trials,
                           seed=seed, workers=workers)
    t1 = time.monotonic()
    reach = reach_map(ctl, distances=DISTANCES, azimuths=AZIMUTHS, elevations=ELEVATIONS, workers=workers)
    t2 = time.monotonic()
    return {"controller": os.path.relpath(controller, ROOT), "modules": names, "trials": trials, "seed": seed,
            "pushes": pushes, "reach": reach, "reach_summary": reach_summary(reach["cells"]),
            "seconds": {"pushes": round(t1 - t0, 1), "reach": round(t2 - t1, 1)},
            "loadavg": [round(x, 2) for x in os.getloadavg()]}


def plot_pushes(raw: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    colors = {"all modules": "#1f77b4", "posing": "#2ca02c", PD_ALONE: "#7f7f7f"}
    styles = {0.1: "--", 0.2: "-"}
    markers = {"all modules": "o", "posing": "s", PD_ALONE: "^"}
    for variant in reversed(list(dict.fromkeys(r["variant"] for r in raw["pushes"]))):  # trained on top
        for dur in DURATIONS:
            rows = sorted((r for r in raw["pushes"] if r["variant"] == variant and r["duration_s"] == dur),
                          key=lambda r: r["impulse_ns"])
            ax.plot([r["impulse_ns"] for r in rows], [100 * r["survival"] for r in rows],
                    marker=markers.get(variant, "o"), ms=4,
                    color=colors.get(variant), linestyle=styles[dur], label=f"{variant}, {dur:g} s pushes", lw=2 if variant == "all modules" else 1.2)
    ax.axvspan(5, 30, color="#1f77b4", alpha=0.06, label="trained pushes (50-150 N x 0.1-0.2 s)")
    ax.set_xlabel("push impulse (N s) = force (50-300 N) x duration")
    ax.set_ylabel(f"survival over 10 s (%), {raw['trials']} trials")
    ax.set_ylim(-3, 103)
    ax.set_title(f"Push recovery: one push every 2 s, random horizontal direction ({raw['controller']})", fontsize=9)
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    save_figure(fig, path)


def plot_reach(raw: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    cells, tr = raw["reach"]["cells"], raw["reach"]["trained"]
    ds, azs, els = sorted({c["distance_m"] for c in cells}), sorted({c["azimuth_deg"] for c in cells}), \
        sorted({c["elevation_deg"] for c in cells})

    def grid(xkey, xs, ykey, ys, over_key, lo, hi):
        g = np.full((len(ys), len(xs)), np.nan)
        for iy, y in enumerate(ys):
            for ix, x in enumerate(xs):
                e = [c["error_m"] if not c["fell"] else np.nan for c in cells
                     if c[xkey] == x and c[ykey] == y and lo - 1e-9 <= c[over_key] <= hi + 1e-9]
                if e:
                    g[iy, ix] = 100 * np.nanmedian(e) if not np.all(np.isnan(e)) else np.nan
        return g

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.3))
    panels = [(axes[0], "azimuth_deg", azs, "distance_m", ds, "elevation_deg", tr["elevation_deg"],
               "azimuth (deg, + towards the body)", "distance from the shoulder (m)",
               "median over trained elevations", tr["azimuth_deg"], tr["distance_m"]),
              (axes[1], "azimuth_deg", azs, "elevation_deg", els, "distance_m", tr["distance_m"],
               "azimuth (deg, + towards the body)", "elevation (deg, 0 = shoulder height)",
               "median over trained distances", tr["azimuth_deg"], tr["elevation_deg"])]
    for ax, xk, xs, yk, ys, ok, orange, xl, yl, title, xr, yr in panels:
        g = grid(xk, xs, yk, ys, ok, *orange)
        dx = (xs[1] - xs[0]) / 2 if len(xs) > 1 else 1
        dy = (ys[1] - ys[0]) / 2 if len(ys) > 1 else 1
        im = ax.imshow(g, origin="lower", aspect="auto", cmap="viridis_r", vmin=0, vmax=15,
                       extent=[xs[0] - dx, xs[-1] + dx, ys[0] - dy, ys[-1] + dy])
        for iy, y in enumerate(ys):
            for ix, x in enumerate(xs):
                if np.isfinite(g[iy, ix]):
                    ax.text(x, y, f"{g[iy, ix]:.0f}", ha="center", va="center", fontsize=6,
                            color="white" if g[iy, ix] > 8 else "black")
        ax.add_patch(Rectangle((xr[0], yr[0]), xr[1] - xr[0], yr[1] - yr[0], fill=False, edgecolor="red", lw=1.5))
        ax.set_xlabel(xl)
        ax.set_ylabel(yl)
        ax.set_title(title, fontsize=9)
        fig.colorbar(im, ax=ax, label="hand-target distance at the end of reach (cm)")
    s = raw["reach_summary"]
    fig.suptitle(f"Reach accuracy (red: trained range). Inside: median {100 * s['inside']['median_m']:.1f} cm, "
                 f"p90 {100 * s['inside']['p90_m']:.1f} cm; outside: median {100 * s['outside']['median_m']:.1f} cm, "
                 f"p90 {100 * s['outside']['p90_m']:.1f} cm", fontsize=9)
    fig.tight_layout()
    save_figure(fig, path)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controller", default=default_controller())
    ap.add_argument("--trials", type=int, default=50, help="episodes per push point")
    ap.add_argument("--seed", type=int, default=500000, help="first episode seed (trial i uses seed + i)")
    ap.add_argument("--workers", type=int, default=0)
    ap.add_argument("--json", default=os.path.join(ROOT, "docs", "robustness.json"), help="raw figures written here")
    ap.add_argument("--from-json", help="only redraw the figures from raw figures saved before")
    ap.add_argument("--docs", default=os.path.join(ROOT, "docs"), help="folder of the PNGs")
    a = ap.parse_args(argv)
    if a.from_json:
        with open(a.from_json, encoding="utf-8") as fh:
            raw = json.load(fh)
    else:
        raw = measure(a.controller, a.trials, a.workers, a.seed)
        atomic_write_text(a.json, json.dumps(raw, indent=1) + "\n")
    plot_pushes(raw, os.path.join(a.docs, "push_recovery.png"))
    plot_reach(raw, os.path.join(a.docs, "reach_map.png"))
    for r in raw["pushes"]:
        print(f"{r['variant']:>12} {r['force_n']:5.0f} N x {r['duration_s']:.1f} s = {r['impulse_ns']:4.0f} N s: "
              f"{100 * r['survival']:5.1f} % ({r['survived']}/{r['trials']})")
    print(json.dumps({"reach_summary": raw["reach_summary"], "seconds": raw.get("seconds"),
                      "loadavg": raw.get("loadavg")}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
