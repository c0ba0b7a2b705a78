"""Human segment masses: which body is which segment, and Winter's table scaled to the total.

A rig whose roles and tree make a humanoid (a root pelvis, two legs ending in the feet, a head,
a right arm from the right shoulder to the right hand, and optionally its mirror image) gets
each body's mass from its segment's share of body mass in Winter's table (Biomechanics and
Motor Control of Human Movement, 4th ed., table 4.1 after Dempster), scaled to the total mass:

========== ======= ===================================================================
segment    share   bodies
========== ======= ===================================================================
pelvis     0.142   the root (Winter's pelvis), and what hangs from it outside the legs
spine      0.355   the trunk above the pelvis up to where the arms branch off (Winter's
                   abdomen 0.139 + thorax 0.216), shared by bone length; clavicles and
                   other attachments take a share by collider volume
head_neck  0.081   the bodies above the arms' branch point: neck(s) and head
upper_arm  0.028   from the shoulder to the elbow (the chain's first 56 % by length:
forearm    0.016   Winter's upper arm 0.186 H, forearm 0.146 H); a rig without a hand
hand       0.006   body gives its forearm the forearm and hand share (forearm_hand 0.022)
thigh      0.100   hip to knee: the leg chain split at half its length (thigh 0.245 H,
shank      0.0465  shank 0.246 H); a leg of one body takes both (leg 0.1465)
foot       0.0145  the foot, its toes and everything below
========== ======= ===================================================================

A segment that is one body along its bone (thigh, shank, upper arm, forearm, hand) also gets
Winter's centre of mass along the bone (``WINTER_COM``: thigh and shank 0.433 of the length from
the proximal joint, upper arm 0.436, forearm 0.430, hand 0.506); other bodies keep their
collider's centre.

Within a segment, bodies share by collider volume (fingers in the hand, toes in the foot).
A segment the rig does not have (a one-armed rig) leaves its share to the others
(shares are renormalised). Masses by collider volume stay an option for creatures.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np

from ..util.geometry import forward_kinematics
from .spec import RigError, Roles

WINTER_SHARES = {
    "pelvis": 0.142, "spine": 0.355, "head_neck": 0.081,
    "upper_arm": 0.028, "forearm": 0.016, "hand": 0.006,
    "thigh": 0.100, "shank": 0.0465, "foot": 0.0145,
    # one body for two segments
    "forearm_hand": 0.022, "arm": 0.050, "leg": 0.1465,
}
# Winter's centre of mass along a segment, from its proximal joint (fraction of its length)
WINTER_COM = {"upper_arm": 0.436, "forearm": 0.430, "hand": 0.506, "thigh": 0.433, "shank": 0.433}
MASS_SOURCE = ("segment shares of body mass from Winter, Biomechanics and Motor Control of Human "
               "Movement (4th ed.), table 4.1, scaled to the total mass; within a segment by collider "
               "volume, the spine's chain by bone length")
UPPER_ARM_OF_ARM = 0.186 / (0.186 + 0.146)     # Winter's segment lengths / height
THIGH_OF_LEG = 0.245 / (0.245 + 0.246)
MASS_MODELS = ("human", "volume")


class NotHumanoid(RigError):
    """The roles and tree do not make a humanoid; the message says what is missing."""


@dataclass
class Segmentation:
    """Which segment each body belongs to (``"thigh/left"``: segment of WINTER_SHARES / side;
    pelvis, spine and head_neck have no side). ``spine_chain``: the spine bodies that share the
    spine by length (the rest of the spine segment shares by volume); ``missing``: segments
    the rig does not have (their share goes to the others)."""

    segment: dict[str, str]
    spine_chain: list[str] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)


def _path(parent: dict, top: str, bottom: str) -> Optional[list[str]]:
    """Bodies from ``top`` down to ``bottom`` (both included), or None if top is not above bottom."""
    out, cur = [], bottom
    while cur is not None:
        out.append(cur)
        if cur == top:
            return out[::-1]
        cur = parent.get(cur)
    return None


def _split(chain: Sequence[str], lengths: dict, at: float) -> int:
    """Index in ``chain`` where the second part starts: the joint nearest ``at`` of the length."""
    cum = np.cumsum([lengths[n] for n in chain])
    total = float(cum[-1])
    return 1 + int(np.argmin([abs(c - at * total) for c in cum[:-1]]))


def human_segments(names: Sequence[str], parents: Sequence[Optional[str]], positions: Sequence,
                   lengths: Sequence[float], roles: Roles) -> Segmentation:
    """Assign every body to a segment of WINTER_SHARES (bodies parent-first; ``positions`` the
    world joint positions at rest). Raises NotHumanoid naming what is missing."""
    parent = dict(zip(names, parents))
    pos = {n: np.asarray(p, float) for n, p in zip(names, positions)}
    length = dict(zip(names, (float(x) for x in lengths)))
    r = roles
    seg: dict[str, str] = {r.pelvis: "pelvis"}
    legs = {}
    for side, foot in (("left", r.left_foot), ("right", r.right_foot)):
        p = _path(parent, r.pelvis, foot)
        if p is None or len(p) < 3:
            raise NotHumanoid(f"no {side} leg: the {side} foot {foot!r} needs a thigh and shank below the pelvis")
        legs[side] = p
    common = 0
    while common < min(map(len, legs.values())) and legs["left"][common] == legs["right"][common]:
        common += 1
    for n in legs["left"][1:common]:
        seg[n] = "pelvis"
    for side, p in legs.items():
        chain = p[common:-1]
        if not chain:
            raise NotHumanoid(f"the {side} foot {p[-1]!r} hangs directly from {p[common - 1]!r}: no thigh or shank")
        if len(chain) == 1:
            seg[chain[0]] = f"leg/{side}"
        else:
            k = _split(chain, length, THIGH_OF_LEG)
            seg.update({n: f"thigh/{side}" for n in chain[:k]})
            seg.update({n: f"shank/{side}" for n in chain[k:]})
        seg[p[-1]] = f"foot/{side}"
    head = _path(parent, r.pelvis, r.head)
    arm = _path(parent, r.pelvis, r.right_hand)
    if head is None or len(head) < 2 or r.head in seg:
        raise NotHumanoid(f"the head {r.head!r} is not above the pelvis outside the legs")
    if arm is None or r.right_shoulder not in arm or r.right_hand in seg:
        raise NotHumanoid(f"no right arm from the shoulder {r.right_shoulder!r} to the hand {r.right_hand!r}")
    branch = 0
    while branch < min(len(head), len(arm)) and head[branch] == arm[branch]:
        branch += 1
    chain = head[1:branch]
    for n in chain:
        seg[n] = "spine"
    for n in head[branch:]:
        seg[n] = "head_neck"
    shoulder_at = arm.index(r.right_shoulder)
    for n in arm[branch:shoulder_at]:
        seg[n] = "spine"      # a clavicle: part of the trunk (Winter has no shoulder girdle segment)
    arms = {"right": arm[shoulder_at:]}
    missing = []
    left = _mirror_arm(names, parent, pos, roles, arm[shoulder_at:], seg)
    if left is None:
        missing += ["left arm"]
    else:
        arms["left"] = left
    for side, a in arms.items():
        _arm_segments(a, side, length, seg)
    for n, p in zip(names, parents):          # everything else: its parent's segment
        if n not in seg:
            seg[n] = seg[p] if p is not None else "pelvis"
    return Segmentation(segment=seg, spine_chain=chain, missing=missing)


def _arm_segments(chain: list[str], side: str, length: dict, seg: dict) -> None:
    if len(chain) >= 3:
        seg[chain[-1]] = f"hand/{side}"
        limb = chain[:-1]
        k = _split(limb, length, UPPER_ARM_OF_ARM)
        seg.update({n: f"upper_arm/{side}" for n in limb[:k]})
        seg.update({n: f"forearm/{side}" for n in limb[k:]})
    elif len(chain) == 2:
        seg[chain[0]], seg[chain[1]] = f"upper_arm/{side}", f"forearm_hand/{side}"
    else:
        seg[chain[0]] = f"arm/{side}"


def _mirror_arm(names, parent, pos, roles: Roles, right_arm: list[str], seg: dict) -> Optional[list[str]]:
    """The left arm: the chain whose joints mirror the right arm's across the sagittal plane
    (through the pelvis, normal from the left foot to the right foot), or None."""
    lateral = pos[roles.right_foot] - pos[roles.left_foot]
    lateral[2] = 0.0
    if np.linalg.norm(lateral) < 1e-6:
        return None
    lateral /= np.linalg.norm(lateral)
    centre = pos[roles.pelvis]

    def mirror(p):
        return p - 2.0 * float(np.dot(p - centre, lateral)) * lateral

    reach = float(np.linalg.norm(pos[right_arm[-1]] - pos[right_arm[0]]))
    tol = 0.1 * reach + 0.02
    free = [n for n in names if n not in seg and n not in right_arm]
    found = []
    for n in right_arm:
        target = mirror(pos[n])
        best = min(free, key=lambda m: float(np.linalg.norm(pos[m] - target)), default=None)
        if best is None or float(np.linalg.norm(pos[best] - target)) > tol:
            return None
        found.append(best)
    if _path(parent, found[0], found[-1]) != found:
        return None
    return found


def segment_kind(segment: str) -> str:
    """``"thigh/left"`` -> ``"thigh"``."""
    return segment.split("/", 1)[0]


def human_masses(seg: Segmentation, volumes: dict, lengths: dict, total: float) -> dict[str, float]:
    """Every body's mass (kg) from its segment's share of ``total`` (see the module doc)."""
    present = sorted(set(seg.segment.values()))
    share_sum = sum(WINTER_SHARES[segment_kind(s)] for s in present)
    masses: dict[str, float] = {}
    for s in present:
        members = [n for n, t in seg.segment.items() if t == s]
        m_seg = total * WINTER_SHARES[segment_kind(s)] / share_sum
        vol = np.array([max(volumes[n], 1e-12) for n in members])
        for n, v in zip(members, vol):
            masses[n] = float(m_seg * v / vol.sum())
        if s == "spine" and seg.spine_chain:
            chain_mass = sum(masses[n] for n in seg.spine_chain)
            chain_len = sum(lengths[n] for n in seg.spine_chain)
            for n in seg.spine_chain:
                masses[n] = float(chain_mass * lengths[n] / chain_len)
    return masses


def segment_com_fraction(seg: Segmentation, body: str) -> Optional[float]:
    """Winter's centre-of-mass position along ``body``'s bone (fraction of its length from the
    joint) when the body is its segment's only member and the segment has one; else None."""
    segment = seg.segment[body]
    kind = segment_kind(segment)
    if kind not in WINTER_COM or sum(1 for s in seg.segment.values() if s == segment) != 1:
        return None
    return WINTER_COM[kind]


def spec_segments(spec) -> Segmentation:
    """human_segments for a RigSpec (joint positions from its rest frames)."""
    xpos, _ = forward_kinematics(spec.bodies)
    return human_segments([b.name for b in spec.bodies], [b.parent for b in spec.bodies], list(xpos),
                          [b.length for b in spec.bodies], spec.roles)
