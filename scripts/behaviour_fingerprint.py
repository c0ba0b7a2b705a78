"""Fingerprint of behaviour, for refactoring: hashes of what the same seed must give again.

Tiny hierarchical and baseline runs (population 8, 2 generations a module, all three modules),
four playbacks of the shipped controller (plain; pushes and reach; posing only with pushes; a
given target_world) and an evaluation; ``--ray`` adds a tiny run on the Ray backend (2 actors,
chunks of 3) and says whether it equals the same run here. About 15 s (30 s with --ray).

    nice -n 10 .venv/bin/python scripts/behaviour_fingerprint.py [--ray] > before.json
    ... change the code ...
    nice -n 10 .venv/bin/python scripts/behaviour_fingerprint.py [--ray] | diff before.json -

Compare on one machine only: the hashes cover float bits, which may differ on another CPU.
"""
import hashlib
import json
import sys

import numpy as np

from blender_hierneat.sim.control.controller import Controller
from blender_hierneat.sim.control.playback import PlaybackRequest, evaluate_controller, play
from blender_hierneat.sim.physics.tasks import default_task
from blender_hierneat.sim.rig.files import default_controller, find_rig
from blender_hierneat.sim.rig.spec import RigSpec
from blender_hierneat.sim.training.trainer import Trainer, TrainSettings


def h(data) -> str:
    if isinstance(data, np.ndarray):
        data = data.tobytes()
    if isinstance(data, str):
        data = data.encode()
    return hashlib.sha256(data).hexdigest()[:16]


def settings(modules, baseline=False):
    tasks = {m: {**default_task(m).to_dict(), "seconds": 2.0} for m in ("standing", "reaching")}
    return TrainSettings(modules=list(modules), baseline=baseline, population=8,
                         generations={m: 2 for m in modules}, final_candidates=2, final_episodes=1,
                         validation_trials=2, tasks=tasks)


def main(argv) -> dict:
    out = {}
    spec = RigSpec.load(find_rig())
    for name, s in (("hier", settings(["posing", "standing", "reaching"])),
                    ("baseline", settings(["posing", "standing", "reaching"], baseline=True))):
        out[f"train_{name}"] = h(Trainer(spec, s, workers=1).run().to_json())

    ctl = Controller.load(default_controller())
    K = int(round(3.0 * ctl.sim.control_hz))
    target = np.tile([0.25, -0.35, 1.15], (K, 1)) + np.linspace(0, 0.1, K)[:, None]
    for name, req in (("play_plain", PlaybackRequest(seconds=3.0)),
                      ("play_push_reach", PlaybackRequest(pushes=True, reach=True, seed=7, seconds=4.0)),
                      ("play_posing_only", PlaybackRequest(modules=("posing",), pushes=True, seed=3, seconds=3.0)),
                      ("play_target_world", PlaybackRequest(reach=True, seconds=3.0, target_world=target))):
        traj, res = play(ctl, req)
        out[name] = h(traj.to_json()) + "/" + h(np.asarray(res.fitness))
    ev = evaluate_controller(ctl, trials=3, standing_seconds=3.0, reach_cycles=1)
    out["evaluate"] = h(json.dumps(ev, sort_keys=True, default=float))

    if "--ray" in argv:         # a tiny run on the Ray backend (2 actors, chunks of 3) = the same run here
        from blender_hierneat.sim.training.ray_backend import RayEvaluator

        s2 = settings(["posing", "standing"])
        here = Trainer(spec, s2, workers=1).run().to_json()
        t = Trainer(spec, s2, workers=1)
        with RayEvaluator(spec, t.sim, t.layout, num_workers=2, chunk_size=3, num_cpus=2) as ray_ev:
            t.evaluator = ray_ev
            there = t.run().to_json()
        out["ray_equals_local"], out["ray_run"] = here == there, h(there)
    return out


if __name__ == "__main__":
    json.dump(main(sys.argv[1:]), sys.stdout, indent=1)
    print()
