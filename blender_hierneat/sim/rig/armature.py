"""Any armature -> RigSpec, from plain data (no bpy).

``ops/rig_extract.py`` reads a Blender armature and its meshes into an
:class:`ArmatureData` (bones and vertices in WORLD space, metres); this module
decides what becomes a body and builds the RigSpec through the one shared path,
:func:`.build.build_rigspec`. Splitting it this way keeps every decision
testable without Blender.

Rules (documented for users in the panel's tooltips):

- Candidate bones: deform bones only (``deform_only``, the default), and
  not: end leaves (``_End``, ``nub``), helper bones with no role of their own
  (``DEF-pelvis.L``, breasts, heel markers, face, IK targets, corrective bones:
  ``bone_names``), fingers (``merge_fingers``, the default), and, unless
  ``keep_twist_bones``, twist/roll bones under a bone of the same part and
  segment bones (``DEF-thigh.L.001`` under ``DEF-thigh.L``).
- The deform hierarchy: a candidate's parent is its nearest candidate
  ancestor, where an ``ORG-x``/``MCH-x`` parent stands for its ``DEF-x`` twin
  (Rigify parents ``DEF-thigh.L`` to ``ORG-spine``, meaning ``DEF-spine``).
- A candidate bone becomes a body if it owns vertices: the vertices of meshes
  parented to it (parent type BONE), and the vertices of skinned meshes whose
  largest weight is in its vertex group. A candidate that has a vertex group
  (or a bone-parented mesh) but no vertex in it, or whose vertices all sit at
  one point (zero-size bounding box), still becomes a body, with the fallback
  collider (a capsule along the bone, radius ``fallback_radius`` x length; a
  warning says so) when weighted bones hang below it or it is a head, hand,
  foot or toe; an unweighted leaf of any other part is merged.
- Every other bone merges into its nearest ancestor that is a body: its
  vertices go there, a merged segment or twist bone lengthens it, and
  ``RigSpec.merged_bones`` lists the merge and why. The bodies must form one
  tree (one root, the pelvis); trees under one bone without geometry
  (Character Creator's hip over pelvis and waist) are joined at the pelvis.
- Refused with a message naming the bone: one bone, a vertex that is not a
  finite number, a zero-length body bone, more than ``MAX_BODIES`` bodies,
  roles that cannot be guessed, and (when the roles are guessed) a character
  that is not an upright biped (more than two feet, head not above the pelvis,
  feet not below it, a hand at floor level).
- Joint DoFs, in the bone frame: 1 hinge about X for forearms, shins and toes,
  3 orthogonal hinges (X, Y, Z) otherwise; an axis with IK lock
  (``lock_ik_x``) has no DoF. Ranges: the bone's IK limits where set
  (``use_ik_limit_x``, ``ik_min_x``, ``ik_max_x``), else the defaults of
  :data:`DEFAULT_RANGES` (knees and elbows one-sided when the flexion direction
  is clear from the bone's roll and the character's facing; else symmetric).
- A body's visual mesh with more than ``max_mesh_vertices`` vertices is left
  out of the RigSpec (warning); its collider still uses every vertex.
- Body names are the bone names sanitised (namespaces like ``mixamorig:``
  dropped, other characters replaced by ``_``); names that collide after that
  are made unique with ``_2``, ``_3``... and a warning. ``Body.bone`` keeps the
  original bone name, so a Trajectory drives the right pose bones.
- ``BoneMeta`` (stored by ``hierneat.add_humanoid`` on each pose bone) and
  ``RigMeta`` (on the armature object) restore what Blender cannot hold
  (DoF names and gains, masses, body names, hand site), so a rig made from a
  RigSpec exports back to the same RigSpec; when the armature object is scaled
  (``ArmatureData.world_scale``), the stored masses and gains no longer fit and
  are recomputed (warning).
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np

from ..util.jsonio import check_format, strict_json_loads
from .bone_names import BoneClass, classify_bone, is_twist_bone, segment_base, unique_names
from .spec import ROLE_NAMES, MergedBone, RigError, RigSpec, Roles
from .build import BoneInput, DofInput, build_rigspec

META_FORMAT = "hierneat-bone-meta/1"
RIG_META_FORMAT = "hierneat-rig-meta/1"
ONE_HINGE_PARTS = ("forearm", "shin", "toes")
AXES = ("x", "y", "z")
_AXIS_VECTORS = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}

# Default joint ranges (radians) per body part and bone-frame axis.
DEFAULT_RANGES: dict[str, dict[str, tuple[float, float]]] = {
    "pelvis": {a: (-0.5, 0.5) for a in AXES},
    "spine": {"x": (-0.5, 0.6), "y": (-0.5, 0.5), "z": (-0.4, 0.4)},
    "neck": {"x": (-0.6, 0.8), "y": (-1.0, 1.0), "z": (-0.6, 0.6)},
    "head": {"x": (-0.6, 0.8), "y": (-1.0, 1.0), "z": (-0.6, 0.6)},
    "shoulder": {a: (-0.3, 0.3) for a in AXES},
    "upper_arm": {"x": (-1.5, 2.0), "y": (-1.2, 1.2), "z": (-1.4, 1.4)},
    "forearm": {"x": (-2.5, 2.5)},
    "hand": {"x": (-1.0, 1.0), "y": (-0.5, 0.5), "z": (-0.5, 0.5)},
    "finger": {a: (-0.8, 0.8) for a in AXES},
    "thigh": {"x": (-1.2, 1.2), "y": (-0.7, 0.7), "z": (-0.6, 0.6)},
    "shin": {"x": (-2.4, 2.4)},
    "foot": {"x": (-0.7, 0.5), "y": (-0.4, 0.4), "z": (-0.3, 0.3)},
    "toes": {"x": (-0.5, 1.0)},
    "end": {a: (-0.5, 0.5) for a in AXES},
    "other": {a: (-0.5, 0.5) for a in AXES},
}
FLEXION_RANGE = {"forearm": 2.5, "shin": 2.4}
TOES_SPRING = (30.0, 1.0)  # passive stiffness (Nm/rad) and damping (Nm*s/rad), as the default rig


# ------------------------------------------------------------------ inputs
@dataclass
class DofMeta:
    """A DoF as the RigSpec had it (see rig.Dof); restored on export."""

    name: str
    axis: tuple[float, float, float]
    range: tuple[float, float]
    kp: float
    stiffness: float = 0.0
    damping: float = 0.0
    armature: float = 0.01


@dataclass
class BoneMeta:
    """What a bone made by add_humanoid remembers of its body (JSON on the pose bone)."""

    body: str
    mass: float
    kind: str
    dofs: list[DofMeta]

    def to_json(self) -> str:
        return json.dumps({"format": META_FORMAT, "body": self.body, "mass": self.mass, "kind": self.kind,
                           "dofs": [vars(d) for d in self.dofs]}, allow_nan=False)

    @classmethod
    def from_json(cls, text: str) -> "BoneMeta":
        """Parse; raises RigError naming the problem."""
        try:
            d = check_format(strict_json_loads(text, "metadata", ValueError), META_FORMAT, "metadata", ValueError)
            dofs = [DofMeta(name=str(x["name"]), axis=tuple(float(a) for a in x["axis"]),
                            range=(float(x["range"][0]), float(x["range"][1])), kp=float(x["kp"]),
                            stiffness=float(x.get("stiffness", 0.0)), damping=float(x.get("damping", 0.0)),
                            armature=float(x.get("armature", 0.01))) for x in d["dofs"]]
            meta = cls(body=str(d["body"]), mass=float(d["mass"]), kind=str(d["kind"]), dofs=dofs)
        except (ValueError, KeyError, TypeError, IndexError) as exc:
            raise RigError(f"bone metadata is unreadable ({exc})") from None
        if not (math.isfinite(meta.mass) and meta.mass > 0):
            raise RigError(f"bone metadata mass must be positive, got {meta.mass!r}")
        return meta


@dataclass
class RigMeta:
    """What an armature made by add_humanoid remembers of its RigSpec (JSON on the object)."""

    name: str
    hand_site: tuple[float, float, float]
    notes: str = ""

    def to_json(self) -> str:
        return json.dumps({"format": RIG_META_FORMAT, "name": self.name, "hand_site": list(self.hand_site),
                           "notes": self.notes}, allow_nan=False)

    @classmethod
    def from_json(cls, text: str) -> "RigMeta":
        try:
            d = check_format(strict_json_loads(text, "metadata", ValueError), RIG_META_FORMAT, "metadata", ValueError)
            return cls(name=str(d["name"]), hand_site=tuple(float(x) for x in d["hand_site"]),
                       notes=str(d.get("notes", "")))
        except (ValueError, KeyError, TypeError) as exc:
            raise RigError(f"rig metadata is unreadable ({exc})") from None


@dataclass
class RawBone:
    """A bone in world space. ``rot`` columns: bone X, Y (head->tail), Z; orthonormal."""

    name: str
    parent: Optional[str]
    head: np.ndarray
    rot: np.ndarray
    length: float
    deform: bool = True
    ik_limits: dict[str, tuple[float, float]] = field(default_factory=dict)  # axis -> (min, max)
    ik_locked: tuple[str, ...] = ()
    meta: Optional[BoneMeta] = None


@dataclass
class MeshPart:
    """One evaluated mesh object: world vertices, triangles, and which bone owns each vertex.

    ``owner[i]`` indexes ``ArmatureData.bones`` (-1: no bone). ``groups`` lists
    the bones this mesh declares geometry for (the vertex groups of a skinned
    mesh that name candidate bones, or the parent bone of a bone-parented mesh),
    even when no vertex ends up in them.
    """

    name: str
    vertices: np.ndarray            # (N, 3) world, metres
    triangles: np.ndarray           # (M, 3) into vertices
    owner: np.ndarray               # (N,) int
    groups: tuple[str, ...] = ()


@dataclass
class ArmatureData:
    name: str
    bones: list[RawBone]            # parent-first
    meshes: list[MeshPart]
    meta: Optional[RigMeta] = None
    world_scale: float = 1.0        # the armature object's (uniform) world scale


@dataclass
class ImportOptions:
    deform_only: bool = True
    merge_fingers: bool = True
    visual_meshes: bool = True
    total_mass: float = 70.0
    keep_twist_bones: bool = False  # twist/roll and segment (.001) bones become bodies of their own
    roles: dict[str, str] = field(default_factory=dict)   # role -> bone name; missing/empty: guessed
    fallback_radius: float = 0.25
    max_mesh_vertices: int = 5000   # a body's visual mesh above this is left out (its collider stays)
    masses: str = "human"           # "human": Winter's segment table for a humanoid; "volume": by collider volume
    gains: str = "load"             # "load": kp scaled to the load each joint carries; "table": by joint kind


# ------------------------------------------------------------------ roles
def guess_roles(bones: Sequence[tuple[str, Optional[str]]],
                heights: Optional[dict[str, float]] = None) -> dict[str, Optional[str]]:
    """Guess the role bones from ``(name, parent)`` pairs (parent-first).

    ``pelvis`` is the root; ``head``, feet, toes, right hand and right shoulder
    (the right upper arm, whose head is the shoulder joint) come from the names.
    Fallbacks: head = the highest bone without a side (``heights`` world Z of
    the bone heads), toes = a child of the foot, right hand = the right
    forearm. A role that cannot be found is None.
    """
    names = [n for n, _ in bones]
    parent = dict(bones)
    cls = {n: classify_bone(n) for n in names}
    roots = [n for n, p in bones if p is None or p not in parent]
    roles: dict[str, Optional[str]] = {r: None for r in ROLE_NAMES}
    roles["pelvis"] = roots[0] if len(roots) == 1 else None

    def first(part: str, side: Optional[str]) -> Optional[str]:
        for n in names:
            if cls[n].part == part and cls[n].side == side:
                return n
        return None

    roles["head"] = first("head", None)
    if roles["head"] is None and heights:
        centre = [n for n in names if cls[n].side is None and n != roles["pelvis"]
                  and cls[n].part in ("spine", "neck", "head", "other")]
        if centre:
            roles["head"] = max(centre, key=lambda n: heights.get(n, -math.inf))
    for side, word in (("L", "left"), ("R", "right")):
        foot = first("foot", side)
        roles[f"{word}_foot"] = foot
        toes = first("toes", side)
        if toes is None and foot is not None:
            children = [n for n in names if parent.get(n) == foot]
            toes = children[0] if children else None
        roles[f"{word}_toes"] = toes
    roles["right_hand"] = first("hand", "R") or first("forearm", "R")
    roles["right_shoulder"] = first("upper_arm", "R") or first("shoulder", "R")
    return roles


# ------------------------------------------------------------------ DoFs
def _facing(bones: Sequence[RawBone], classes: dict[str, BoneClass]) -> Optional[np.ndarray]:
    """The character's forward direction (horizontal, unit) from its feet, or None."""
    heading = np.zeros(3)
    for b in bones:
        if classes[b.name].part in ("foot", "toes"):
            heading += b.rot[:, 1]
    heading[2] = 0.0
    n = float(np.linalg.norm(heading))
    return heading / n if n > 1e-6 else None


