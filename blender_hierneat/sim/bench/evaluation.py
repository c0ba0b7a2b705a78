"""``python -m blender_hierneat.sim bench``: our generation against its two baselines, in one run.

1. eval_over_rollout: our evaluation of a population (lock-stepped Batch + one
   numpy pass of all networks per control step, full-length episodes, no
   early termination) divided by MuJoCo's raw open-loop ``mujoco.rollout`` of
   exactly the same number of steps on the same threads: the physical limit.
2. stock_over_ours: a whole generation the stock neat-python way
   (``FeedForwardNetwork.activate`` per genome per control step, one MjData per
   genome, ``ParallelEvaluator`` on all cores, stock ``DefaultReproduction``
   and ``DefaultGenome``) divided by ours (the same episodes, plus our
   reproduction), same genomes, same run.

Figures are medians over ``repeats`` (the stock path once: it is slow).
"""

from __future__ import annotations

import os
import random
import statistics
import time

import numpy as np

from ..physics.episodes import EpisodeRunner
from ..physics.layout import InputBuilder, make_layout, targets_from_outputs
from ..physics.mjcf import compile_model
from ..neat.evolution import Evolution
from ..neat.genome import NeatSettings, make_neat_config
from ..neat.network import compile_networks
from ..rig.spec import RigSpec
from ..physics.tasks import default_task, make_schedule
from .raw import initial_state

_WORKER = {}


