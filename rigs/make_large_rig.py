"""Regenerate blender_hierneat/rigs/humanoid_large.json: a 34-body humanoid for scaling studies.

    python rigs/make_large_rig.py [--out blender_hierneat/rigs/humanoid_large.json]

The default humanoid (rigs/make_default_rig.py) refined where production rigs
have more bones: a spine of four segments (lumbar, lower and upper thorax,
neck) instead of abdomen and chest, clavicles, hands on a wrist, and per hand
a two-segment thumb and two two-segment fingers (index, and the other three
fingers as one). 34 bodies, 33 joints, 59 actuated DoFs; 1.75 m, 70 kg,
A-pose, facing -Y, the same legs and feet as the default. Masses follow
Winter's table (hand 0.6 % of body mass, split between palm and fingers).
Fingers and wrists have explicit, low gains and armature so that these light
bodies stay stable at dt = 0.005 under random targets (a test steps every rig
in blender_hierneat/rigs/ for 2 s under random targets and requires zero MuJoCo warnings).
"""

from __future__ import annotations

import argparse
import math
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, ".."))
sys.path.insert(0, HERE)

from make_default_rig import FORWARD, add_legs, ball, block, bone_adder, prism  # noqa: E402

from blender_hierneat.sim.rig.spec import RIG_FILE_DIGITS, Roles  # noqa: E402
from blender_hierneat.sim.rig.build import BoneInput, DofInput, build_rigspec  # noqa: E402