def default_dofs(bone: RawBone, part: str, body: str, forward: Optional[np.ndarray]) -> list[DofInput]:
    """Hinges for a non-root body: IK limits where set, defaults otherwise (see module doc)."""
    axes = ["x"] if part in ONE_HINGE_PARTS else list(AXES)
    out = []
    for a in axes:
        if a in bone.ik_locked:
            continue
        rng = DEFAULT_RANGES.get(part, DEFAULT_RANGES["other"]).get(a, (-0.5, 0.5))
        if part in FLEXION_RANGE and a == "x" and forward is not None:
            # A positive rotation about bone X moves the tail along bone +Z. Knees flex
            # backwards, elbows forwards; decide the sign only when the roll makes it clear.
            along = float(np.dot(bone.rot[:, 2], forward))
            flex = FLEXION_RANGE[part]
            if abs(along) > 0.5:
                positive = along > 0 if part == "forearm" else along < 0
                rng = (0.0, flex) if positive else (-flex, 0.0)
        if a in bone.ik_limits:
            lo, hi = bone.ik_limits[a]
            if hi > lo:
                rng = (float(lo), float(hi))
        stiffness, damping = TOES_SPRING if part == "toes" else (0.0, 0.0)
        out.append(DofInput(name=f"{body}_{a}", axis=_AXIS_VECTORS[a], range=rng,
                            stiffness=stiffness, damping=damping))
    return out


