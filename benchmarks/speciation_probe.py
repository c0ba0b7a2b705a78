"""How many species the training's NEAT settings make, against the compatibility threshold (docs/speciation_probe.json).

    .venv/bin/python benchmarks/speciation_probe.py [--thresholds 3.0,2.2,2.1,2.05,2.0,1.95,1.5,0.5]
        [--population 40] [--generations 15] [--seeds 1,2,3] [--from-json docs/speciation_probe.json]

No physics: each module's population is created exactly as the Trainer creates
it (the training NEAT settings, the task's seed connections), then evolves
``--generations`` generations under random fitness, so what is measured is what
the genome distances and the threshold alone do. Reported per module and
threshold: species at generation 0 and at the end (median over seeds), and the
median compatibility distance between members of the final population.
"""
from __future__ import annotations

import argparse
import json
import os
import random
import sys

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
sys.path.insert(0, ROOT)

import numpy as np  # noqa: E402

from blender_hierneat.sim.bench.study_files import load_raw  # noqa: E402
from blender_hierneat.sim.control.controller import task_inputs  # noqa: E402
from blender_hierneat.sim.neat.evolution import Evolution  # noqa: E402
from blender_hierneat.sim.neat.genome import make_neat_config  # noqa: E402
from blender_hierneat.sim.physics.layout import make_layout  # noqa: E402
from blender_hierneat.sim.rig.files import find_rig  # noqa: E402
from blender_hierneat.sim.rig.spec import RigSpec  # noqa: E402
from blender_hierneat.sim.training.trainer import TrainSettings, add_seed_connections, derive_seed, seed_pairs  # noqa: E402
from blender_hierneat.sim.util.jsonio import atomic_write_text  # noqa: E402


def probe(spec, threshold: float, stage: str, seed: int, population: int, generations: int) -> dict:
    base = TrainSettings()
    s = TrainSettings(seed=seed, population=population,
                      neat={**base.neat, "compatibility_threshold": threshold})
    layout = make_layout(spec.dof_names)
    task = s.stage_task(stage)
    config = make_neat_config(layout.n_inputs, layout.n_outputs, s.neat_settings(stage))
    evo = Evolution.create(config, seed=derive_seed(seed, stage, "neat"))
    add_seed_connections(evo, seed_pairs(spec, layout, task, task_inputs(layout, task)))
    rng = random.Random(seed)
    counts = []
    for _ in range(generations):
        for _, g in evo.genomes():
            g.fitness = rng.random()
        counts.append(int(evo.advance()["species"]))
    gs = [g for _, g in evo.genomes()]
    d = [gs[i].distance(gs[j], config.genome_config) for i in range(len(gs)) for j in range(i + 1, len(gs))]
    return {"species": counts, "distance_median": float(np.median(d))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--thresholds", default="3.0,2.2,2.1,2.05,2.0,1.95,1.5,0.5")
    ap.add_argument("--population", type=int, default=40)
    ap.add_argument("--generations", type=int, default=15)
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--json", default=os.path.join(ROOT, "docs", "speciation_probe.json"))
    ap.add_argument("--from-json")
    a = ap.parse_args(argv)
    if a.from_json:
        raw = load_raw(a.from_json)
    else:
        spec = RigSpec.load(find_rig())
        rows = []
        for thr in [float(x) for x in a.thresholds.split(",")]:
            for stage in ("posing", "standing", "reaching"):
                runs = [probe(spec, thr, stage, sd, a.population, a.generations) for sd in map(int, a.seeds.split(","))]
                rows.append({"threshold": thr, "module": stage,
                             "species_first": [r["species"][0] for r in runs],
                             "species_last": [r["species"][-1] for r in runs],
                             "distance_median": round(float(np.median([r["distance_median"] for r in runs])), 4)})
        raw = {"command": "python benchmarks/speciation_probe.py " + " ".join(argv or sys.argv[1:]),
               "population": a.population, "generations": a.generations, "seeds": a.seeds, "rows": rows}
    L = ["## Speciation probe (no physics, random fitness)", "",
         f"The training's NEAT settings, population {raw['population']}, {raw['generations']} generations, seeds "
         f"{raw['seeds']}: species after the first and the last generation (per seed), median distance in the final "
         "population.", "", "    " + raw["command"], "",
         "| threshold | module | species, first generation | species, last | median distance at the end |",
         "|---|---|---|---|---|"]
    for r in raw["rows"]:
        L.append(f"| {r['threshold']} | {r['module']} | {', '.join(map(str, r['species_first']))} | "
                 f"{', '.join(map(str, r['species_last']))} | {r['distance_median']:.3f} |")
    raw["markdown"] = L + [""]
    atomic_write_text(a.json, json.dumps(raw, indent=1) + "\n")
    print("\n".join(L))
    return 0


if __name__ == "__main__":
    sys.exit(main())
