"""How hard a push a controller takes, and how well it reaches where it was and was not trained.

Two measurements of a saved controller, both on seeds no training run derives
(training's episode seeds are sha256 hashes of (seed, module, generation);
these are small consecutive integers from ``seed``):

- :func:`push_survival`: fraction of 10 s standing episodes without a failure
  (head drop or centre of mass off the feet, as in training) under pushes of
  one fixed force and duration, horizontal in a random direction, at the
  pelvis, every ``interval`` seconds; for several (force, duration) points and
  module sets (e.g. all modules, posing only) and PD alone (every output 0).
- :func:`reach_map`: the hand-target distance at the end of a reach phase for
  targets on a grid of distance, azimuth and elevation from the right
  shoulder (heading frame, as :func:`~..physics.tasks.sample_reach_target`),
  inside and outside the trained range.

All episodes of one module set run in one lock-stepped batch (per-individual
schedules), the training code path.
"""

from __future__ import annotations

import itertools
from dataclasses import replace
from typing import Optional, Sequence

import numpy as np

from ..control.controller import Controller
from ..control.playback import ZeroNet, controller_network
from ..physics.episodes import EpisodeRunner
from ..physics.tasks import PushSettings, ReachSettings, make_schedule

PD_ALONE = "pd_alone"


def variant_network(ctl: Controller, variant, copies: int):
    """``variant``: None (all modules), a list of module names, or PD_ALONE."""
    if variant == PD_ALONE:
        return ZeroNet(ctl.layout.n_outputs)
    return controller_network(ctl, variant, copies=copies)


def push_survival(ctl: Controller, *, forces: Sequence[float], durations: Sequence[float],
                  variants: Sequence = (None, PD_ALONE), trials: int = 50, seed: int = 500000,
                  seconds: float = 10.0, interval: float = 2.0, first: float = 1.0,
                  workers: int = 0) -> list[dict]:
    """Survival against push impulse. One row per (variant, force N, duration s):
    ``{"variant", "force_n", "duration_s", "impulse_ns", "trials", "survived", "survival",
    "mean_survived_s"}``. Trial i of every point and variant uses episode seed ``seed + i``
    (same push directions and times at every point; only the magnitude and length change)."""
    hz = ctl.sim.control_hz
    runner = EpisodeRunner(ctl.compiled_model(), ctl.layout, nthread=workers)
    standing = ctl.task("standing")
    points = list(itertools.product(forces, durations))
    schedules = []
    for force, dur in points:
        task = replace(standing, pushes=PushSettings(force_min=force, force_max=force, duration_min=dur,
                                                     duration_max=dur, interval=interval, first=first))
        schedules += [make_schedule(task, hz, seed + i, seconds=seconds) for i in range(trials)]
    n = len(schedules)
    rows = []
    for variant in variants:
        res = runner.run(variant_network(ctl, variant, n), n, standing, schedules)
        ok = (res.failure == 0).reshape(len(points), trials)
        alive_s = (res.survived / hz).reshape(len(points), trials)
        name = PD_ALONE if variant == PD_ALONE else ("+".join(variant) if variant else "all modules")
        for (force, dur), row_ok, row_s in zip(points, ok, alive_s):
            rows.append({"variant": name, "force_n": float(force), "duration_s": float(dur),
                         "impulse_ns": round(float(force) * float(dur), 4), "trials": trials,
                         "survived": int(row_ok.sum()), "survival": round(float(row_ok.mean()), 4),
                         "mean_survived_s": round(float(row_s.mean()), 3)})
    return rows


def reach_map(ctl: Controller, *, distances: Sequence[float], azimuths: Sequence[float],
              elevations: Sequence[float], cycles: int = 2, enabled: Optional[Sequence[str]] = None,
              workers: int = 0) -> dict:
    """Reach error on a target grid. Every episode reaches ``cycles`` times for the same target
    (no pushes); returns ``{"trained": {distance, azimuth_deg, elevation_deg ranges},
    "cells": [{"distance_m", "azimuth_deg", "elevation_deg", "inside", "error_m" (mean over the
    cycles' ends), "fell"}]}``."""
    hz = ctl.sim.control_hz
    runner = EpisodeRunner(ctl.compiled_model(), ctl.layout, nthread=workers)
    reaching = ctl.task("reaching")
    trained = reaching.reach or ReachSettings()
    seconds = trained.first_phase_seconds + cycles * (trained.reach_seconds + trained.return_seconds)
    grid = list(itertools.product(distances, azimuths, elevations))
    schedules = []
    for d, az, el in grid:
        fixed = replace(trained, distance_min=d, distance_max=d, azimuth_deg=(az, az), elevation_deg=(el, el))
        schedules.append(make_schedule(replace(reaching, reach=fixed, pushes=None), hz, 0, seconds=seconds))
    n = len(schedules)
    res = runner.run(variant_network(ctl, enabled, n), n, replace(reaching, pushes=None), schedules)

    def inside(v, lo, hi):
        return lo - 1e-9 <= v <= hi + 1e-9

    cells = []
    for i, (d, az, el) in enumerate(grid):
        ends = res.reach_end_errors[i]
        cells.append({"distance_m": float(d), "azimuth_deg": float(az), "elevation_deg": float(el),
                      "inside": bool(inside(d, trained.distance_min, trained.distance_max)
                                     and inside(az, *trained.azimuth_deg) and inside(el, *trained.elevation_deg)),
                      "error_m": round(float(np.mean(ends)), 5) if ends else None,
                      "fell": bool(res.failure[i] != 0)})
    return {"trained": {"distance_m": [trained.distance_min, trained.distance_max],
                        "azimuth_deg": list(trained.azimuth_deg), "elevation_deg": list(trained.elevation_deg)},
            "cycles": cycles, "cells": cells}


def reach_summary(cells: Sequence[dict]) -> dict:
    """Median and 90th percentile of the reach error (m) inside and outside the trained range."""
    out = {}
    for label, want in (("inside", True), ("outside", False)):
        errs = [c["error_m"] for c in cells if c["inside"] == want and c["error_m"] is not None and not c["fell"]]
        falls = sum(1 for c in cells if c["inside"] == want and c["fell"])
        out[label] = {"targets": sum(1 for c in cells if c["inside"] == want), "falls": falls,
                      "median_m": round(float(np.median(errs)), 4) if errs else None,
                      "p90_m": round(float(np.percentile(errs, 90)), 4) if errs else None}
    return out