def _dofs_from_meta(bone: RawBone, keep_gains: bool = True) -> list[DofInput]:
    out = []
    for d in bone.meta.dofs:
        rng = d.range
        for a, vec in _AXIS_VECTORS.items():
            if np.allclose(d.axis, vec, atol=1e-6) and a in bone.ik_limits:
                lo, hi = bone.ik_limits[a]
                # Blender keeps IK limits as float32: only an edit beyond that precision counts.
                if hi > lo and max(abs(lo - rng[0]), abs(hi - rng[1])) > 1e-6:
                    rng = (float(lo), float(hi))
        if any(np.allclose(d.axis, _AXIS_VECTORS[a], atol=1e-6) for a in bone.ik_locked):
            continue
        out.append(DofInput(name=d.name, axis=d.axis, range=rng, kp=d.kp if keep_gains else None,
                            stiffness=d.stiffness,
                            damping=d.damping, armature=d.armature))
    return out


# ------------------------------------------------------------------ which bones are bodies
MAX_BODIES = 100                # more bodies than this is not a character HierNEAT can train
ROLE_PARTS = ("head", "hand", "foot", "toes")   # an unweighted leaf of these parts stays a body
_RIG_PREFIX_RE = re.compile(r"^(DEF|ORG|MCH)([-_.])")
REASON_NON_DEFORM = "non-deform bone"
REASON_END = "end leaf (a marker at the tip of a chain)"
REASON_HELPER = "helper bone with no role of its own"
REASON_FINGER = "finger (Merge Fingers)"
REASON_TWIST = "twist/roll bone, part of its main segment"
REASON_UNWEIGHTED_LEAF = "leaf bone with no weighted vertices"
REASON_NO_GEOMETRY = "no weighted vertices"