def _timed(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _stock_worker_init(rig_json: str, seconds: float) -> None:
    spec = RigSpec.from_json(rig_json)
    cm = compile_model(spec)
    layout = make_layout(spec.dof_names)
    task = default_task("standing")
    _WORKER.update(cm=cm, layout=layout, inputs=InputBuilder(cm, layout),
                   sched=make_schedule(task, cm.settings.control_hz, 0, seconds=seconds))


def _stock_eval_genome(genome, config) -> float:
    """One episode the stock way: neat's pure-Python network, one MjData, mj_step."""
    import mujoco
    import neat

    cm, inputs, sched = _WORKER["cm"], _WORKER["inputs"], _WORKER["sched"]
    net = neat.nn.FeedForwardNetwork.create(genome, config)
    m = cm.model
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    mujoco.mj_forward(m, d)
    pelvis = cm.pelvis_body
    total = 0.0
    zero3 = np.zeros((1, 3))
    for k in range(sched.control_steps):
        x = inputs(d.qpos[None], d.qvel[None], d.sensordata[None], np.zeros(1), zero3)[0]
        y = np.asarray(net.activate(x.tolist()))[None]
        d.ctrl[:] = targets_from_outputs(cm, y)[0]
        d.xfrc_applied[pelvis, :3] = sched.force_at(k)
        for _ in range(cm.settings.substeps):
            mujoco.mj_step(m, d)
        total += float(d.sensordata[cm.sensor["head_pos"]][2])
    return total / sched.control_steps


def run_bench(spec: RigSpec, *, population: int = 150, seconds: float = 5.0, repeats: int = 3,
              threads: int = 0, seed: int = 1, initial_connection: str = "partial_direct 0.05") -> dict:
    """``initial_connection``: the genomes' start (neat syntax); "full_direct" gives the fully
    connected genomes for which stock reproduction is quadratic."""
    nthread = threads or os.cpu_count() or 1
    cm = compile_model(spec)
    layout = make_layout(spec.dof_names)
    task = default_task("standing")
    sched = make_schedule(task, cm.settings.control_hz, 0, seconds=seconds)
    K, sub = sched.control_steps, cm.settings.substeps
    rng = random.Random(seed)
    neat_settings = NeatSettings(pop_size=population, initial_connection=initial_connection)
    config = make_neat_config(layout.n_inputs, layout.n_outputs, neat_settings)
    evo = _structured_population(config, seed, rng)
    genomes = [g for _, g in evo.genomes()]

    ours_times, rollout_times = _eval_and_rollout_times(cm, layout, task, sched, genomes, population, nthread,
                                                        repeats)
    t_ours_eval = statistics.median(ours_times)
    t_rollout = statistics.median(rollout_times)
    ratios = sorted(o / r for o, r in zip(ours_times, rollout_times))

    # reproduction: ours (exact, fast) and stock, on the same evaluated genomes
    fit = {g.key: rng.random() for g in genomes}
    t_ours_repro = _our_reproduction_time(evo, config, fit, repeats)
    stock_config, stock_pop = _stock_population(layout, neat_settings, genomes, fit)
    t_stock_repro = _stock_reproduction_time(stock_config, stock_pop, population)
    t_stock_eval = _stock_eval_time(spec, seconds, nthread, stock_config, stock_pop)

    ours_gen = t_ours_eval + t_ours_repro
    stock_gen = t_stock_eval + t_stock_repro
    steps = population * K * sub
    return {
        "population": population, "episode_s": seconds, "physics_steps": steps, "threads": nthread,
        "raw_rollout_s": round(t_rollout, 3), "ours_eval_s": round(t_ours_eval, 3),
        "ours_reproduction_s": round(t_ours_repro, 4), "stock_eval_s": round(t_stock_eval, 3),
        "stock_reproduction_s": round(t_stock_repro, 4),
        "ours_generation_s": round(ours_gen, 3), "stock_generation_s": round(stock_gen, 3),
        "eval_over_rollout": round(t_ours_eval / t_rollout, 3),
        "eval_over_rollout_per_repeat": [round(r, 3) for r in ratios],
        "initial_connection": initial_connection,
        "stock_over_ours": round(stock_gen / ours_gen, 2),
        "mean_connections": round(float(np.mean([sum(c.enabled for c in g.connections.values()) for g in genomes])), 1),
    }


def _structured_population(config, seed: int, rng: random.Random) -> Evolution:
    """A population with some structure: three generations of random selection."""
    evo = Evolution.create(config, seed=seed)
    for _ in range(3):
        for _, g in evo.genomes():
            g.fitness = rng.random()
        evo.advance()
    return evo


def _eval_and_rollout_times(cm, layout, task, sched, genomes: list, population: int, nthread: int,
                            repeats: int):
    """Seconds per repeat of our evaluation of ``genomes`` (full episodes) and of MuJoCo's raw
    open-loop rollout of ``population`` such episodes on the same threads, interleaved, so that a
    noisy neighbour slows both alike."""
    import mujoco
    import mujoco.rollout

    runner = EpisodeRunner(cm, layout, nthread=nthread)

    def ours_eval():
        net = compile_networks([[g] for g in genomes], layout.n_inputs, layout.n_outputs)
        runner.run(net, len(genomes), task, sched, terminate=False)

    ours_eval()  # warm the batch
    init = np.repeat(initial_state(cm.model)[None], population, axis=0)
    ctrl = np.zeros((population, sched.control_steps * cm.settings.substeps, cm.model.nu))
    datas = [mujoco.MjData(cm.model) for _ in range(nthread)]
    ours_times, rollout_times = [], []
    for _ in range(repeats):
        ours_times.append(_timed(ours_eval, 1))
        rollout_times.append(_timed(lambda: mujoco.rollout.rollout(cm.model, datas, init, ctrl), 1))
    return ours_times, rollout_times


def _our_reproduction_time(evo: Evolution, config, fit: dict, repeats: int) -> float:
    """Median seconds of our reproduction + speciation (as in training) from the same state."""
    state = evo.to_dict()
    repro_times = []
    for _ in range(repeats):
        e = Evolution.from_dict(state, config)
        for _, g in e.genomes():
            g.fitness = fit[g.key]
        t0 = time.perf_counter()
        e.advance()
        repro_times.append(time.perf_counter() - t0)
    return statistics.median(repro_times)


def _stock_population(layout, neat_settings: NeatSettings, genomes: list, fit: dict):
    """(neat-python's stock config, the same genomes as stock DefaultGenomes with fitness ``fit``)."""
    import neat

    stock_config = make_neat_config(layout.n_inputs, layout.n_outputs, neat_settings,
                                    genome_type=neat.DefaultGenome, reproduction_type=neat.DefaultReproduction)
    stock_pop = {}
    for g in genomes:
        sg = neat.DefaultGenome(g.key)
        sg.nodes, sg.connections, sg.fitness = g.nodes, g.connections, fit[g.key]
        stock_pop[g.key] = sg
    return stock_config, stock_pop


def _stock_reproduction_time(stock_config, stock_pop: dict, population: int) -> float:
    """Seconds of one stock DefaultReproduction + speciation of ``stock_pop``."""
    import neat

    reporters = neat.reporting.ReporterSet()
    stagnation = stock_config.stagnation_type(stock_config.stagnation_config, reporters)
    repro = stock_config.reproduction_type(stock_config.reproduction_config, reporters, stagnation)
    species = stock_config.species_set_type(stock_config.species_set_config, reporters)
    species.speciate(stock_config, stock_pop, 0)
    t0 = time.perf_counter()
    offspring = repro.reproduce(stock_config, species, population, 0)
    species.speciate(stock_config, offspring, 1)
    return time.perf_counter() - t0


def _stock_eval_time(spec: RigSpec, seconds: float, nthread: int, stock_config, stock_pop: dict) -> float:
    """Seconds of one stock evaluation of ``stock_pop`` (ParallelEvaluator, warmed first)."""
    import neat

    with neat.ParallelEvaluator(nthread, _stock_eval_genome, initializer=_stock_worker_init,
                                initargs=(spec.to_json(), seconds)) as pe:
        items = list(stock_pop.items())
        pe.evaluate(items[: nthread * 2], stock_config)   # warm the workers (model compiled per process)
        t0 = time.perf_counter()
        pe.evaluate(items, stock_config)
        return time.perf_counter() - t0
