"""How hard a push the character can take without a step: one push at a time, by direction, and
where the feet end (docs/push_limits.json).

    .venv/bin/python benchmarks/push_limits.py [--controller blender_hierneat/rigs/humanoid16_controller.json]
        [--trials 60] [--json docs/push_limits.json] [--from-json docs/push_limits.json]

1. One push per episode: 4 s standing episodes, one push of a fixed force and duration at 1 s,
   horizontal in a random direction, at the pelvis (``--trials`` seeds from 500000, not used in
   training), for the controller with all modules on, its posing module only, and PD alone.
   Survival overall and by where the push sends the character (forward, backward, to its left,
   to its right: 90-degree sectors in the heading frame).
2. The feet at rest: the support polygon (floor-level collider points) and the centre of mass.
   For an impulse J the linear inverted pendulum's capture point lies v / omega beyond the centre
   of mass (v = J / mass, omega = sqrt(g / com height)); the share of directions in which it
   stays over the feet bounds what a character can take without stepping (it ignores the hip
   strategy, which can add a little, and the push's own duration).

``--from-json`` only rewrites the markdown kept in the JSON (paper_study.py folds it into docs/paper.md).
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time
from dataclasses import replace

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
sys.path.insert(0, ROOT)

import numpy as np  # noqa: E402

from blender_hierneat.sim.bench.robustness import PD_ALONE, variant_network  # noqa: E402
from blender_hierneat.sim.bench.study_files import load_raw, write_raw  # noqa: E402
from blender_hierneat.sim.control.controller import Controller  # noqa: E402
from blender_hierneat.sim.physics.episodes import EpisodeRunner  # noqa: E402
from blender_hierneat.sim.physics.pd_check import polygon_reach, rest_support  # noqa: E402
from blender_hierneat.sim.physics.tasks import PushSettings, make_schedule  # noqa: E402
from blender_hierneat.sim.rig.files import default_controller  # noqa: E402

POINTS = [(100, 0.2), (150, 0.1), (150, 0.2), (200, 0.2)]     # N, s
SECTORS = ("forward", "to its left", "backward", "to its right")
G = 9.81


def sector(force_xy) -> str:
    """Where a world-frame push sends the character (it faces -y, its left is +x)."""
    ang = math.degrees(math.atan2(float(force_xy[0]), -float(force_xy[1])))     # 0 = forward, 90 = its left
    return SECTORS[min(3, int(((ang + 45.0) % 360.0) // 90.0))]


def single_pushes(ctl: Controller, trials: int, seed: int, workers: int) -> list[dict]:
    hz = ctl.sim.control_hz
    runner = EpisodeRunner(ctl.compiled_model(), ctl.layout, nthread=workers)
    standing = ctl.task("standing")
    scheds, where = [], []
    for force, dur in POINTS:
        task = replace(standing, pushes=PushSettings(force_min=force, force_max=force, duration_min=dur,
                                                     duration_max=dur, interval=100.0, first=1.0))
        for i in range(trials):
            s = make_schedule(task, hz, seed + i, seconds=4.0)
            scheds.append(s)
            where.append(sector(s.pushes[0].force))
    rows = []
    for variant in (None, ["posing"], PD_ALONE):
        res = runner.run(variant_network(ctl, variant, len(scheds)), len(scheds), standing, scheds)
        ok = res.failure == 0
        name = PD_ALONE if variant == PD_ALONE else ("+".join(variant) if variant else "all modules")
        for k, (force, dur) in enumerate(POINTS):
            sl = slice(k * trials, (k + 1) * trials)
            by = {}
            for sec in SECTORS:
                idx = [i for i in range(sl.start, sl.stop) if where[i] == sec]
                by[sec] = [int(ok[idx].sum()), len(idx)]
            rows.append({"variant": name, "force_n": force, "duration_s": dur, "impulse_ns": round(force * dur, 3),
                         "survival": round(float(ok[sl].mean()), 4), "by_sector": by})
    return rows


def feet(ctl: Controller, directions: int = 24) -> dict:
    cm = ctl.compiled_model()
    hull, com = rest_support(cm)
    mass = float(np.sum(cm.model.body_mass))
    omega = math.sqrt(G / float(com[2]))
    angles = [2 * math.pi * k / directions for k in range(directions)]
    principal = {"forward": (0.0, -1.0), "to its left": (1.0, 0.0), "backward": (0.0, 1.0), "to its right": (-1.0, 0.0)}
    edge = {s: round(polygon_reach(hull, com[:2], np.array(u)), 4) for s, u in principal.items()}
    bound = []
    for force, dur in POINTS:
        offset = force * dur / mass / omega
        inside = sum(1 for a in angles if offset < polygon_reach(hull, com[:2], np.array([math.cos(a), math.sin(a)])))
        bound.append({"force_n": force, "duration_s": dur, "capture_offset_m": round(offset, 4),
                      "directions_over_the_feet": round(inside / directions, 4)})
    return {"mass_kg": round(mass, 2), "com_height_m": round(float(com[2]), 4), "omega": round(omega, 4),
            "edge_m": edge, "bound": bound, "hull": np.round(hull, 4).tolist()}


def markdown(raw: dict) -> list:
    f = raw["feet"]
    L = ["", "## How hard a push without a step", "",
         "One push per episode (4 s, the push at 1 s, random direction, "
         f"{raw['trials']} trials per point, seeds {raw['seed']}–{raw['seed'] + raw['trials'] - 1}), "
         f"`{raw['controller']}`; survival overall and by where the push sends the character "
         "(survived / trials in that sector):", "", "    " + raw["command"], "",
         "| push | variant | survival | " + " | ".join(SECTORS) + " |", "|---|---|---|" + "---|" * len(SECTORS)]
    for r in raw["rows"]:
        cells = [f"{a}/{n}" for a, n in (r["by_sector"][s] for s in SECTORS)]
        L.append(f"| {r['force_n']:g} N × {r['duration_s']:g} s ({r['impulse_ns']:g} N·s) | {r['variant']} | "
                 f"{100 * r['survival']:.0f} % | " + " | ".join(cells) + " |")
    e = f["edge_m"]
    L += ["", f"The feet at rest: the centre of mass is {100 * e['forward']:.1f} cm from the front of the support "
          f"polygon, {100 * e['backward']:.1f} cm from its back, {100 * e['to its left']:.1f} / "
          f"{100 * e['to its right']:.1f} cm from its left / right edge (mass {f['mass_kg']:g} kg, centre of mass "
          f"{f['com_height_m']:.2f} m high, ω = {f['omega']:.2f} /s). An impulse J moves the linear inverted "
          "pendulum's capture point v / ω = J / (m ω) beyond the centre of mass:", "",
          "| push | capture point beyond the centre of mass | directions in which it stays over the feet |",
          "|---|---|---|"]
    for b in f["bound"]:
        L.append(f"| {b['force_n']:g} N × {b['duration_s']:g} s | {100 * b['capture_offset_m']:.1f} cm | "
                 f"{100 * b['directions_over_the_feet']:.0f} % |")
    hard = next((r for r in raw["rows"] if r["variant"] == "all modules" and r["force_n"] == 150
                 and r["duration_s"] == 0.2), None)
    bound = next((b for b in f["bound"] if b["force_n"] == 150 and b["duration_s"] == 0.2), None)
    if hard and bound:
        p = bound["directions_over_the_feet"]
        L += ["", f"A 10 s episode of the push-recovery curve has five such pushes (150 N × 0.2 s). Survived "
              f"independently with this controller's {100 * hard['survival']:.0f} % a push, all five are survived "
              f"{100 * hard['survival'] ** 5:.0f} % of the time; issue 13 asks for 50 %, which needs about 87 % a "
              f"push. With both feet planted the capture point stays over the feet for {100 * p:.0f} % of push "
              f"directions, which allows about {100 * p ** 5:.0f} % for five in a row (the hip strategy adds a "
              "little): the target needs a step, a skill this hierarchy does not have."]
    L.append("")
    L.append(f"Measured in {raw['seconds']:.0f} s at load average {raw['loadavg'][0]:.2f}.")
    return L


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--controller", default=None)
    ap.add_argument("--trials", type=int, default=60)
    ap.add_argument("--seed", type=int, default=500000)
    ap.add_argument("--workers", type=int, default=0)
    ap.add_argument("--json", default=os.path.join(ROOT, "docs", "push_limits.json"))
    ap.add_argument("--from-json")
    a = ap.parse_args(argv)
    if a.from_json:
        raw = load_raw(a.from_json)
    else:
        path = a.controller or default_controller()
        ctl = Controller.load(path)
        t0 = time.monotonic()
        raw = {"command": ".venv/bin/python benchmarks/push_limits.py " + " ".join(argv or sys.argv[1:]),
               "controller": os.path.relpath(path, ROOT) if a.controller is None else path,
               "trials": a.trials, "seed": a.seed, "rows": single_pushes(ctl, a.trials, a.seed, a.workers),
               "feet": feet(ctl)}
        raw["seconds"] = round(time.monotonic() - t0, 1)
        raw["loadavg"] = list(os.getloadavg())
    write_raw(a.json, raw, markdown)
    return 0


if __name__ == "__main__":
    sys.exit(main())