def deform_parents(bones: Sequence[RawBone], is_candidate) -> dict[str, Optional[str]]:
    """The parent of every bone in the deform hierarchy: its nearest candidate ancestor.

    Walks up through non-candidate parents; an ``ORG-x`` or ``MCH-x`` parent stands for its
    ``DEF-x`` twin when that is a candidate (Rigify parents ``DEF-thigh.L`` to ``ORG-spine``,
    i.e. to ``DEF-spine``), else the walk goes on to the nearest candidate ancestor. A twin that
    would close a cycle is dropped for the nearest candidate ancestor.
    """
    by_name = {b.name: b for b in bones}

    def nearest(b: RawBone, by_twin: bool) -> Optional[str]:
        p = b.parent
        while p is not None:
            if is_candidate(p):
                return p
            m = _RIG_PREFIX_RE.match(p)
            if by_twin and m:
                twin = "DEF" + m.group(2) + p[m.end():]
                if twin != b.name and twin in by_name and is_candidate(twin):
                    return twin
            p = by_name[p].parent
        return None

    out = {b.name: nearest(b, True) for b in bones}
    for b in bones:                       # break cycles made by twins (real parents form a tree)
        seen, cur = {b.name}, out[b.name]
        while cur is not None and cur not in seen:
            seen.add(cur)
            cur = out[cur]
        if cur is not None:
            out[b.name] = nearest(b, False)
    return out


def _topological(names: Sequence[str], parent_of: dict[str, Optional[str]]) -> list[str]:
    """``names`` parent-first under ``parent_of`` (stable: siblings keep their order)."""
    present = set(names)
    children: dict[Optional[str], list[str]] = {}
    for n in names:
        p = parent_of.get(n)
        children.setdefault(p if p in present else None, []).append(n)
    out: list[str] = []
    stack = list(reversed(children.get(None, [])))
    while stack:
        n = stack.pop()
        out.append(n)
        stack.extend(reversed(children.get(n, [])))
    return out


def _check_meshes(data: ArmatureData, bones: list[RawBone]) -> None:
    for m in data.meshes:
        verts = np.asarray(m.vertices, dtype=float).reshape(-1, 3)
        own = np.asarray(m.owner, dtype=np.int64)
        if own.shape != (len(verts),):
            raise RigError(f"mesh {m.name!r}: owner array does not match its vertices")
        bad = np.flatnonzero(~np.isfinite(verts).all(axis=1))
        if len(bad):
            i = int(bad[0])
            whose = f", weighted to bone {bones[own[i]].name!r}" if 0 <= own[i] < len(bones) else ""
            raise RigError(f"mesh {m.name!r}: vertex {i} is not a finite number ({verts[i].tolist()}{whose}; "
                           f"{len(bad)} such vertices); fix or delete them (Mesh > Clean Up) and export again")


def _join_tops(tops: list[str], parent_of: dict[str, Optional[str]], classes: dict[str, BoneClass],
               body_parent: dict[str, Optional[str]], warnings: list[str]) -> bool:
    """Several body trees under one bone without geometry (Character Creator's ``CC_Base_Hip``
    over ``Pelvis`` and ``Waist``; MMD's lower and upper body): attach the other tops to the
    pelvis top. Returns False when the trees share no ancestor."""
    def ancestors(n: str) -> list[str]:
        out, p = [], parent_of.get(n)
        while p is not None:
            out.append(p)
            p = parent_of.get(p)
        return out

    common = set(ancestors(tops[0]))
    for t in tops[1:]:
        common &= set(ancestors(t))
    if not common:
        return False
    shared = next(a for a in ancestors(tops[0]) if a in common)
    below = {t: sum(1 for n in body_parent if _under(n, t, body_parent)) for t in tops}
    main = next((t for t in tops if classes[t].part == "pelvis"), None) or max(tops, key=lambda t: below[t])
    others = [t for t in tops if t != main]
    for t in others:
        body_parent[t] = main
    warnings.append(f"bone {shared!r} has no geometry and holds {len(tops)} body trees; "
                    f"{', '.join(repr(t) for t in others)} {'is' if len(others) == 1 else 'are'} attached to "
                    f"the pelvis body {main!r}")
    return True


def _under(n: Optional[str], top: str, parent_of: dict[str, Optional[str]]) -> bool:
    while n is not None:
        if n == top:
            return True
        n = parent_of.get(n)
    return False


def _world_tail(b: RawBone) -> np.ndarray:
    return np.asarray(b.head, float) + np.asarray(b.rot, float)[:, 1] * b.length


def _check_upright_biped(roles: dict[str, str], by_name: dict[str, RawBone], kept: list[str],
                         classes: dict[str, BoneClass]) -> None:
    """A clear error for a character the tasks cannot train: a quadruped, a lying or
    upside-down rig (HierNEAT's tasks are for upright two-legged characters)."""
    pelvis = by_name[roles["pelvis"]].head
    top = _world_tail(by_name[roles["head"]])
    zs = np.concatenate([[by_name[n].head[2], _world_tail(by_name[n])[2]] for n in kept])
    height = float(zs.max() - zs.min())
    rise = float(top[2] - pelvis[2])
    ahead = float(np.linalg.norm(top[:2] - pelvis[:2]))
    if rise <= ahead:
        raise RigError(f"the body is not upright: the head {roles['head']!r} is {rise:.2f} m above the pelvis "
                       f"{roles['pelvis']!r} and {ahead:.2f} m away from it sideways (a quadruped, or a rig "
                       f"lying down?); HierNEAT trains upright two-legged characters")
    for side in ("left", "right"):
        foot = by_name[roles[f"{side}_foot"]]
        if foot.head[2] >= pelvis[2]:
            raise RigError(f"the {side} foot {foot.name!r} is not below the pelvis {roles['pelvis']!r} "
                           f"({foot.head[2]:.2f} m against {pelvis[2]:.2f} m); check the roles")
    hand = by_name[roles["right_hand"]]
    if min(hand.head[2], _world_tail(hand)[2]) < zs.min() + 0.12 * height:
        raise RigError(f"the right hand {hand.name!r} is at floor level: a front leg of a quadruped? "
                       f"HierNEAT trains upright two-legged characters (check the roles)")


