"""Would a linear balance prior give standing a better start than "change nothing"? (a probe)

    .venv/bin/python benchmarks/balance_prior_probe.py CONTROLLER [--trials 40] [--workers 2]
        [--dofs "@legs,@trunk,!@toes"] [--kp 0.25,0.5,1,2] [--kd 0,0.1,0.3] [--horizon 0.2]

Reaching starts from a kinematic prior (physics/reach_prior.py); standing starts from weight 0,
so on rigs where evolution finds nothing better it ships adding nothing (docs/bench_rigs.md).
This probe asks whether the simplest analogue for standing stands the pushes better than the
posing module alone, without any training: a centre-of-mass servo on standing's own seed
connections (com and com_vel inputs -> the chosen DoFs' PD target offsets),

    offset = -G+ (kp * com + kd * com_vel / COM_VEL_SCALE),

where G (2 x DoFs) is measured in the simulator: how far each DoF's PD target offset moves the
com input (x, y) in ``--horizon`` seconds from the character settled under its posing module.

CONTROLLER: a trained controller of the rig (its posing module is used, frozen; the rest of it
is ignored). Prints the posing module's survival alone (and PD alone) and then, for each kp and
kd, the survival with the prior on the same ``--trials`` pushed 10 s episodes (seeds 12346 +
1000 i, the README's "Any character" episodes) and how the failed ones failed.

    .venv/bin/python benchmarks/balance_prior_probe.py --train 1,2,3 [--rig RIG] [--kp 0.25] [--kd 0.3]

trains the default hierarchy like ``bench-train`` (default settings), except that standing's
first population starts from the prior (the first --kp and --kd, on --dofs; G measured under
the posing module just trained), and prints per seed the
generations and simulated seconds to each module's target.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from types import SimpleNamespace

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
sys.path.insert(0, ROOT)

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from blender_hierneat.sim.control.controller import Controller, build_network  # noqa: E402
from blender_hierneat.sim.control.playback import standing_figures  # noqa: E402
from blender_hierneat.sim.physics.episodes import EpisodeRunner  # noqa: E402
from blender_hierneat.sim.physics.layout import COM_VEL_SCALE, targets_from_outputs  # noqa: E402
from blender_hierneat.sim.physics.mjcf import compile_model  # noqa: E402
from blender_hierneat.sim.physics.tasks import LEG_AND_TRUNK_OUTPUTS, match_dofs  # noqa: E402


def floats(text: str) -> list[float]:
    return [float(v) for v in text.split(",")]


def measure_g(cm, layout, runner, posing, cols, horizon: float) -> np.ndarray:
    """G (2 x len(cols)): how far a 0.02 rad offset of each DoF's PD target moves the com input
    (x, y) in ``horizon`` s, from the character settled 1 s under the ``posing`` modules (which
    must read the bias only: their output is taken as a constant)."""
    model = cm.model
    bias_only = np.zeros((1, layout.n_inputs))
    bias_only[0, layout.index("bias")] = 1.0
    pose_out = build_network(layout, posing, copies=1).activate(bias_only)[0]
    com_in = [layout.index("com:x"), layout.index("com:y")]

    def hold(data, out, seconds):
        data.ctrl[:] = targets_from_outputs(cm, out[None, :])[0]
        for _ in range(int(round(seconds / model.opt.timestep))):
            mujoco.mj_step(model, data)

    def com(data):
        x = runner.inputs(data.qpos[None].copy(), data.qvel[None].copy(), data.sensordata[None].copy(),
                          np.zeros(1), np.zeros((1, 3)))
        return x[0, com_in]

    def copy_of(data):
        d = mujoco.MjData(model)
        mujoco.mj_copyData(d, model, data)
        return d

    settled = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, settled, 0)
    hold(settled, pose_out, 1.0)
    base = copy_of(settled)
    hold(base, pose_out, horizon)
    c0, delta = com(base), 0.02
    G = np.zeros((2, len(cols)))
    for k, j in enumerate(cols):
        d, out = copy_of(settled), pose_out.copy()
        out[j] += delta
        hold(d, out, horizon)
        G[:, k] = (com(d) - c0) / delta
    return G


def prior_weights(G: np.ndarray, cols, layout, kp: float, kd: float) -> dict:
    """{(input key, output key): weight} of the prior offset = -G+ (kp com + kd com_vel / COM_VEL_SCALE)."""
    Gp = np.linalg.pinv(G)
    index = {n: -(i + 1) for i, n in enumerate(layout.inputs)}
    weights = {}
    for k, j in enumerate(cols):
        for axis, name in enumerate("xy"):
            weights[(index[f"com:{name}"], j)] = float(-kp * Gp[k, axis])
            weights[(index[f"com_vel:{name}"], j)] = float(-kd * Gp[k, axis] / COM_VEL_SCALE)
    return weights


def train(a) -> int:
    """--train: bench-train's runs with standing started from the prior."""
    from blender_hierneat.sim.bench.training import train_one
    from blender_hierneat.sim.rig.files import find_rig
    from blender_hierneat.sim.rig.spec import RigSpec
    from blender_hierneat.sim.training.trainer import Trainer, set_seed_weights

    class PriorTrainer(Trainer):
        def _apply_seed_weights(self, stage, pairs):
            super()._apply_seed_weights(stage, pairs)
            if self.settings.stage_task(stage).name != "standing":
                return
            cols = [self.spec.dof_names.index(d) for d in match_dofs(self.spec, a.dofs.split(","))]
            posing = [m for m in self.frozen if m.task.name == "posing"]
            G = measure_g(self.cm, self.layout, self.runner, posing, cols, a.horizon)
            weights = prior_weights(G, cols, self.layout, a.kp[0], a.kd[0])
            have = set(pairs)
            set_seed_weights(self.evolution, {k: w for k, w in weights.items() if k in have})

    spec = RigSpec.load(a.rig or find_rig())
    for seed in (int(v) for v in a.train.split(",")):
        r = train_one(spec, seed, workers=a.workers, trainer_type=PriorTrainer)
        mods = "; ".join(f"{m['module']} {'met' if m['target_met'] else 'MISSED'} at gen {m['generations']}, "
                         f"{m['simulated_s']:.0f} s simulated" for m in r["modules"])
        print(f"seed {seed}: {r['simulated_s']:.0f} s simulated, {r['wall_s']:.0f} s wall "
              f"(load {r['load_average'][0]}-{r['load_average'][1]}): {mods}", flush=True)
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("controller", nargs="?")
    ap.add_argument("--train", metavar="SEEDS", help="train with standing started from the prior (see above)")
    ap.add_argument("--rig", help="--train: the rig (default: the default humanoid)")
    ap.add_argument("--trials", type=int, default=40)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--dofs", default=",".join(LEG_AND_TRUNK_OUTPUTS),
                    help="DoF patterns the prior drives (default: standing's seed outputs)")
    ap.add_argument("--kp", type=floats, default=floats("0.25,0.5,1,2"))
    ap.add_argument("--kd", type=floats, default=floats("0,0.1,0.3"))
    ap.add_argument("--horizon", type=float, default=0.2, help="seconds over which G is measured")
    a = ap.parse_args(argv)
    if a.train:
        return train(a)
    if not a.controller:
        ap.error("a controller, or --train SEEDS")
    with open(a.controller) as fh:
        ctl = Controller.from_dict(json.load(fh))
    spec, layout = ctl.spec, ctl.layout
    cm = compile_model(spec, ctl.sim)
    runner = EpisodeRunner(cm, layout, nthread=a.workers)
    posing = [m for m in ctl.modules if m.task.name == "posing"]
    task = ctl.task("standing")
    seeds = [12346 + 1000 * i for i in range(a.trials)]
    dofs = match_dofs(spec, a.dofs.split(","))
    cols = [spec.dof_names.index(d) for d in dofs]
    G = measure_g(cm, layout, runner, posing, cols, a.horizon)
    strongest = sorted(zip(np.abs(G).max(axis=0), dofs))[-4:]
    print(f"{spec.name}: {len(cols)} DoFs; the largest |G| (m of com per rad): "
          + ", ".join(f"{n} {g:.3f}" for g, n in reversed(strongest)), flush=True)

    def prior(kp, kd):
        conns = {k: SimpleNamespace(weight=w, enabled=True) for k, w in prior_weights(G, cols, layout, kp, kd).items()}
        return SimpleNamespace(key=0, nodes={}, connections=conns)

    reads = [n for n in layout.inputs if n.startswith(("com:", "com_vel:"))]
    t0 = time.perf_counter()
    alone = standing_figures(runner, build_network(layout, posing, copies=a.trials), task, seeds)
    print(f"posing alone {alone['standing_survival']} (PD alone {alone['pd_only_standing_survival']}), "
          f"failed: {alone['standing_failures']}", flush=True)
    for kp in a.kp:
        for kd in a.kd:
            net = build_network(layout, posing, candidates=[prior(kp, kd)] * a.trials, candidate_inputs=reads)
            f = standing_figures(runner, net, task, seeds, pd_baseline=False)
            print(f"kp {kp:g} kd {kd:g}: {f['standing_survival']}, failed: {f['standing_failures']} "
                  f"({time.perf_counter() - t0:.0f} s)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