def large_bones() -> list[BoneInput]:
    s45 = math.sqrt(0.5)
    bones = []

    add = bone_adder(bones)

    # trunk: pelvis, four spine segments, head. Winter: trunk 0.497 of body mass (pelvis 0.142,
    # abdomen 0.139, thorax 0.216), head and neck 0.081.
    add("pelvis", None, (0, 0, 0.93), (0, 0, 1.03), FORWARD,
        block(-0.15, 0.15, -0.06, 0.11, -0.10, 0.09), [], 9.94, "spine")
    add("lumbar", "pelvis", (0, 0, 1.03), (0, 0, 1.20), FORWARD,
        prism(0.0, 0.17, 0.14, 0.09, 0.14, 0.095), ball("lumbar", (-0.4, 0.6), (-0.4, 0.4), (-0.35, 0.35)),
        9.73, "spine")
    add("thorax_lower", "lumbar", (0, 0, 1.20), (0, 0, 1.32), FORWARD,
        prism(0.0, 0.12, 0.155, 0.10, 0.16, 0.105), ball("thorax_lower", (-0.25, 0.35), (-0.3, 0.3), (-0.25, 0.25)),
        7.0, "spine")
    add("thorax_upper", "thorax_lower", (0, 0, 1.32), (0, 0, 1.45), FORWARD,
        prism(0.0, 0.13, 0.16, 0.105, 0.17, 0.11), ball("thorax_upper", (-0.2, 0.3), (-0.25, 0.25), (-0.2, 0.2)),
        6.84, "spine")
    add("neck", "thorax_upper", (0, 0, 1.45), (0, 0, 1.55), FORWARD,
        prism(0.0, 0.10, 0.05, 0.05, 0.045, 0.045), ball("neck", (-0.4, 0.5), (-0.6, 0.6), (-0.4, 0.4)),
        1.0, "neck")
    add("head", "neck", (0, 0, 1.55), (0, 0, 1.75), FORWARD,
        prism(0.0, 0.20, 0.075, 0.085, 0.08, 0.095, cz=-0.01), ball("head", (-0.4, 0.5), (-0.6, 0.6), (-0.3, 0.3)),
        4.67, "neck")
    # arms: clavicle, upper arm, forearm, hand, fingers (upper arm 0.028, forearm 0.016, hand 0.006)
    for side, sx in (("l", 1.0), ("r", -1.0)):
        root = np.array([0.03 * sx, 0.0, 1.42])
        sh = np.array([0.19 * sx, 0.0, 1.42])
        d = np.array([s45 * sx, 0.0, -s45])
        elbow = sh + 0.30 * d
        wrist = elbow + 0.26 * d
        knuckle = wrist + 0.09 * d
        add(f"clavicle_{side}", "thorax_upper", root, sh, FORWARD, prism(0.0, 0.16, 0.03, 0.03, 0.03, 0.03),
            [DofInput(f"clavicle_{side}_y", (0, 1, 0), (-0.2, 0.2)), DofInput(f"clavicle_{side}_z", (0, 0, 1), (-0.2, 0.3))],
            0.6, "shoulder")
        add(f"upper_arm_{side}", f"clavicle_{side}", sh, elbow, FORWARD, prism(0.0, 0.30, 0.05, 0.05, 0.04, 0.04),
            ball(f"shoulder_{side}", (-1.0, 2.0), (-1.2, 1.2), (-1.4, 1.4)), 1.96, "shoulder")
        add(f"forearm_{side}", f"upper_arm_{side}", elbow, wrist, FORWARD,
            prism(0.0, 0.26, 0.04, 0.04, 0.035, 0.028), [DofInput(f"elbow_{side}", (1, 0, 0), (0.0, 2.5))],
            1.12, "elbow")
        add(f"hand_{side}", f"forearm_{side}", wrist, knuckle, FORWARD,
            block(-0.04, 0.04, 0.0, 0.09, -0.015, 0.015),
            [DofInput(f"wrist_{side}_x", (1, 0, 0), (-0.8, 0.8), kp=30.0, armature=0.05),
             DofInput(f"wrist_{side}_z", (0, 0, 1), (-0.4, 0.4), kp=30.0, armature=0.05)],
            0.26, "generic")
        # fingers: palm facing forward (anatomical position in A-pose), thumb and index on the
        # lateral side (away from the body); (name, offset towards lateral, first segment length)
        lateral = np.array([s45 * sx, 0.0, s45])
        for finger, off, seg in (("index", 0.025, 0.04), ("fingers", -0.015, 0.045)):
            w = 0.012 if finger == "index" else 0.022
            base = knuckle + off * lateral
            mid = base + seg * d
            tip = mid + 0.8 * seg * d
            add(f"{finger}1_{side}", f"hand_{side}", base, mid, FORWARD, prism(0.0, seg, w, 0.009, 0.9 * w, 0.008),
                [DofInput(f"{finger}1_{side}", (1, 0, 0), (0.0, 1.4), kp=4.0, armature=0.01)],
                0.03 if finger == "index" else 0.06, "generic")
            add(f"{finger}2_{side}", f"{finger}1_{side}", mid, tip, FORWARD,
                prism(0.0, 0.8 * seg, 0.9 * w, 0.008, 0.8 * w, 0.007),
                [DofInput(f"{finger}2_{side}", (1, 0, 0), (0.0, 1.4), kp=2.0, armature=0.01)],
                0.02 if finger == "index" else 0.04, "generic")
        out = d + 0.8 * lateral + np.array([0.0, -0.4, 0.0])
        out /= np.linalg.norm(out)
        tbase = wrist + 0.02 * d + 0.045 * lateral + np.array([0.0, -0.01, 0.0])
        tmid = tbase + 0.035 * out
        ttip = tmid + 0.03 * out
        add(f"thumb1_{side}", f"hand_{side}", tbase, tmid, FORWARD, prism(0.0, 0.035, 0.011, 0.011, 0.01, 0.01),
            [DofInput(f"thumb1_{side}_x", (1, 0, 0), (-0.3, 0.8), kp=4.0, armature=0.01),
             DofInput(f"thumb1_{side}_z", (0, 0, 1), (-0.5, 0.5), kp=4.0, armature=0.01)],
            0.03, "generic")
        add(f"thumb2_{side}", f"thumb1_{side}", tmid, ttip, FORWARD, prism(0.0, 0.03, 0.01, 0.01, 0.009, 0.009),
            [DofInput(f"thumb2_{side}", (1, 0, 0), (0.0, 1.2), kp=2.0, armature=0.01)], 0.02, "generic")
    add_legs(add)  # as in the default humanoid
    return bones


def make_large_rig():
    roles = Roles(pelvis="pelvis", head="head", left_foot="foot_l", right_foot="foot_r",
                  left_toes="toes_l", right_toes="toes_r", right_hand="hand_r",
                  right_shoulder="upper_arm_r")
    return build_rigspec(
        large_bones(), roles, name="humanoid_large", hand_site=(0.0, 0.06, 0.0),
        notes=("A 34-body humanoid for scaling studies: four-segment spine, clavicles, wrists, "
               "two-segment thumbs and fingers. Regenerate with: python rigs/make_large_rig.py"))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(HERE, "..", "blender_hierneat", "rigs", "humanoid_large.json"))
    args = ap.parse_args(argv)
    spec = make_large_rig()
    spec.save(args.out, digits=RIG_FILE_DIGITS)
    print(f"wrote {args.out}: {len(spec.bodies)} bodies, {len(spec.dofs)} dofs, {spec.total_mass:.2f} kg")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
