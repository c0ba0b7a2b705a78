"""Regenerate blender_hierneat/rigs/humanoid16.json, the paper's 16-body, 15-joint humanoid.

    python rigs/make_default_rig.py [--out blender_hierneat/rigs/humanoid16.json]

1.75 m, 70 kg, facing -Y (Blender's front view), left = +X, Z up, A-pose
(arms 45 degrees down). Segment lengths and masses follow Winter's
anthropometric table (Biomechanics and Motor Control of Human Movement,
table 4.1) scaled to 1.75 m / 70 kg. Each body has a low-poly mesh kept as
data; its collider is computed from the mesh's bounding box by the same
code that serves Blender rigs (``rig_build.build_rigspec``).
"""

from __future__ import annotations

import argparse
import math
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from blender_hierneat.sim.rig.spec import RIG_FILE_DIGITS, Roles  # noqa: E402
from blender_hierneat.sim.rig.build import BoneInput, DofInput, bone_frame, build_rigspec  # noqa: E402

FORWARD = (0.0, -1.0, 0.0)
UP = (0.0, 0.0, 1.0)


def prism(y0: float, y1: float, rx0: float, rz0: float, rx1: float, rz1: float,
          sides: int = 8, cz: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """A closed tapered elliptic prism along the bone frame's +Y, in the bone frame."""
    angles = [2 * math.pi * (k + 0.5) / sides for k in range(sides)]
    ring0 = [(rx0 * math.cos(a), y0, cz + rz0 * math.sin(a)) for a in angles]
    ring1 = [(rx1 * math.cos(a), y1, cz + rz1 * math.sin(a)) for a in angles]
    verts = ring0 + ring1 + [(0.0, y0, cz), (0.0, y1, cz)]
    c0, c1 = 2 * sides, 2 * sides + 1
    faces = []
    for k in range(sides):
        a, b = k, (k + 1) % sides
        faces += [(a, b, sides + b), (a, sides + b, sides + a), (c0, b, a), (c1, sides + a, sides + b)]
    return np.array(verts), np.array(faces)


def block(x0, x1, y0, y1, z0, z1) -> tuple[np.ndarray, np.ndarray]:
    """A closed box in the bone frame."""
    verts = np.array([(x, y, z) for x in (x0, x1) for y in (y0, y1) for z in (z0, z1)], float)
    faces = np.array([(0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1),
                      (2, 3, 7), (2, 7, 6), (0, 2, 6), (0, 6, 4), (1, 5, 7), (1, 7, 3)])
    return verts, faces


def ball(prefix: str, rx, ry, rz) -> list[DofInput]:
    """Three orthogonal hinges about the bone frame's X, Y (twist) and Z."""
    return [DofInput(f"{prefix}_x", (1, 0, 0), rx), DofInput(f"{prefix}_y", (0, 1, 0), ry),
            DofInput(f"{prefix}_z", (0, 0, 1), rz)]


def bone_adder(bones: list):
    """``add(name, parent, head, tail, up, mesh, dofs, mass, kind)``: appends a BoneInput to
    ``bones``, its frame from head, tail and an up hint, its mesh (bone frame) moved to the world."""

    def add(name, parent, head, tail, up, mesh, dofs, mass, kind):
        rot = bone_frame(head, tail, up)
        head = np.asarray(head, float)
        verts, faces = mesh
        world = head + np.asarray(verts) @ rot.T
        bones.append(BoneInput(name=name, parent=parent, pos=tuple(head), rot=rot,
                               length=float(np.linalg.norm(np.subtract(tail, head))),
                               vertices=world, faces=faces, dofs=dofs, mass=mass, kind=kind))

    return add


def add_legs(add) -> None:
    """Both legs (thigh 0.100, shank 0.0465, foot 0.0145 of body mass, foot:toes 4:1), through
    ``add(name, parent, head, tail, up, mesh, dofs, mass, kind)``; the pelvis must exist."""
    for side, sx in (("l", 1.0), ("r", -1.0)):
        hip = np.array([0.09 * sx, 0.0, 0.93])
        knee = hip + (0, 0, -0.43)
        ankle = knee + (0, 0, -0.42)
        ball_of_foot = np.array([0.09 * sx, -0.12, 0.08])
        toe_joint = np.array([0.09 * sx, -0.12, 0.025])
        toe_tip = np.array([0.09 * sx, -0.19, 0.025])
        abd = (-0.4, 0.9) if sx > 0 else (-0.9, 0.4)
        add(f"thigh_{side}", "pelvis", hip, knee, FORWARD, prism(0.0, 0.43, 0.07, 0.07, 0.05, 0.05),
            ball(f"hip_{side}", (-0.5, 2.0), (-0.7, 0.7), abd), 7.0, "hip")
        add(f"shin_{side}", f"thigh_{side}", knee, ankle, FORWARD, prism(0.0, 0.42, 0.05, 0.05, 0.035, 0.035),
            [DofInput(f"knee_{side}", (1, 0, 0), (-2.4, 0.0))], 3.26, "knee")
        add(f"foot_{side}", f"shin_{side}", ankle, ball_of_foot, UP, block(-0.045, 0.045, -0.08, 0.12, -0.08, 0.03),
            [DofInput(f"ankle_{side}_x", (1, 0, 0), (-0.7, 0.5)), DofInput(f"ankle_{side}_y", (0, 1, 0), (-0.4, 0.4))],
            0.81, "ankle")
        add(f"toes_{side}", f"foot_{side}", toe_joint, toe_tip, UP, block(-0.045, 0.045, 0.0, 0.07, -0.025, 0.012),
            [DofInput(f"toes_{side}", (1, 0, 0), (-0.5, 1.0), stiffness=30.0, damping=1.0)], 0.2, "toes")


def default_bones() -> list[BoneInput]:
    s45 = math.sqrt(0.5)
    bones = []

    add = bone_adder(bones)

    # trunk, head (Winter: pelvis 0.142, abdomen 0.139, thorax 0.216, head+neck 0.081 of body mass)
    add("pelvis", None, (0, 0, 0.93), (0, 0, 1.03), FORWARD,
        block(-0.15, 0.15, -0.06, 0.11, -0.10, 0.09), [], 9.94, "spine")
    add("abdomen", "pelvis", (0, 0, 1.03), (0, 0, 1.20), FORWARD,
        prism(0.0, 0.17, 0.14, 0.09, 0.14, 0.095), ball("abdomen", (-0.5, 0.9), (-0.6, 0.6), (-0.5, 0.5)),
        9.73, "spine")
    add("chest", "abdomen", (0, 0, 1.20), (0, 0, 1.45), FORWARD,
        prism(0.0, 0.25, 0.16, 0.10, 0.17, 0.11), ball("chest", (-0.4, 0.6), (-0.5, 0.5), (-0.4, 0.4)),
        15.12, "spine")
    add("head", "chest", (0, 0, 1.45), (0, 0, 1.75), FORWARD,
        prism(0.02, 0.30, 0.075, 0.085, 0.08, 0.095, cz=-0.01), ball("neck", (-0.6, 0.8), (-1.0, 1.0), (-0.6, 0.6)),
        5.67, "neck")
    # arms, A-pose (upper arm 0.028, forearm + hand 0.022)
    for side, sx in (("l", 1.0), ("r", -1.0)):
        sh = np.array([0.19 * sx, 0.0, 1.42])
        d = np.array([s45 * sx, 0.0, -s45])
        elbow = sh + 0.30 * d
        tip = elbow + 0.44 * d
        add(f"upper_arm_{side}", "chest", sh, elbow, FORWARD, prism(0.0, 0.30, 0.05, 0.05, 0.04, 0.04),
            ball(f"shoulder_{side}", (-1.0, 2.0), (-1.2, 1.2), (-1.4, 1.4)), 1.96, "shoulder")
        add(f"forearm_{side}", f"upper_arm_{side}", elbow, tip, FORWARD,
            prism(0.0, 0.44, 0.04, 0.04, 0.045, 0.025), [DofInput(f"elbow_{side}", (1, 0, 0), (0.0, 2.5))],
            1.54, "elbow")
    add_legs(add)
    return bones


def make_default_rig():
    roles = Roles(pelvis="pelvis", head="head", left_foot="foot_l", right_foot="foot_r",
                  left_toes="toes_l", right_toes="toes_r", right_hand="forearm_r",
                  right_shoulder="upper_arm_r")
    return build_rigspec(
        default_bones(), roles, name="humanoid16", hand_site=(0.0, 0.36, 0.0),
        notes=("The paper's 16-body, 15-joint humanoid: 1.75 m, 70 kg, A-pose, facing -Y. "
               "Regenerate with: python rigs/make_default_rig.py"))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                                             "blender_hierneat", "rigs", "humanoid16.json"))
    args = ap.parse_args(argv)
    spec = make_default_rig()
    spec.save(args.out, digits=RIG_FILE_DIGITS)
    print(f"wrote {args.out}: {len(spec.bodies)} bodies, {len(spec.dofs)} dofs, {spec.total_mass:.2f} kg")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