# ------------------------------------------------------------------ main
@dataclass
class _Bones:
    """The armature's bones as read: in order, by name, their index and name class."""

    bones: list[RawBone]
    index: dict[str, int]
    by_name: dict[str, RawBone]
    classes: dict[str, BoneClass]


@dataclass
class _Bodies:
    """Which bones became bodies: ``kept`` parent first, each bone's body (None: outside the tree),
    each body's parent body, vertices owned per bone and the meshes that declare each bone."""

    kept: list[str]
    kept_set: set[str]
    body_of_bone: dict[str, Optional[str]]
    body_parent: dict[str, Optional[str]]
    owned: np.ndarray
    declared: dict[str, list[str]]


def rigspec_from_armature(data: ArmatureData, options: ImportOptions = ImportOptions()
                          ) -> tuple[RigSpec, list[str]]:
    """Decide the bodies, roles and DoFs of an armature and build its RigSpec.

    Returns ``(spec, warnings)``; ``spec.merged_bones`` lists every bone that went into
    another body and why. Raises RigError with a message for the user, naming the bone, when
    no rig can be made (no geometry, several roots, missing roles, not a biped...).
    """
    warnings: list[str] = []
    bs = _read_bones(data)
    _check_meshes(data, bs.bones)
    reason, parent_of = _merge_reasons(bs, options)
    bodies = _choose_bodies(data, bs, reason, parent_of, options, warnings)
    kept, by_name = bodies.kept, bs.by_name
    verts_of, faces_of = _split_meshes(data, bs.bones, bodies, warnings)

    names, rename_warnings = unique_names([by_name[n].meta.body if by_name[n].meta else n for n in kept])
    warnings += rename_warnings
    body_name = dict(zip(kept, names))
    merges = [MergedBone(bone=b.name, body=body_name[bodies.body_of_bone[b.name]], reason=reason[b.name])
              for b in bs.bones
              if b.name not in bodies.kept_set and bodies.body_of_bone[b.name] is not None
              and (b.deform or bodies.owned[bs.index[b.name]] > 0) and reason[b.name] is not None]
    length = _body_lengths(bs, bodies, merges)
    # Masses and gains stored by Add Humanoid fit the size it was made at; a rescaled character
    # gets them anew (masses shared out of Total Mass, gains from the gain rules).
    rescaled = abs(data.world_scale - 1.0) > 1e-3 and any(by_name[n].meta is not None for n in kept)
    if rescaled:
        warnings.append(f"armature {data.name!r} is scaled x{data.world_scale:.3g}: the masses and gains stored "
                        f"on its bones are for its original size and are recomputed (Total Mass "
                        f"{options.total_mass:g} kg)")
    forward = _facing([by_name[n] for n in kept], bs.classes)
    inputs = []
    for n in kept:
        verts, faces = _body_mesh(n, verts_of[n], faces_of[n], bodies.declared, options, warnings)
        inputs.append(_bone_input(by_name[n], bs.classes[n], bodies.body_parent[n], body_name, length[n],
                                  verts, faces, forward, rescaled, options))

    roles_bones = _check_roles(bs, bodies, options, warnings)
    roles = Roles(**{r: body_name[b] for r, b in roles_bones.items()})
    _heel_sole_points(bs.bones, inputs, roles)
    if data.meta is not None:
        rig_name, hand_site, notes = data.meta.name, data.meta.hand_site, data.meta.notes
    else:
        hand = by_name[roles_bones["right_hand"]]
        rig_name, hand_site, notes = data.name, (0.0, float(length[hand.name]), 0.0), \
            f"extracted from Blender armature {data.name!r}"
    given = sum(i.mass for i in inputs if i.mass)
    total = options.total_mass if any(i.mass is None for i in inputs) else None
    if total is not None and given >= total:
        raise RigError(f"total mass {total:g} kg is not more than the masses already stored on bones "
                       f"({given:g} kg)")
    spec = build_rigspec(inputs, roles, name=rig_name, total_mass=total, hand_site=hand_site, notes=notes,
                         fallback_radius=options.fallback_radius, masses=options.masses,
                         gains=options.gains)
    for body, n in zip(spec.bodies, kept):
        body.bone = n      # build_rigspec validated the spec; the source bone names are non-empty strings
    spec.merged_bones = merges
    return spec, warnings


def _read_bones(data: ArmatureData) -> _Bones:
    """The bones in order with their classes; RigError for no bones, one bone, an unknown parent
    or a bone listed before its parent."""
    bones = list(data.bones)
    if not bones:
        raise RigError(f"armature {data.name!r} has no bones")
    index = {b.name: i for i, b in enumerate(bones)}
    by_name = {b.name: b for b in bones}
    classes = {b.name: classify_bone(b.name) for b in bones}
    for b in bones:
        if b.parent is not None and b.parent not in index:
            raise RigError(f"bone {b.name!r}: unknown parent {b.parent!r}")
        if index.get(b.parent, -1) > index[b.name]:
            raise RigError(f"bone {b.name!r} is listed before its parent {b.parent!r}")
    if len(bones) == 1:
        raise RigError(f"armature {data.name!r} has one bone ({bones[0].name!r}); a character needs a pelvis, "
                       f"a spine and head, an arm and two legs with feet")
    return _Bones(bones, index, by_name, classes)


