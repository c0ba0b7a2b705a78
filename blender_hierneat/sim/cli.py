"""Command line: ``python -m blender_hierneat.sim <command> [options]``.

Commands: ``mjcf`` (rig -> MuJoCo XML), ``simulate`` (the rest-pose humanoid
held by PD alone), ``report`` (the export report of a rig), ``check-rig`` (its PD-alone check:
what stands, what fails first and why), ``train``, ``evaluate``, ``play``, ``plot``, ``bench``,
``bench-raw`` (MuJoCo throughput on the model), ``bench-train`` (time to the behaviour
targets over seeds), ``demo`` (the main job).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from typing import Optional

def _load_rig(path: Optional[str]):
    from .rig.spec import RigSpec

    from .rig.files import find_rig

    return RigSpec.load(path or find_rig())


def cmd_mjcf(args) -> int:
    from .physics.mjcf import SimSettings, build_mjcf
    from .util.jsonio import atomic_write_text

    spec = _load_rig(args.rig)
    xml = build_mjcf(spec, SimSettings(), with_meshes=not args.no_meshes)
    import mujoco

    mujoco.MjModel.from_xml_string(xml)  # never write a model that does not compile
    atomic_write_text(args.out, xml)
    print(f"wrote {args.out}: {len(spec.bodies)} bodies, {len(spec.dofs)} actuated DoFs")
    return 0


def cmd_simulate(args) -> int:
    from .physics.mjcf import compile_model
    from .physics.pd_check import rest_pose_stand

    spec = _load_rig(args.rig)
    cm = compile_model(spec)
    result = rest_pose_stand(cm, seconds=args.seconds)
    print(json.dumps(result))
    return 0


def cmd_report(args) -> int:
    from .physics.report import export_report

    report = export_report(_load_rig(args.rig), seconds=args.seconds)
    print(report.to_json() if args.json else "\n".join(report.lines()))
    return 0


def cmd_check_rig(args) -> int:
    """The PD-alone check of a rig: bodies, DoFs, masses, excluded pairs, and what stands or fails first."""
    from .physics.pd_check import check_rig
    from .util.jsonio import atomic_write_text

    spec = _load_rig(args.rig)
    report = check_rig(spec, seconds=args.seconds)
    print(report.text())
    if args.json:
        atomic_write_text(args.json, json.dumps(report.to_dict(), indent=1) + "\n")
    return 0 if report.stands else 1


def cmd_bench_raw(args) -> int:
    from .bench.raw import run

    spec = _load_rig(args.rig)
    print(json.dumps(run(spec, seconds=args.seconds, nbatch=args.batch, compare_legacy=args.compare_legacy)))
    return 0


QUICK_BUDGET = {"population": 40, "generations": {"posing": 6, "standing": 6, "reaching": 6}}

# evaluation figure -> (target key, "min" or "max", label) for the main job's summary
_TARGET_FIGURES = (("posing_rms_rad", "posing", "max", "posing RMS {:.3f} rad"),
                   ("standing_survival", "standing", "min", "standing {:.0%} under pushes"),
                   ("reach_error_m", "reaching", "max", "reach error {:.3f} m"))


def _targets_summary(figures: dict) -> tuple[int, str]:
    """(how many of the three behaviour targets the figures meet, one line naming each)."""
    from .control.playback import DEFAULT_TARGETS

    met, parts = 0, []
    for key, module, kind, label in _TARGET_FIGURES:
        v, t = figures.get(key), DEFAULT_TARGETS[key]
        ok = v is not None and (v <= t if kind == "max" else v >= t)
        if key == "standing_survival":
            ok = ok and v > figures.get("pd_only_standing_survival", -1.0)
        if key == "reach_error_m":
            ok = ok and figures.get("reach_falls", 1) <= DEFAULT_TARGETS["reach_falls"]
        met += ok
        text = label.format(v) if v is not None else "n/a"
        if key == "standing_survival" and "pd_only_standing_survival" in figures:
            text += f", PD alone {figures['pd_only_standing_survival']:.0%}"
        parts.append(f"{module} {'met' if ok else 'MISSED'} ({text})")
    return met, "; ".join(parts)


def cmd_demo(args) -> int:
    """The main job on a rig: model, rest-pose check, train the hierarchy to its targets, the baseline
    for the same wall time, evaluate both, plot both."""
    import time

    from .control.controller import Controller
    from .training.events import EventLog
    from .physics.mjcf import SimSettings, build_mjcf, compile_model
    from .control.playback import evaluate_controller
    from .training.plot import plot_runs
    from .util.jsonio import atomic_write_text
    from .physics.pd_check import rest_pose_stand
    from .training.trainer import Trainer, TrainSettings

    out = args.out
    os.makedirs(out, exist_ok=True)
    spec = _load_rig(args.rig)
    xml_path = os.path.join(out, f"{spec.name}.xml")
    atomic_write_text(xml_path, build_mjcf(spec, SimSettings()))
    print(f"[1] model: {xml_path} ({len(spec.bodies)} bodies, {len(spec.dofs)} DoFs, {spec.total_mass:.1f} kg)")
    cm = compile_model(spec)
    stand = rest_pose_stand(cm, seconds=20.0)
    atomic_write_text(os.path.join(out, "rest_pose_stand.json"), json.dumps(stand, indent=1) + "\n")
    print(f"[2] rest pose held by PD alone: upright {stand['upright_s']} s of {stand['simulated_s']} s, "
          f"COM drift {stand['max_com_drift_m']} m, warnings {stand['warnings'] or 'none'}")

    budget = QUICK_BUDGET if args.budget == "quick" else {}
    paths, walls = {}, {}
    for label in ("hierarchical", "baseline"):
        for name in (f"events_{label}.jsonl", f"controller_{label}.json"):
            if os.path.exists(os.path.join(out, name)):
                os.unlink(os.path.join(out, name))
    # The hierarchy trains here and the baseline at the same time in a worker process, each on half
    # the cores, so the baseline gets the hierarchy's wall time and compute: when the hierarchy is
    # done, the stop file tells the baseline to finish its generation (its cap is the sum of the
    # modules' budgets).
    cores = args.workers or os.cpu_count() or 1
    own = cores if args.no_baseline else max(1, cores // 2)
    stop_file = os.path.join(out, ".hierarchy_done")
    if os.path.exists(stop_file):
        os.unlink(stop_file)
    child = None if args.no_baseline else _start_baseline(args, out, budget, max(1, cores - own), stop_file)
    try:
        t0 = time.monotonic()
        label = "hierarchical"
        events_path, ctl_path = os.path.join(out, f"events_{label}.jsonl"), os.path.join(out, f"controller_{label}.json")
        events = EventLog(events_path, progress=None)
        outcome, ctl = Trainer(spec, TrainSettings(seed=args.seed, **budget), workers=own,
                               events=events).run_job(ctl_path)
        events.close()
        if outcome != "done":
            print(f"\n[3] {label} training cancelled", file=sys.stderr)
            return 130
        walls[label] = time.monotonic() - t0
        paths[label] = (ctl_path, events_path)
        print(f"\n[3] trained {label} ({', '.join(ctl.module_names())}) in {walls[label]:.0f} s "
              f"on {own} thread(s): {ctl_path}")
        if child is not None:
            atomic_write_text(stop_file, f"{walls[label]:.3f}\n")
            code = child.wait()
            child = None
            label = "baseline"
            ctl_path = os.path.join(out, f"controller_{label}.json")
            if code != 0 or not os.path.exists(ctl_path):
                print(f"[3] the baseline run failed (exit {code}): see {os.path.join(out, 'baseline.log')}",
                      file=sys.stderr)
                return 1
            walls[label] = time.monotonic() - t0
            paths[label] = (ctl_path, os.path.join(out, f"events_{label}.jsonl"))
            with open(paths[label][1], encoding="utf-8") as fh:
                gens = sum(1 for line in fh if '"type": "generation"' in line)
            print(f"[3] trained baseline (one network, {gens} generations) beside it on {max(1, cores - own)} "
                  f"thread(s), stopped at the first generation end after the hierarchy's {walls['hierarchical']:.0f} s "
                  f"(at {walls[label]:.0f} s): {ctl_path}")
    finally:
        if child is not None:       # the hierarchy failed or was interrupted: no orphan baseline
            child.terminate()
            child.wait()
        if os.path.exists(stop_file):
            os.unlink(stop_file)
    figures, summary = {}, {}
    for label, (ctl_path, _) in paths.items():
        figures[label] = evaluate_controller(Controller.load(ctl_path), trials=args.trials, workers=args.workers)
        summary[label] = _targets_summary(figures[label])
    atomic_write_text(os.path.join(out, "evaluate.json"), json.dumps(figures["hierarchical"], indent=1) + "\n")
    if "baseline" in figures:
        atomic_write_text(os.path.join(out, "evaluate_baseline.json"), json.dumps(figures["baseline"], indent=1) + "\n")
    for label in figures:
        print(f"[4] evaluate {label} ({args.trials} trials, unseen seeds): {summary[label][0]}/3 targets: "
              f"{summary[label][1]}")
    h = summary["hierarchical"][0]
    if "baseline" in summary:
        b = summary["baseline"][0]
        verdict = (f"hierarchy ahead: {h}/3 targets vs baseline {b}/3 in the same wall time" if h > b else
                   f"hierarchy NOT ahead: {h}/3 targets vs baseline {b}/3 in the same wall time")
    else:
        verdict = f"hierarchy: {h}/3 targets (no baseline run)"
    if h < 3:
        print(f"[4] the hierarchy missed {3 - h} target(s): {summary['hierarchical'][1]}")
    png = plot_runs([p[1] for p in paths.values()], os.path.join(out, "fitness.png"),
                    title=f"{spec.name}: hierarchical vs baseline ({args.budget} budget)",
                    note=f"{verdict}. Hierarchical: {summary['hierarchical'][1]}."
                         + (f" Baseline: {summary['baseline'][1]}." if "baseline" in summary else ""))
    print(f"[5] fitness plot: {png} ({verdict})")
    return 0


def _start_baseline(args, out: str, budget: dict, workers: int, stop_file: str):
    """The main job's baseline as a `train --baseline` worker process (its output in out/baseline.log);
    it stops when ``stop_file`` appears, and by itself if this process dies (its stdin closes)."""
    import subprocess

    cmd = [sys.executable, "-m", __package__, "train", "--baseline", "--seed", str(args.seed),
           "--workers", str(workers), "--out", os.path.join(out, "controller_baseline.json"),
           "--events", os.path.join(out, "events_baseline.jsonl"), "--stop-file", stop_file,
           "--watch-stdin", "--quiet"]
    if args.rig:
        cmd += ["--rig", args.rig]
    if budget:
        cmd += ["--population", str(budget["population"]),
                "--generations", str(max(budget["generations"].values()))]
    log = open(os.path.join(out, "baseline.log"), "w", encoding="utf-8")
    try:
        return subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=log, stderr=subprocess.STDOUT)
    finally:
        log.close()


def _modules_arg(text: Optional[str]) -> Optional[list[str]]:
    if text is None:
        return None
    mods = [m.strip() for m in text.split(",") if m.strip()]
    if not mods:
        raise ValueError("--modules is empty")
    return mods


def _seed_arg(text: str) -> int:
    try:
        v = int(text, 10)
    except ValueError:
        raise argparse.ArgumentTypeError(f"seed must be a whole number, got {text!r}") from None
    if not 0 <= v <= 2 ** 31 - 1:
        raise argparse.ArgumentTypeError(f"seed must be in 0..{2 ** 31 - 1}, got {v}")
    return v


def _at_least(minimum: int):
    def parse(text: str) -> int:
        try:
            v = int(text, 10)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if v < minimum:
            raise argparse.ArgumentTypeError(f"expected a number >= {minimum}, got {v}")
        return v
    return parse


_positive_int = _at_least(1)


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        v = float("nan")
    if not (v > 0 and v != float("inf")):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return v


class _Parser(argparse.ArgumentParser):
    """argparse, but a bad flag is one line (``error: train: argument --seed: ...``), exit code 2."""

    def error(self, message: str):
        self.exit(2, f"error: {self.prog.removeprefix('python -m blender_hierneat.sim ')}: {message} "
                     f"(see --help)\n")


def cmd_train(args) -> int:
    from .training.trainer import Trainer, install_stop_handlers
    from .training.events import EventLog
    from .training.jobs import train_request

    if args.address and args.backend != "ray":
        raise ValueError("--address needs --backend ray")
    # everything is checked before anything is written: the rig, the options, the settings file, the checkpoint
    spec = _load_rig(args.rig)
    request = train_request(modules=args.modules, baseline=args.baseline, population=args.population,
                            generations=args.generations or 0, seed=args.seed, workers=args.workers,
                            settings_path=args.settings or "")
    settings = request.train_settings()
    if args.resume and os.path.exists(os.path.join(args.resume, "checkpoint.json")):
        trainer = Trainer.resume(spec, args.resume, expect=settings, workers=args.workers)
        print(f"resuming from {args.resume}", file=sys.stderr)
    else:
        trainer = Trainer(spec, settings, workers=args.workers, checkpoint_dir=args.resume)
    out_folder_existed = os.path.isdir(os.path.dirname(os.path.abspath(args.out)))
    events = EventLog(args.events, progress=None if not args.quiet else False)
    trainer.events = events
    evaluator = None
    try:
        try:
            if args.backend == "ray":  # Ray is imported only here, never by the rest of the package
                from .training.ray_backend import RayBackendError, RayEvaluator

                try:
                    evaluator = RayEvaluator(trainer.spec, trainer.sim, trainer.layout, address=args.address,
                                             num_workers=args.workers or None, chunk_size=args.chunk_size)
                except RayBackendError as exc:
                    trainer.reporter.job_failed(str(exc))
                    print(f"error: {exc}", file=sys.stderr)
                    return 2
                evaluator.cancel = trainer.cancel_requested
                trainer.evaluator = evaluator
                print(f"ray backend: {evaluator.num_workers} workers", file=sys.stderr)
            install_stop_handlers(trainer, watch_stdin=args.watch_stdin)
            if args.stop_file:
                from .training.trainer import on_file_created

                on_file_created(args.stop_file, trainer.stop_requested.set)
        except Exception as exc:  # the event stream must say why a job died
            trainer.reporter.job_failed(exc)
            raise
        # the trainer's reporter writes every event, done/cancelled/error included
        outcome, ctl = trainer.run_job(args.out, save=lambda c: _save_controller(c, args.out, args.resume,
                                                                                  out_folder_existed))
        if outcome == "cancelled":
            print(f"\ncancelled: wrote the best controller so far to {args.out}" if ctl is not None else
                  "\ncancelled before any generation finished: no controller written", file=sys.stderr)
            return 130
        print(f"\nwrote {args.out} (modules: {', '.join(ctl.module_names())})", file=sys.stderr)
        return 0
    finally:
        if evaluator is not None:
            if evaluator.retries:
                print(f"ray backend: {evaluator.retries} chunk(s) re-run on another worker after a worker was lost",
                      file=sys.stderr)
            evaluator.close()
        events.close()


def _save_controller(ctl, path: str, checkpoint_dir, folder_existed: bool) -> None:
    folder = os.path.dirname(os.path.abspath(path))
    if folder_existed and not os.path.isdir(folder):
        raise OSError(f"the folder {folder} was deleted while training: the controller is not written")
    try:
        ctl.save(path)
    except OSError as exc:
        kept = f"; the checkpoint in {checkpoint_dir} is kept: run the same command again to finish" \
            if checkpoint_dir else ""
        raise OSError(f"cannot write controller {path}: {exc.strerror or exc}{kept}") from None


def cmd_evaluate(args) -> int:
    from .control.controller import Controller
    from .control.playback import evaluate_controller

    ctl = Controller.load(args.controller)
    out = evaluate_controller(ctl, enabled=_modules_arg(args.modules), trials=args.trials, seed=args.seed,
                              workers=args.workers)
    text = json.dumps(out)
    print(text)
    if args.out:
        from .util.jsonio import atomic_write_text

        atomic_write_text(args.out, json.dumps(out, indent=1) + "\n")
    return 0


TARGET_FORMAT = "hierneat-target/1"


def _target_file(path: str):
    """A reach target per control step: JSON ``{"format": "hierneat-target/1", "target_world": [[x, y, z], ...]}``."""
    import numpy as np

    from .util.jsonio import load_json_file, strict_json_loads

    data = load_json_file(path, "target file", 64 << 20, ValueError,
                          lambda text: strict_json_loads(text, path, ValueError))
    if not isinstance(data, dict) or data.get("format") != TARGET_FORMAT:
        raise ValueError(f"{path}: not a {TARGET_FORMAT} file")
    tw = np.asarray(data.get("target_world"), dtype=np.float64)
    if tw.ndim != 2 or tw.shape[1] != 3 or not np.all(np.isfinite(tw)):
        raise ValueError(f"{path}: target_world must be finite [[x, y, z], ...], got shape {tw.shape}")
    return tw


def _push_arg(text: str):
    from .control.playback import ScenePush

    try:
        t, fx, fy, fz, dur = (float(v) for v in text.split(","))
        return ScenePush(time=t, force=(fx, fy, fz), duration=dur)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"--push wants T,FX,FY,FZ,DUR (seconds, newtons, seconds), got "
                                         f"{text!r}: {exc}") from None


def cmd_play(args) -> int:
    from .control.controller import Controller
    from .control.playback import PlaybackRequest, describe, fall_time, play, push_outcomes
    from .training.events import EventLog

    ctl = Controller.load(args.controller)
    request = PlaybackRequest(modules=() if args.pd_only else _modules_arg(args.modules), pushes=args.pushes,
                              reach=args.reach, seed=args.seed, seconds=args.seconds, fps=args.fps,
                              target_world=_target_file(args.target_file) if args.target_file else None,
                              scene_pushes=tuple(args.push or ()))
    events = EventLog(args.events, progress=False) if args.events else None
    if args.watch_stdin:
        from .training.trainer import on_stdin_closed

        on_stdin_closed(lambda: None)
    try:
        def progress(k, steps):
            if events is not None:
                events.emit("progress", step=int(k), steps=int(steps))

        traj, res = play(ctl, request, progress=progress)
        if args.out:
            traj.save(args.out)
        summary = {"frames": traj.frame_count, "fps": traj.fps, "fell": bool(res.fall_step[0] >= 0),
                   "fell_at_s": fall_time(ctl, res), "reach_end_errors_m": [round(e, 4) for e in res.reach_end_errors[0]],
                   "description": describe(ctl, traj, res, request), "out": args.out}
        if request.scene_pushes:
            summary["placed_pushes"] = push_outcomes(ctl, request, res)
        if events is not None:
            events.emit("done", **summary)
        print(json.dumps(summary))
        return 0
    except Exception as exc:
        if events is not None:
            events.emit("error", message=f"{type(exc).__name__}: {exc}")
        raise
    finally:
        if events is not None:
            events.close()


def _preview_once(spec, checkpoint: str, seconds: float, fps: float, seed: int, out: str) -> dict:
    """Play the best controller of ``checkpoint`` (the current module's best genome on its own task)
    for ``seconds``; write the trajectory to ``out``; return the summary."""
    from .control.playback import PlaybackRequest, describe, play
    from .training.trainer import Trainer

    trainer = Trainer.resume(spec, checkpoint, workers=1)
    ctl = trainer.controller(partial=True)
    if not ctl.modules:
        raise ValueError(f"{checkpoint}: no generation has finished yet, nothing to preview")
    task = ctl.modules[-1].task.name
    request = PlaybackRequest(pushes=task == "standing", reach=task == "reaching", seed=seed,
                              seconds=seconds, fps=fps)
    traj, res = play(ctl, request)
    traj.save(out)
    return {"module": ctl.modules[-1].name, "generations": len(ctl.modules[-1].history),
            "description": describe(ctl, traj, res), "frames": traj.frame_count}


def _serve_previews(args) -> int:
    """``preview --serve``: one JSON request a line on stdin (``{"id", "seconds", "fps", "seed"}``),
    each answered by a ``done`` or ``error`` event with that ``request`` id; stdin closed: exit 0."""
    from .training.events import EventLog

    spec = _load_rig(args.rig)
    events = EventLog(args.events, progress=False) if args.events else None
    try:
        for line in sys.stdin:
            if not line.strip():
                continue
            rid = None
            try:
                req = json.loads(line)
                rid = req["id"]
                summary = _preview_once(spec, args.checkpoint, _positive_float(str(req.get("seconds", args.seconds))),
                                        _positive_float(str(req.get("fps", args.fps))), int(req.get("seed", 0)),
                                        args.out)
                if events is not None:
                    events.emit("done", request=rid, **summary)
            except Exception as exc:          # answer it and wait for the next one
                if events is not None:
                    events.emit("error", request=rid, message=f"{type(exc).__name__}: {exc}")
    finally:
        if events is not None:
            events.close()
    return 0


def cmd_preview(args) -> int:
    """The best controller of a running job's checkpoint, played on the current module's task."""
    from .training.events import EventLog
    from .training.trainer import on_stdin_closed

    if args.serve:
        return _serve_previews(args)
    if args.watch_stdin:
        on_stdin_closed(lambda: None)
    summary = _preview_once(_load_rig(args.rig), args.checkpoint, args.seconds, args.fps, args.seed, args.out)
    if args.events:
        events = EventLog(args.events, progress=False)
        events.emit("done", **summary)
        events.close()
    print(json.dumps(summary))
    return 0


def cmd_plot(args) -> int:
    from .training.plot import plot_runs

    print(plot_runs(args.events, args.out))
    return 0


def cmd_bench(args) -> int:
    from .bench.evaluation import run_bench

    spec = _load_rig(args.rig)
    result = run_bench(spec, population=args.population, seconds=args.seconds, repeats=args.repeats,
                       initial_connection=args.initial_connection)
    print(json.dumps(result))
    return 0


def cmd_bench_train(args) -> int:
    from .bench.training import run_bench_train
    from .training.jobs import train_request

    spec = _load_rig(args.rig)
    settings = train_request(settings_path=args.settings or "").train_settings()
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    if args.out_dir:
        os.makedirs(args.out_dir, exist_ok=True)
    result = run_bench_train(spec, seeds, workers=args.workers, out=sys.stdout, out_dir=args.out_dir,
                             settings=settings)
    print(f"median over {len(seeds)} seeds: {result['seconds_to_targets']:.0f} s wall to the targets "
          f"({result['targets_met']}/{result['runs']} seeds met all), {result['simulated_seconds']:.0f} s simulated, "
          f"raw rollout of the same steps {result['raw_rollout_s']:.0f} s (x{result['over_raw_rollout']:.2f})")
    print(json.dumps(result))
    return 0


def build_parser() -> argparse.ArgumentParser:
    from .training.settings import MIN_POPULATION

    ap = _Parser(prog="python -m blender_hierneat.sim", description="blender_hierneat simulation, evolution and playback")
    sub = ap.add_subparsers(dest="command", required=True)

    p = sub.add_parser("mjcf", help="write the MuJoCo model (MJCF XML) of a rig")
    p.add_argument("--rig", help="RigSpec JSON (default: the 16-body humanoid)")
    p.add_argument("--out", required=True, help="output .xml")
    p.add_argument("--no-meshes", action="store_true", help="leave out the visual meshes")
    p.set_defaults(func=cmd_mjcf)

    p = sub.add_parser("simulate", help="simulate the rest pose held by PD alone; print what happened")
    p.add_argument("--rig")
    p.add_argument("--seconds", type=_positive_float, default=20.0)
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("report", help="the export report of a rig: bodies, DoFs, merged bones, masses, "
                                      "and whether it stands under PD alone")
    p.add_argument("--rig")
    p.add_argument("--seconds", type=float, default=20.0, help="length of the PD-alone check (s)")
    p.add_argument("--json", action="store_true", help="one JSON object instead of text")
    p.set_defaults(func=cmd_report)

    p = sub.add_parser("check-rig", help="the rig's report: bodies, DoFs, masses, excluded pairs, and whether it "
                                         "stands under PD alone (exit 1 if not, with what fails first and why)")
    p.add_argument("--rig")
    p.add_argument("--seconds", type=_positive_float, default=20.0)
    p.add_argument("--json", help="also write the report here (JSON)")
    p.set_defaults(func=cmd_check_rig)

    p = sub.add_parser("train", help="evolve a controller (hierarchical by default)")
    p.add_argument("--rig")
    p.add_argument("--modules", help="comma-separated, in order (default posing,standing,reaching)")
    p.add_argument("--out", required=True, help="controller JSON to write")
    p.add_argument("--baseline", action=argparse.BooleanOptionalAction, default=None,
                   help="evolve the last module's task from scratch in one network (default: hierarchical)")
    p.add_argument("--seed", type=_seed_arg, help="default 1")
    p.add_argument("--population", type=_at_least(MIN_POPULATION), help="default 100")
    p.add_argument("--generations", type=_positive_int, help="generations per module (default: posing 30, standing 50, reaching 80)")
    p.add_argument("--workers", type=_at_least(0), default=0,
                   help="simulation threads (0: all cores); with --backend ray: Ray actors (0: one per cluster CPU)")
    p.add_argument("--backend", choices=("local", "ray"), default="local",
                   help="evaluate here (local) or on a Ray cluster (needs blender_hierneat[cluster])")
    p.add_argument("--address", help="with --backend ray: 'auto' or HOST:PORT of a 'ray start' cluster "
                                     "(default: start a private cluster on 127.0.0.1)")
    p.add_argument("--chunk-size", type=_positive_int, help="with --backend ray: genomes per task "
                                                           "(default: population / workers)")
    p.add_argument("--events", help="append job events (JSON lines) here")
    p.add_argument("--resume", metavar="DIR", help="checkpoint folder: written every generation; resumed if present")
    p.add_argument("--settings", help="JSON file of TrainSettings overrides (tasks, NEAT, budgets)")
    p.add_argument("--watch-stdin", action="store_true", help="stop cleanly when stdin closes (parent died)")
    p.add_argument("--stop-file", metavar="PATH",
                   help="once PATH exists, finish at the next generation as at the budget (the controller is "
                        "written as done; a run stopped this way is not reproducible)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("evaluate", help="behaviour figures of a controller, as one JSON object")
    p.add_argument("--controller", required=True)
    p.add_argument("--modules", help="modules switched on (default: all)")
    p.add_argument("--trials", type=_positive_int, default=20)
    p.add_argument("--seed", type=_seed_arg, default=12345)
    p.add_argument("--workers", type=_at_least(0), default=0)
    p.add_argument("--out", help="also write the JSON here")
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("play", help="play a controller and write a Trajectory")
    p.add_argument("--controller", required=True)
    p.add_argument("--modules")
    p.add_argument("--seconds", type=_positive_float, default=10.0)
    p.add_argument("--fps", type=_positive_float, default=30.0)
    p.add_argument("--pushes", action="store_true", help="random pushes at the pelvis")
    p.add_argument("--reach", action="store_true", help="run the reach FSM with random targets")
    p.add_argument("--pd-only", action="store_true", help="every module off: the rest pose held by PD control")
    p.add_argument("--push", action="append", type=_push_arg, metavar="T,FX,FY,FZ,DUR",
                   help="a placed push: at T s, force (FX, FY, FZ) N at the pelvis for DUR s (repeatable)")
    p.add_argument("--target-file", help=f"with --reach: the target per control step ({TARGET_FORMAT} JSON)")
    p.add_argument("--seed", type=_seed_arg, default=0)
    p.add_argument("--out", help="Trajectory JSON")
    p.add_argument("--events", help="append progress and the outcome here (JSON lines)")
    p.add_argument("--watch-stdin", action="store_true", help="stop when stdin closes (parent died)")
    p.set_defaults(func=cmd_play)

    p = sub.add_parser("preview", help="play the best controller of a training checkpoint (live preview)")
    p.add_argument("--rig", required=True)
    p.add_argument("--checkpoint", required=True, metavar="DIR", help="the job's checkpoint folder (ck/)")
    p.add_argument("--seconds", type=_positive_float, default=3.0)
    p.add_argument("--fps", type=_positive_float, default=24.0)
    p.add_argument("--seed", type=_seed_arg, default=0)
    p.add_argument("--out", required=True, help="Trajectory JSON")
    p.add_argument("--events", help="append the outcome here (JSON lines)")
    p.add_argument("--watch-stdin", action="store_true", help="stop when stdin closes (parent died)")
    p.add_argument("--serve", action="store_true",
                   help="stay up: one JSON request a line on stdin ({\"id\", \"seconds\", \"fps\", \"seed\"}), "
                        "each answered by an event with its id; exit when stdin closes")
    p.set_defaults(func=cmd_preview)

    p = sub.add_parser("plot", help="fitness vs generation and wall time from event files (PNG)")
    p.add_argument("events", nargs="+", help="event files (JSON lines) of hierarchical and baseline runs")
    p.add_argument("--out", required=True)
    p.set_defaults(func=cmd_plot)

    p = sub.add_parser("bench", help="evaluation vs raw rollout, and stock neat-python vs ours, same run")
    p.add_argument("--rig")
    p.add_argument("--population", type=_positive_int, default=150)
    p.add_argument("--seconds", type=_positive_float, default=5.0)
    p.add_argument("--repeats", type=_positive_int, default=3)
    p.add_argument("--initial-connection", default="partial_direct 0.05",
                   help='genomes to measure with (neat syntax), e.g. "full_direct"')
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser("demo", help="the main job on a rig: model -> checks (-> train -> evaluate -> plot)")
    p.add_argument("--rig")
    p.add_argument("--out", default="out", help="output folder")
    p.add_argument("--budget", choices=("quick", "full"), default="full",
                   help="full: the default training (each module to its behaviour target, its budget a cap), "
                        "as the shipped controller; quick: a toy budget (population 40, 6 generations a module)")
    p.add_argument("--seed", type=_seed_arg, default=1)
    p.add_argument("--workers", type=_at_least(0), default=0)
    p.add_argument("--trials", type=_positive_int, default=100,
                   help="evaluation episodes per figure (default 100: 20 left a survival near 90 %% within a coin toss)")
    p.add_argument("--no-baseline", action="store_true", help="skip the baseline run")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("bench-train", help="train the default hierarchy for N seeds: time to the behaviour targets")
    p.add_argument("--rig")
    p.add_argument("--seeds", type=_positive_int, default=3, help="how many seeds (default 3)")
    p.add_argument("--first-seed", type=_seed_arg, default=1)
    p.add_argument("--workers", type=int, default=0, help="simulation threads (0: all cores)")
    p.add_argument("--out-dir", help="write each seed's job events and controller here")
    p.add_argument("--settings", help="JSON file of TrainSettings overrides (default: the default hierarchy)")
    p.set_defaults(func=cmd_bench_train)

    p = sub.add_parser("bench-raw", help="MuJoCo's raw throughput on the model")
    p.add_argument("--rig")
    p.add_argument("--seconds", type=_positive_float, default=5.0, help="simulated seconds per rollout")
    p.add_argument("--batch", type=_positive_int, default=150, help="rollouts in the multi-thread measurement")
    p.add_argument("--compare-legacy", action="store_true",
                   help="also the standing rate with the physics before the elliptic cone and sole points")
    p.set_defaults(func=cmd_bench_raw)
    return ap


def main(argv: Optional[list[str]] = None) -> int:
    from .rig.spec import RigError

    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (RigError, ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
