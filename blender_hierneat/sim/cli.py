"""Command line: ``python -m blender_hierneat.sim <command> [options]``.

Commands: ``mjcf`` (rig -> MuJoCo XML), ``simulate`` (the rest-pose humanoid
held by PD alone), ``bench-raw`` (MuJoCo throughput on the model).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from typing import Optional

DEFAULT_RIG = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))),
                           "rigs", "humanoid16.json")


def _default_rig() -> str:
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    packaged = os.path.join(here, "rigs", "humanoid16.json")  # inside a built extension
    return packaged if os.path.exists(packaged) else DEFAULT_RIG


def _load_rig(path: Optional[str]):
    from .rig import RigSpec

    return RigSpec.load(path or _default_rig())


def cmd_mjcf(args) -> int:
    from .mjcf import SimSettings, build_mjcf
    from .rig import atomic_write_text

    spec = _load_rig(args.rig)
    xml = build_mjcf(spec, SimSettings(), with_meshes=not args.no_meshes)
    import mujoco

    mujoco.MjModel.from_xml_string(xml)  # never write a model that does not compile
    atomic_write_text(args.out, xml)
    print(f"wrote {args.out}: {len(spec.bodies)} bodies, {len(spec.dofs)} actuated DoFs")
    return 0


def cmd_simulate(args) -> int:
    from .mjcf import compile_model
    from .standing_check import rest_pose_stand

    spec = _load_rig(args.rig)
    cm = compile_model(spec)
    result = rest_pose_stand(cm, seconds=args.seconds)
    print(json.dumps(result))
    return 0


def cmd_bench_raw(args) -> int:
    from .bench_raw import run

    spec = _load_rig(args.rig)
    print(json.dumps(run(spec, seconds=args.seconds, nbatch=args.batch)))
    return 0


def cmd_demo(args) -> int:
    """The main job on a rig: model, rest-pose check, and (as later stages land) train, evaluate, plot."""
    from .mjcf import SimSettings, build_mjcf
    from .rig import atomic_write_text
    from .mjcf import compile_model
    from .standing_check import rest_pose_stand

    os.makedirs(args.out, exist_ok=True)
    spec = _load_rig(args.rig)
    xml_path = os.path.join(args.out, f"{spec.name}.xml")
    atomic_write_text(xml_path, build_mjcf(spec, SimSettings()))
    print(f"[1] model: {xml_path} ({len(spec.bodies)} bodies, {len(spec.dofs)} DoFs, {spec.total_mass:.1f} kg)")
    cm = compile_model(spec)
    stand = rest_pose_stand(cm, seconds=20.0)
    atomic_write_text(os.path.join(args.out, "rest_pose_stand.json"), json.dumps(stand, indent=1) + "\n")
    print(f"[2] rest pose held by PD alone: upright {stand['upright_s']} s of {stand['simulated_s']} s, "
          f"COM drift {stand['max_com_drift_m']} m, warnings {stand['warnings'] or 'none'}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m blender_hierneat.sim",
                                 description="blender_hierneat simulation, evolution and playback")
    sub = ap.add_subparsers(dest="command", required=True)

    p = sub.add_parser("mjcf", help="write the MuJoCo model (MJCF XML) of a rig")
    p.add_argument("--rig", help="RigSpec JSON (default: the 16-body humanoid)")
    p.add_argument("--out", required=True, help="output .xml")
    p.add_argument("--no-meshes", action="store_true", help="leave out the visual meshes")
    p.set_defaults(func=cmd_mjcf)

    p = sub.add_parser("simulate", help="simulate the rest pose held by PD alone; print what happened")
    p.add_argument("--rig")
    p.add_argument("--seconds", type=float, default=20.0)
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("demo", help="the main job on a rig: model -> checks (-> train -> evaluate -> plot)")
    p.add_argument("--rig")
    p.add_argument("--out", default="out", help="output folder")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("bench-raw", help="MuJoCo's raw throughput on the model")
    p.add_argument("--rig")
    p.add_argument("--seconds", type=float, default=5.0, help="simulated seconds per rollout")
    p.add_argument("--batch", type=int, default=150, help="rollouts in the multi-thread measurement")
    p.set_defaults(func=cmd_bench_raw)
    return ap


def main(argv: Optional[list[str]] = None) -> int:
    from .rig import RigError

    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (RigError, ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