def _base_reason(b: RawBone, part: str, options: ImportOptions) -> Optional[str]:
    """Why a bone can never be a body (None: it can)."""
    if options.deform_only and not b.deform:
        return REASON_NON_DEFORM
    if part == "end":
        return REASON_END
    if part == "helper":
        return REASON_HELPER
    if options.merge_fingers and part == "finger":
        return REASON_FINGER
    return None


def _merge_reasons(bs: _Bones, options: ImportOptions) -> tuple[dict[str, Optional[str]], dict[str, Optional[str]]]:
    """(why each bone cannot be a body or None, each bone's nearest candidate parent): the
    base reasons, then (unless ``keep_twist_bones``) segment and twist bones of their main bone."""
    bones, classes = bs.bones, bs.classes
    reason = {b.name: _base_reason(b, classes[b.name].part, options) for b in bones}
    parent_of = deform_parents(bones, lambda n: reason[n] is None)
    if not options.keep_twist_bones:
        names = set(bs.index)
        for b in bones:
            if reason[b.name] is not None:
                continue
            up = parent_of[b.name]
            while up is not None and reason[up] is not None:
                up = parent_of[up]
            same = up is not None and (classes[up].part, classes[up].side) == \
                (classes[b.name].part, classes[b.name].side)
            base = segment_base(b.name, names)
            if base is not None and reason[base] is None and _under(up, base, parent_of) and \
                    classes[base].part == classes[b.name].part:
                reason[b.name] = f"segment of {base!r}"
            elif same and is_twist_bone(b.name):
                reason[b.name] = REASON_TWIST
    return reason, parent_of


def _kept_ancestor(name: Optional[str], kept_set: set[str], parent_of: dict[str, Optional[str]]) -> Optional[str]:
    """``name`` itself or its nearest ancestor that is a body (None: none is)."""
    while name is not None and name not in kept_set:
        name = parent_of[name]
    return name


def _choose_bodies(data: ArmatureData, bs: _Bones, reason: dict[str, Optional[str]],
                   parent_of: dict[str, Optional[str]], options: ImportOptions, warnings: list[str]) -> _Bodies:
    """The candidate bones that become bodies (``reason`` gets the unweighted ones' reasons), checked
    (some geometry, at most MAX_BODIES, no zero-length body bone), as one tree."""
    bones, index = bs.bones, bs.index
    owned = np.zeros(len(bones), dtype=np.int64)
    declared: dict[str, list[str]] = {}
    for m in data.meshes:
        own = np.asarray(m.owner, dtype=np.int64)
        owned += np.bincount(own[own >= 0], minlength=len(bones))[:len(bones)]
        for g in m.groups:
            declared.setdefault(g, []).append(m.name)
    order = _topological([b.name for b in bones], parent_of)
    weighted_below: set[str] = set()      # candidates with weighted candidate bones at or below them
    for n in reversed(order):
        if reason[n] is None and (owned[index[n]] > 0 or n in weighted_below):
            weighted_below.add(n)
            if parent_of[n] is not None:
                weighted_below.add(parent_of[n])
    kept: list[str] = []
    kept_set: set[str] = set()
    for n in order:
        if reason[n] is not None:
            continue
        # An unweighted bone is a body (fallback capsule) only inside the tree: not above the top body.
        inside = _kept_ancestor(parent_of[n], kept_set, parent_of) is not None
        if owned[index[n]] > 0 or (n in declared and inside and (n in weighted_below
                                                                 or bs.classes[n].part in ROLE_PARTS)):
            kept.append(n)
            kept_set.add(n)
        else:
            reason[n] = REASON_UNWEIGHTED_LEAF if n in declared else REASON_NO_GEOMETRY
    _check_kept(data, bs, kept, owned, options)
    body_of_bone = {b.name: _kept_ancestor(b.name, kept_set, parent_of) for b in bones}
    body_parent = {n: _kept_ancestor(parent_of[n], kept_set, parent_of) for n in kept}
    tops = [n for n in kept if body_parent[n] is None]
    if len(tops) > 1 and not _join_tops(tops, parent_of, bs.classes, body_parent, warnings):
        raise RigError(f"the bones with geometry form {len(tops)} separate trees (tops: {', '.join(tops)}); "
                       f"a rig needs one root: give the common parent bone geometry, or parent the trees "
                       f"to one bone")
    kept = _topological(kept, body_parent)
    for t in tops:                      # joined tops: their bones' vertices follow them
        body_of_bone[t] = t
    return _Bodies(kept, kept_set, body_of_bone, body_parent, owned, declared)


def _check_kept(data: ArmatureData, bs: _Bones, kept: list[str], owned: np.ndarray, options: ImportOptions) -> None:
    """RigError when no bone has geometry, more than MAX_BODIES would be bodies, or a body bone
    has zero length."""
    if not kept:
        hint = " (only deform bones count: untick 'Deform bones only' to use the others)" \
            if options.deform_only and any(owned) else ""
        raise RigError(f"armature {data.name!r} has no geometry: parent meshes to its bones "
                       f"(parent type Bone) or skin a mesh to it with vertex groups{hint}")
    if len(kept) > MAX_BODIES:
        raise RigError(f"armature {data.name!r}: {len(kept)} bones would become bodies, more than {MAX_BODIES} "
                       f"(the first beyond the limit: {kept[MAX_BODIES]!r}); merge bones (Merge Fingers, untick "
                       f"Deform on extra bones) so the character has at most {MAX_BODIES} bodies")
    longest = max(bs.by_name[n].length for n in kept)
    for n in kept:   # Blender keeps a bone whose tail was put on its head a few micrometres long
        if not bs.by_name[n].length > 1e-4 * longest:
            raise RigError(f"bone {n!r} has zero length (its head and tail are at the same point); give it a "
                           f"length, or untick Deform on it if it is not a body")


