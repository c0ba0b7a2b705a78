"""Any armature -> RigSpec, from plain data (no bpy).

``ops/rig_extract.py`` reads a Blender armature and its meshes into an
:class:`ArmatureData` (bones and vertices in WORLD space, metres); this module
decides what becomes a body and builds the RigSpec through the one shared path,
:func:`rig_build.build_rigspec`. Splitting it this way keeps every decision
testable without Blender.

Rules (documented for users in the panel's tooltips):

- Candidate bones: deform bones only (``deform_only``, the default), and
  finger bones are merged into the hand (``merge_fingers``, the default).
- A candidate bone becomes a body if it owns vertices: the vertices of meshes
  parented to it (parent type BONE), and the vertices of skinned meshes whose
  largest weight is in its vertex group. A candidate that has a vertex group
  (or a bone-parented mesh) but no vertex in it, or whose vertices all sit at
  one point (zero-size bounding box), still becomes a body, with the fallback
  collider: a capsule along the bone, radius ``fallback_radius`` x length;
  a warning says so.
- Every other bone merges into its nearest ancestor that is a body: its
  vertices go there. The bodies must form one tree (one root, the pelvis).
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
  RigSpec exports back to the same RigSpec.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any, Optional, Sequence

import numpy as np

from .bone_names import BoneClass, classify_bone, unique_names
from .spec import ROLE_NAMES, RigError, RigSpec, Roles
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
            d = json.loads(text)
            if d.get("format") != META_FORMAT:
                raise ValueError(f"format {d.get('format')!r} is not {META_FORMAT!r}")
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
            d = json.loads(text)
            if d.get("format") != RIG_META_FORMAT:
                raise ValueError(f"format {d.get('format')!r} is not {RIG_META_FORMAT!r}")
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


@dataclass
class ImportOptions:
    deform_only: bool = True
    merge_fingers: bool = True
    visual_meshes: bool = True
    total_mass: float = 70.0
    roles: dict[str, str] = field(default_factory=dict)   # role -> bone name; missing/empty: guessed
    fallback_radius: float = 0.25
    max_mesh_vertices: int = 5000   # a body's visual mesh above this is left out (its collider stays)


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


def _dofs_from_meta(bone: RawBone) -> list[DofInput]:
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
        out.append(DofInput(name=d.name, axis=d.axis, range=rng, kp=d.kp, stiffness=d.stiffness,
                            damping=d.damping, armature=d.armature))
    return out


# ------------------------------------------------------------------ main
def rigspec_from_armature(data: ArmatureData, options: ImportOptions = ImportOptions()
                          ) -> tuple[RigSpec, list[str]]:
    """Decide the bodies, roles and DoFs of an armature and build its RigSpec.

    Returns ``(spec, warnings)``; raises RigError with a message for the user
    when no rig can be made (no geometry, several roots, missing roles...).
    """
    warnings: list[str] = []
    bones = list(data.bones)
    if not bones:
        raise RigError(f"armature {data.name!r} has no bones")
    index = {b.name: i for i, b in enumerate(bones)}
    classes = {b.name: classify_bone(b.name) for b in bones}
    for b in bones:
        if b.parent is not None and b.parent not in index:
            raise RigError(f"bone {b.name!r}: unknown parent {b.parent!r}")
        if index.get(b.parent, -1) > index[b.name]:
            raise RigError(f"bone {b.name!r} is listed before its parent {b.parent!r}")

    def candidate(b: RawBone) -> bool:
        if options.deform_only and not b.deform:
            return False
        if options.merge_fingers and classes[b.name].part == "finger":
            return False
        return True

    owned = np.zeros(len(bones), dtype=np.int64)
    declared: dict[str, list[str]] = {}
    for m in data.meshes:
        own = np.asarray(m.owner, dtype=np.int64)
        if own.shape != (len(m.vertices),):
            raise RigError(f"mesh {m.name!r}: owner array does not match its vertices")
        valid = own[own >= 0]
        owned += np.bincount(valid, minlength=len(bones))[:len(bones)]
        for g in m.groups:
            declared.setdefault(g, []).append(m.name)
    kept = [b.name for i, b in enumerate(bones)
            if candidate(b) and (owned[i] > 0 or b.name in declared)]
    if not kept:
        hint = " (only deform bones count: untick 'Deform bones only' to use the others)" \
            if options.deform_only and any(owned) else ""
        raise RigError(f"armature {data.name!r} has no geometry: parent meshes to its bones "
                       f"(parent type Bone) or skin a mesh to it with vertex groups{hint}")
    kept_set = set(kept)

    def kept_ancestor(name: Optional[str]) -> Optional[str]:
        while name is not None and name not in kept_set:
            name = bones[index[name]].parent
        return name

    body_of_bone = {b.name: kept_ancestor(b.name) for b in bones}
    body_parent = {n: kept_ancestor(bones[index[n]].parent) for n in kept}
    tops = [n for n in kept if body_parent[n] is None]
    if len(tops) != 1:
        raise RigError(f"the bones with geometry form {len(tops)} separate trees (tops: {', '.join(tops)}); "
                       f"a rig needs one root: give the common parent bone geometry, or parent the trees "
                       f"to one bone")

    # Map every vertex to its body; collect triangles whose three corners share a body.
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

    names, rename_warnings = unique_names([bones[index[n]].meta.body if bones[index[n]].meta else n
                                           for n in kept])
    warnings += rename_warnings
    body_name = dict(zip(kept, names))
    forward = _facing([bones[index[n]] for n in kept], classes)

    inputs: list[BoneInput] = []
    for n in kept:
        rb = bones[index[n]]
        verts = np.concatenate(verts_of[n]) if verts_of[n] else np.zeros((0, 3))
        faces = np.concatenate(faces_of[n]) if faces_of[n] else None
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
        part = classes[n].part
        is_root = body_parent[n] is None
        if rb.meta is not None:
            dofs = [] if is_root else _dofs_from_meta(rb)
            kind = rb.meta.kind
            mass = rb.meta.mass
        else:
            dofs = [] if is_root else default_dofs(rb, part, body_name[n], forward)
            kind = classes[n].kind
            mass = None
        inputs.append(BoneInput(
            name=body_name[n], parent=body_name[body_parent[n]] if body_parent[n] else None,
            pos=tuple(float(x) for x in rb.head), rot=np.asarray(rb.rot, float), length=float(rb.length),
            vertices=verts, faces=faces if options.visual_meshes else None, dofs=dofs, mass=mass, kind=kind))

    roles_bones = _resolve_roles(bones, kept, body_of_bone, options, warnings)
    roles = Roles(**{r: body_name[b] for r, b in roles_bones.items()})
    if data.meta is not None:
        rig_name, hand_site, notes = data.meta.name, data.meta.hand_site, data.meta.notes
    else:
        hand = bones[index[roles_bones["right_hand"]]]
        rig_name, hand_site, notes = data.name, (0.0, float(hand.length), 0.0), \
            f"extracted from Blender armature {data.name!r}"
    given = sum(i.mass for i in inputs if i.mass)
    total = options.total_mass if any(i.mass is None for i in inputs) else None
    if total is not None and given >= total:
        raise RigError(f"total mass {total:g} kg is not more than the masses already stored on bones "
                       f"({given:g} kg)")
    spec = build_rigspec(inputs, roles, name=rig_name, total_mass=total, hand_site=hand_site, notes=notes,
                         fallback_radius=options.fallback_radius)
    for body, n in zip(spec.bodies, kept):
        body.bone = n      # build_rigspec validated the spec; the source bone names are non-empty strings
    return spec, warnings


def _resolve_roles(bones: list[RawBone], kept: list[str], body_of_bone: dict[str, Optional[str]],
                   options: ImportOptions, warnings: list[str]) -> dict[str, str]:
    index = {b.name: i for i, b in enumerate(bones)}
    kept_set = set(kept)
    pairs = [(n, _nearest(bones, index, kept_set, bones[index[n]].parent)) for n in kept]
    guessed = guess_roles(pairs, heights={n: float(bones[index[n]].head[2]) for n in kept})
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
        raise RigError(f"could not guess role(s) {', '.join(missing)} from the bone names; set them in "
                       f"the HierNEAT panel (Rig > Roles)")
    return out


def _nearest(bones, index, kept_set, name):
    while name is not None and name not in kept_set:
        name = bones[index[name]].parent
    return name


def orthonormal_bone_frame(m3: np.ndarray) -> tuple[np.ndarray, bool]:
    """A scaled/sheared 3x3 bone matrix -> ``(rotation, was_uniform)``.

    Keeps the bone's Y (head -> tail) and the plane of Y and Z (its roll);
    raises RigError for a mirrored (negative-determinant) matrix.
    """
    m3 = np.asarray(m3, float)
    det = float(np.linalg.det(m3))
    if not math.isfinite(det) or abs(det) < 1e-18:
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


def as_dict_roles(roles: Any) -> dict[str, str]:
    """Roles dataclass -> {role: body}."""
    return {r: getattr(roles, r) for r in ROLE_NAMES}