def _split_meshes(data: ArmatureData, bones: list[RawBone], bodies: _Bodies, warnings: list[str]
                  ) -> tuple[dict[str, list[np.ndarray]], dict[str, list[np.ndarray]]]:
    """Every vertex to its body; the triangles whose three corners share a body. Per body: lists of
    vertex arrays and of triangle arrays (indices into the body's concatenated vertices)."""
    kept, body_of_bone = bodies.kept, bodies.body_of_bone
    body_index = {n: k for k, n in enumerate(kept)}
    verts_of: dict[str, list[np.ndarray]] = {n: [] for n in kept}
    faces_of: dict[str, list[np.ndarray]] = {n: [] for n in kept}
    counts = {n: 0 for n in kept}
    dropped = 0
    bone_to_body = np.array([body_index[body_of_bone[b.name]] if body_of_bone[b.name] else -1 for b in bones]
                            + [-1], dtype=np.int64)
    for m in data.meshes:
        verts = np.asarray(m.vertices, dtype=float).reshape(-1, 3)
        own = np.asarray(m.owner, dtype=np.int64)
        vb = bone_to_body[np.where(own >= 0, own, len(bones))]
        dropped += int(np.count_nonzero(vb < 0))
        tris = np.asarray(m.triangles, dtype=np.int64).reshape(-1, 3)
        tri_body = vb[tris] if len(tris) else np.zeros((0, 3), np.int64)
        same = (tri_body[:, 0] == tri_body[:, 1]) & (tri_body[:, 1] == tri_body[:, 2]) & (tri_body[:, 0] >= 0) \
            if len(tris) else np.zeros(0, bool)
        for k, n in enumerate(kept):
            sel = np.flatnonzero(vb == k)
            if not len(sel):
                continue
            remap = np.full(len(verts), -1, dtype=np.int64)
            remap[sel] = np.arange(len(sel)) + counts[n]
            verts_of[n].append(verts[sel])
            t = tris[same & (tri_body[:, 0] == k)] if len(tris) else tris
            if len(t):
                faces_of[n].append(remap[t])
            counts[n] += len(sel)
    if dropped:
        warnings.append(f"{dropped} vertices belong to no body (no weight, or weighted only to bones "
                        f"outside the body tree) and are ignored")
    return verts_of, faces_of


def _body_lengths(bs: _Bones, bodies: _Bodies, merges: list[MergedBone]) -> dict[str, float]:
    """Each body's bone length, lengthened by the segment and twist bones merged into it
    (Rigify's thigh.001...)."""
    by_name = bs.by_name
    length = {n: float(by_name[n].length) for n in bodies.kept}
    for mb in merges:
        src = by_name[mb.bone]
        if mb.reason.startswith("segment of") or mb.reason == REASON_TWIST:
            main = bodies.body_of_bone[mb.bone]
            along = float(np.dot(_world_tail(src) - by_name[main].head, by_name[main].rot[:, 1]))
            length[main] = max(length[main], along)
    return length


def _body_mesh(n: str, verts: list[np.ndarray], faces: list[np.ndarray], declared: dict[str, list[str]],
               options: ImportOptions, warnings: list[str]) -> tuple[np.ndarray, Optional[np.ndarray]]:
    """Body ``n``'s vertices and faces (None: no visual mesh); no vertices (the fallback capsule)
    when it has none or they sit at one point."""
    verts = np.concatenate(verts) if verts else np.zeros((0, 3))
    faces = np.concatenate(faces) if faces else None
    if not len(verts):
        warnings.append(f"bone {n!r}: its vertex group or mesh ({', '.join(declared.get(n, []))}) has no "
                        f"weighted vertices; using a capsule along the bone "
                        f"(radius {options.fallback_radius:g} x length)")
        faces = None
    elif float(np.ptp(verts, axis=0).max()) < 1e-6:
        warnings.append(f"bone {n!r}: its vertices have a zero-size bounding box; using a capsule along "
                        f"the bone (radius {options.fallback_radius:g} x length)")
        verts, faces = np.zeros((0, 3)), None
    if faces is not None and options.visual_meshes and len(verts) > options.max_mesh_vertices:
        warnings.append(f"bone {n!r}: its piece of mesh has {len(verts)} vertices (more than "
                        f"{options.max_mesh_vertices}); the RigSpec keeps its collider but no visual mesh")
        faces = None
    return verts, faces


def _bone_input(rb: RawBone, cls: BoneClass, parent: Optional[str], body_name: dict[str, str], length: float,
                verts: np.ndarray, faces: Optional[np.ndarray], forward: Optional[np.ndarray], rescaled: bool,
                options: ImportOptions) -> BoneInput:
    """The BoneInput of body bone ``rb`` (parent: its parent body's bone, None at the root): DoFs,
    kind and mass from its BoneMeta when it has one, else from the rules."""
    is_root = parent is None
    if rb.meta is not None:
        dofs = [] if is_root else _dofs_from_meta(rb, keep_gains=not rescaled)
        kind = rb.meta.kind
        mass = None if rescaled else rb.meta.mass
    else:
        dofs = [] if is_root else default_dofs(rb, cls.part, body_name[rb.name], forward)
        kind = cls.kind
        mass = None
    return BoneInput(
        name=body_name[rb.name], parent=body_name[parent] if parent else None,
        pos=tuple(float(x) for x in rb.head), rot=np.asarray(rb.rot, float), length=length,
        vertices=verts, faces=faces if options.visual_meshes else None, dofs=dofs, mass=mass, kind=kind)


def _check_roles(bs: _Bones, bodies: _Bodies, options: ImportOptions, warnings: list[str]) -> dict[str, str]:
    """The bone of each role; when the roles are guessed, RigError for a character that is not an
    upright biped (more than two feet, ...)."""
    kept = bodies.kept
    feet = [n for n in kept if bs.classes[n].part == "foot"]
    if len(feet) > 2 and not options.roles:
        raise RigError(f"{len(feet)} bones read as feet ({', '.join(repr(n) for n in feet[:4])}): a quadruped "
                       f"or a many-legged creature? HierNEAT trains upright two-legged characters")
    roles_bones = _resolve_roles(bs.bones, kept, bodies.body_of_bone, bodies.body_parent, options, warnings)
    if not options.roles:
        _check_upright_biped(roles_bones, bs.by_name, kept, bs.classes)
    return roles_bones


def _heel_sole_points(bones: Sequence[RawBone], inputs: list[BoneInput], roles: Roles) -> None:
    """A heel bone (any bone named "heel", deform or not: Rigify's ``ORG-heel.02.L``) below a
    foot's ankle marks where that foot's sole reaches back to: its head and tail become the
    nearer foot's ``sole_points``."""
    feet = [i for i in inputs if i.name in (roles.left_foot, roles.right_foot)]
    if not feet:
        return
    for b in bones:
        if "heel" not in b.name.lower():
            continue
        ends = [np.asarray(b.head, float), np.asarray(b.head, float) + b.rot[:, 1] * b.length]
        foot = min(feet, key=lambda f: float(np.linalg.norm((np.asarray(f.pos) - ends[0])[:2])))
        if max(e[2] for e in ends) < foot.pos[2]:
            foot.sole_points = np.vstack([np.asarray(foot.sole_points, float).reshape(-1, 3), ends])


def _resolve_roles(bones: list[RawBone], kept: list[str], body_of_bone: dict[str, Optional[str]],
                   body_parent: dict[str, Optional[str]], options: ImportOptions,
                   warnings: list[str]) -> dict[str, str]:
    index = {b.name: i for i, b in enumerate(bones)}
    guessed = guess_roles([(n, body_parent[n]) for n in kept],
                          heights={n: float(bones[index[n]].head[2]) for n in kept})
    out: dict[str, str] = {}
    for role in ROLE_NAMES:
        chosen = (options.roles or {}).get(role) or None
        if chosen:
            if chosen not in index:
                raise RigError(f"role {role!r} names bone {chosen!r}, which is not in the armature "
                               f"(clear the role to guess it)")
            body = body_of_bone[chosen]
            if body is None:
                raise RigError(f"role {role!r}: bone {chosen!r} is not part of the body tree")
            if body != chosen:
                warnings.append(f"role {role!r}: bone {chosen!r} has no geometry of its own and is merged "
                                f"into {body!r}, which takes the role")
            out[role] = body
        else:
            out[role] = guessed[role]
    if out["pelvis"] != kept[0]:
        raise RigError(f"role 'pelvis' must be the root body {kept[0]!r} (the top bone with geometry), "
                       f"got {out['pelvis']!r}")
    for side in ("left", "right"):
        if out[f"{side}_toes"] is None and out[f"{side}_foot"] is not None:
            out[f"{side}_toes"] = out[f"{side}_foot"]
            warnings.append(f"role '{side}_toes': no toe bone found; the {side} foot {out[f'{side}_foot']!r} "
                            f"plays it")
    missing = [r for r in ROLE_NAMES if out[r] is None]
    if missing:
        legs = "" if any(classify_bone(n).part in ("thigh", "shin", "foot") for n in kept) else \
            " (no bone reads as a leg: thigh, shin, foot)"
        raise RigError(f"could not guess role(s) {', '.join(missing)} from the bone names{legs}; the bodies are "
                       f"{', '.join(repr(n) for n in kept[:12])}{' ...' if len(kept) > 12 else ''}; set the "
                       f"roles in the HierNEAT panel (Rig > Roles)")
    return out


NOT_FINITE_BONE = "its head, tail or roll is not a finite number (NaN or Infinity); fix the bone in Edit Mode"


def orthonormal_bone_frame(m3: np.ndarray) -> tuple[np.ndarray, bool]:
    """A scaled/sheared 3x3 bone matrix -> ``(rotation, was_uniform)``.

    Keeps the bone's Y (head -> tail) and the plane of Y and Z (its roll);
    raises RigError for a mirrored (negative-determinant) matrix.
    """
    m3 = np.asarray(m3, float)
    det = float(np.linalg.det(m3))
    if not np.all(np.isfinite(m3)):
        raise RigError(NOT_FINITE_BONE)
    if abs(det) < 1e-18:
        raise RigError("bone matrix is degenerate (zero scale)")
    if det < 0:
        raise RigError("the armature is mirrored (negative scale); apply the scale (Ctrl+A) first")
    norms = np.linalg.norm(m3, axis=0)
    uniform = bool(np.allclose(norms, norms.mean(), rtol=1e-4)) and \
        bool(np.allclose((m3 / norms).T @ (m3 / norms), np.eye(3), atol=1e-4))
    y = m3[:, 1] / np.linalg.norm(m3[:, 1])
    z = m3[:, 2] - np.dot(m3[:, 2], y) * y
    z /= np.linalg.norm(z)
    x = np.cross(y, z)
    return np.column_stack([x, y, z]), uniform
