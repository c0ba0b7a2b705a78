"""RigSpec: the character as plain data (``"format": "hierneat-rig/1"``).

Units: metres, kilograms, radians; Z up. Quaternions are ``(w, x, y, z)``.

Every body frame is the rest frame of its source bone: the origin at the bone's
head (the joint), +Y along the bone towards its tail. A body's ``pos``/``quat``
place it in its parent's frame (the root's place it in the world). Hinge axes,
colliders and the mesh are given in the body's own frame. That way a joint
rotation is directly a pose-bone rotation in Blender.

The JSON form is validated on load; every error names the body and the problem.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any, Iterable, Optional, Sequence

import numpy as np

from ..util.jsonio import HierneatError, JsonFile, atomic_write_text, check_format, finite, plain, rounded

RIG_FORMAT = "hierneat-rig/1"
MAX_RIG_BYTES = 64 * 1024 * 1024
RIG_FILE_DIGITS = 10           # decimals of a generated rig file: 0.1 nm, 1e-10 kg, 1e-10 rad
ROLE_NAMES = (
    "pelvis",
    "head",
    "left_foot",
    "right_foot",
    "left_toes",
    "right_toes",
    "right_hand",
    "right_shoulder",
)
COLLIDER_TYPES = ("box", "capsule")


class RigError(HierneatError):
    """A RigSpec that cannot be used; the message names the body and the problem."""


@dataclass
class Dof:
    """One hinge degree of freedom, driven by a PD position actuator.

    ``axis`` is a unit vector in the body frame; ``range`` in radians relative to
    the rest pose; ``kp`` in Nm/rad (kv = 2*sqrt(kp) unless ``kv`` is given);
    ``torque_limit`` in Nm; ``stiffness``/``damping`` a passive spring-damper
    (Nm/rad, Nm*s/rad) pulling towards the rest angle; ``armature`` in kg*m^2.
    """

    name: str
    axis: tuple[float, float, float]
    range: tuple[float, float]
    kp: float
    kv: Optional[float] = None
    torque_limit: float = 200.0
    stiffness: float = 0.0
    damping: float = 0.0
    armature: float = 0.01

    @property
    def kv_value(self) -> float:
        return float(self.kv) if self.kv is not None else 2.0 * math.sqrt(self.kp)


@dataclass
class Collider:
    """A collision shape in the body frame.

    box: ``size`` = half extents (x, y, z). capsule: ``size`` = (radius,
    half_length of the cylinder part), its axis the geom's local z after
    ``quat``.
    """

    type: str
    size: tuple[float, ...]
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)


@dataclass
class Mesh:
    """A visual mesh in the body frame: vertices (metres) and triangles."""

    _JSON_ROWS = ("vertices", "faces")   # rows of numbers (_parse_mesh checks them): jsonio.plain copies them as such
    vertices: list[tuple[float, float, float]]
    faces: list[tuple[int, int, int]]


@dataclass
class Body:
    """One rigid body: a bone, its joint to the parent, its mass and shapes."""

    name: str
    parent: Optional[str]
    bone: str
    pos: tuple[float, float, float]
    quat: tuple[float, float, float, float]
    length: float
    mass: float
    dofs: list[Dof] = field(default_factory=list)
    colliders: list[Collider] = field(default_factory=list)
    mesh: Optional[Mesh] = None
    com: Optional[tuple[float, float, float]] = None   # centre of mass in the body frame; None: the collider's


@dataclass
class MergedBone:
    """A bone of the source armature that is not a body of its own: its vertices went into ``body``.

    ``reason`` says why, for the export report (e.g. "twist bone", "segment of 'DEF-thigh.L'",
    "helper bone with no role of its own", "finger (Merge Fingers)", "end leaf")."""

    bone: str
    body: str
    reason: str


@dataclass
class Roles:
    """Which body plays which part; tasks never guess from bone names."""

    pelvis: str
    head: str
    left_foot: str
    right_foot: str
    left_toes: str
    right_toes: str
    right_hand: str
    right_shoulder: str


@dataclass
class RigSpec(JsonFile):
    """A whole character. ``bodies`` are in parent-first order."""

    _WHAT, _MAX_BYTES, _ERROR = "rig", MAX_RIG_BYTES, RigError

    name: str
    bodies: list[Body]
    roles: Roles
    hand_site: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gains_source: str = ""
    notes: str = ""
    merged_bones: list[MergedBone] = field(default_factory=list)   # read from an armature; [] otherwise

    # ----------------------------------------------------------------- lookup
    def body(self, name: str) -> Body:
        for b in self.bodies:
            if b.name == name:
                return b
        raise KeyError(name)

    @property
    def dofs(self) -> list[tuple[Body, Dof]]:
        """Every DoF in model order, with its body."""
        return [(b, d) for b in self.bodies for d in b.dofs]

    @property
    def dof_names(self) -> list[str]:
        return [d.name for _, d in self.dofs]

    @property
    def total_mass(self) -> float:
        return float(sum(b.mass for b in self.bodies))

    # ------------------------------------------------------------------- JSON
    def to_dict(self) -> dict:
        d = plain(self)
        if not d["merged_bones"]:
            del d["merged_bones"]          # rigs that were not read from an armature keep their old form
        for b in d["bodies"]:
            if b["com"] is None:
                del b["com"]               # likewise a body whose centre of mass is its collider's
        return {"format": RIG_FORMAT, **d}

    def to_json(self, indent: Optional[int] = None, digits: Optional[int] = None) -> str:
        """The JSON text; with ``digits``, every number rounded to that many decimals (see save)."""
        d = self.to_dict()
        return json.dumps(d if digits is None else rounded(d, digits), indent=indent, allow_nan=False)

    def save(self, path: str, digits: Optional[int] = None, indent: Optional[int] = 1, durable: bool = True) -> None:
        """Write atomically (temp file + rename). ``digits`` rounds every number to that many
        decimals: a committed rig file (``RIG_FILE_DIGITS``) must come out the same on every CPU,
        and the last bits of a float computed with numpy depend on the CPU's SIMD path.
        ``indent=None`` writes one line, twice as fast (json's C encoder), and ``durable=False``
        skips the fsync (see atomic_write_text): for a training job's copy of the rig, written on
        Blender's main thread."""
        atomic_write_text(path, self.to_json(indent=indent, digits=digits) + "\n", durable=durable)

    def content_hash(self) -> str:
        """SHA-256 of the canonical JSON."""
        import hashlib

        return hashlib.sha256(
            json.dumps(self.to_dict(), sort_keys=True, allow_nan=False).encode()
        ).hexdigest()

    # from_dict, from_json, load (at most MAX_RIG_BYTES) and validate: util.jsonio.JsonFile
    @staticmethod
    def _parse(data: Any) -> "RigSpec":
        return _parse_rig(data)


# ---------------------------------------------------------------------- helpers
def _where(body: Optional[str]) -> str:
    return f"body {body!r}: " if body else ""


def _finite(value: Any, what: str, body: Optional[str], positive: bool = False,
            nonneg: bool = False) -> float:
    return finite(value, f"{_where(body)}{what}", RigError, positive=positive, nonneg=nonneg)


def _vec(value: Any, n: int, what: str, body: Optional[str], **kw) -> tuple:
    if not isinstance(value, (list, tuple)) or len(value) != n:
        raise RigError(f"{_where(body)}{what} must be a list of {n} numbers, got {value!r}")
    return tuple(_finite(v, what, body, **kw) for v in value)


def _unit(value: Any, n: int, what: str, body: Optional[str]) -> tuple:
    v = np.array(_vec(value, n, what, body))
    norm = float(np.linalg.norm(v))
    if norm < 1e-9:
        raise RigError(f"{_where(body)}{what} must not be zero")
    if abs(norm - 1.0) < 1e-9:       # unit as written (a rounded file): keep it, so load -> save -> load is exact
        return tuple(float(x) for x in v)
    return tuple(float(x) for x in v / norm)


def _str(value: Any, what: str, body: Optional[str]) -> str:
    if not isinstance(value, str) or not value:
        raise RigError(f"{_where(body)}{what} must be a non-empty string, got {value!r}")
    return value


def _obj(value: Any, what: str, body: Optional[str]) -> dict:
    if not isinstance(value, dict):
        raise RigError(f"{_where(body)}{what} must be an object, got {type(value).__name__}")
    return value


def _unknown_keys(d: dict, allowed: Iterable[str], what: str, body: Optional[str]) -> None:
    extra = sorted(set(d) - set(allowed))
    if extra:
        raise RigError(f"{_where(body)}unknown field(s) in {what}: {', '.join(extra)}")


def _parse_dof(d: Any, body: str, index: int) -> Dof:
    what = f"dof {index}"
    d = _obj(d, what, body)
    _unknown_keys(d, Dof.__dataclass_fields__, what, body)
    for key in ("name", "axis", "range", "kp"):
        if key not in d:
            raise RigError(f"{_where(body)}{what} is missing {key!r}")
    name = _str(d["name"], f"{what} name", body)
    what = f"dof {name!r}"
    lo, hi = _vec(d["range"], 2, f"{what} range", body)
    if not lo < hi:
        raise RigError(f"{_where(body)}{what} range is inverted or empty: [{lo}, {hi}]")
    kv = d.get("kv")
    return Dof(
        name=name,
        axis=_unit(d["axis"], 3, f"{what} axis", body),
        range=(lo, hi),
        kp=_finite(d["kp"], f"{what} kp", body, nonneg=True),
        kv=None if kv is None else _finite(kv, f"{what} kv", body, nonneg=True),
        torque_limit=_finite(d.get("torque_limit", 200.0), f"{what} torque_limit", body, positive=True),
        stiffness=_finite(d.get("stiffness", 0.0), f"{what} stiffness", body, nonneg=True),
        damping=_finite(d.get("damping", 0.0), f"{what} damping", body, nonneg=True),
        armature=_finite(d.get("armature", 0.01), f"{what} armature", body, nonneg=True),
    )


def _parse_collider(c: Any, body: str, index: int) -> Collider:
    what = f"collider {index}"
    c = _obj(c, what, body)
    _unknown_keys(c, Collider.__dataclass_fields__, what, body)
    ctype = c.get("type")
    if ctype not in COLLIDER_TYPES:
        raise RigError(f"{_where(body)}{what} type must be one of {COLLIDER_TYPES}, got {ctype!r}")
    size = c.get("size")
    if ctype == "box":
        size = _vec(size, 3, f"{what} size", body, positive=True)
    else:
        size = _vec(size, 2, f"{what} size", body, nonneg=True)
        if not size[0] > 0:
            raise RigError(f"{_where(body)}{what} capsule radius must be positive, got {size[0]!r}")
    return Collider(
        type=ctype,
        size=size,
        pos=_vec(c.get("pos", (0, 0, 0)), 3, f"{what} pos", body),
        quat=_unit(c.get("quat", (1, 0, 0, 0)), 4, f"{what} quat", body),
    )


def _parse_mesh(m: Any, body: str) -> Optional[Mesh]:
    if m is None:
        return None
    m = _obj(m, "mesh", body)
    _unknown_keys(m, Mesh.__dataclass_fields__, "mesh", body)
    try:
        verts = np.asarray(m.get("vertices"), dtype=float)
        faces = np.asarray(m.get("faces"), dtype=np.int64)
    except (TypeError, ValueError):
        raise RigError(f"{_where(body)}mesh vertices must be [x, y, z] numbers and faces [i, j, k] integers") from None
    if verts.ndim != 2 or verts.shape[1] != 3 or len(verts) == 0:
        raise RigError(f"{_where(body)}mesh vertices must be a non-empty list of [x, y, z]")
    if not np.all(np.isfinite(verts)):
        raise RigError(f"{_where(body)}mesh vertices must be finite")
    if faces.size and (faces.ndim != 2 or faces.shape[1] != 3):
        raise RigError(f"{_where(body)}mesh faces must be triangles [i, j, k]")
    if faces.size and (faces.min() < 0 or faces.max() >= len(verts)):
        raise RigError(f"{_where(body)}mesh face index out of range 0..{len(verts) - 1}")
    return Mesh(vertices=[tuple(v) for v in verts.tolist()],
                faces=[tuple(f) for f in faces.reshape(-1, 3).tolist()])


def _parse_body(b: Any, index: int) -> Body:
    b = _obj(b, f"bodies[{index}]", None)
    name = b.get("name")
    if not isinstance(name, str) or not name:
        raise RigError(f"bodies[{index}] has no valid name (got {name!r})")
    _unknown_keys(b, Body.__dataclass_fields__, "body", name)
    parent = b.get("parent")
    if parent is not None and (not isinstance(parent, str) or not parent):
        raise RigError(f"{_where(name)}parent must be a body name or null, got {parent!r}")
    for key in ("pos", "quat", "length", "mass"):
        if key not in b:
            raise RigError(f"{_where(name)}is missing {key!r}")
    length = _finite(b["length"], "length", name)
    if not length > 1e-6:
        raise RigError(f"{_where(name)}bone has zero or negative length ({length!r})")
    dofs = b.get("dofs", [])
    colliders = b.get("colliders", [])
    if not isinstance(dofs, list):
        raise RigError(f"{_where(name)}dofs must be a list")
    if not isinstance(colliders, list):
        raise RigError(f"{_where(name)}colliders must be a list")
    return Body(
        name=name,
        parent=parent,
        bone=_str(b.get("bone", name), "bone", name),
        pos=_vec(b["pos"], 3, "pos", name),
        quat=_unit(b["quat"], 4, "quat", name),
        length=length,
        mass=_finite(b["mass"], "mass", name, positive=True),
        dofs=[_parse_dof(d, name, i) for i, d in enumerate(dofs)],
        colliders=[_parse_collider(c, name, i) for i, c in enumerate(colliders)],
        mesh=_parse_mesh(b.get("mesh"), name),
        com=None if b.get("com") is None else _vec(b["com"], 3, "com", name),
    )


def _parse_rig(data: Any) -> RigSpec:
    check_format(data, RIG_FORMAT, "rig", RigError)
    _unknown_keys(data, ["format", *RigSpec.__dataclass_fields__], "rig", None)
    bodies_raw = data.get("bodies")
    if not isinstance(bodies_raw, list) or not bodies_raw:
        raise RigError("rig has no bodies")
    bodies = [_parse_body(b, i) for i, b in enumerate(bodies_raw)]

    names: dict[str, Body] = {}
    for b in bodies:
        if b.name in names:
            raise RigError(f"{_where(b.name)}duplicate body name")
        names[b.name] = b
    dof_seen: dict[str, str] = {}
    for b in bodies:
        for d in b.dofs:
            if d.name in dof_seen:
                raise RigError(f"{_where(b.name)}dof name {d.name!r} is already used by body {dof_seen[d.name]!r}")
            dof_seen[d.name] = b.name
    roots = [b for b in bodies if b.parent is None]
    for b in bodies:
        if b.parent is not None and b.parent not in names:
            raise RigError(f"{_where(b.name)}unknown parent {b.parent!r}")
        if b.parent == b.name:
            raise RigError(f"{_where(b.name)}is its own parent (cycle)")
    # cycles: walk up from every body
    for b in bodies:
        seen = {b.name}
        cur = b
        while cur.parent is not None:
            cur = names[cur.parent]
            if cur.name in seen:
                raise RigError(f"{_where(b.name)}parent chain has a cycle through {cur.name!r}")
            seen.add(cur.name)
    if len(roots) != 1:
        raise RigError(f"rig must have exactly one root body (parent null), found {len(roots)}: "
                       f"{[r.name for r in roots]}")
    if bodies[0].parent is not None:
        raise RigError(f"bodies must be in parent-first order: the root {roots[0].name!r} must come first")
    order = {b.name: i for i, b in enumerate(bodies)}
    for b in bodies[1:]:
        if order[b.parent] > order[b.name]:
            raise RigError(f"{_where(b.name)}comes before its parent {b.parent!r}; bodies must be parent-first")
    for b in bodies:
        if not b.colliders:
            raise RigError(f"{_where(b.name)}has no collider")
    if bodies[0].dofs:
        raise RigError(f"{_where(bodies[0].name)}the root moves freely and must not list hinge dofs")

    roles_raw = _obj(data.get("roles"), "roles", None)
    missing = [r for r in ROLE_NAMES if r not in roles_raw]
    if missing:
        raise RigError(f"roles missing: {', '.join(missing)}")
    unknown = sorted(set(roles_raw) - set(ROLE_NAMES))
    if unknown:
        raise RigError(f"unknown role(s): {', '.join(unknown)}; known roles are {', '.join(ROLE_NAMES)}")
    for role, body_name in roles_raw.items():
        if body_name not in names:
            raise RigError(f"role {role!r} names unknown body {body_name!r}")
    roles = Roles(**roles_raw)
    if roles.pelvis != bodies[0].name:
        raise RigError(f"role 'pelvis' must be the root body {bodies[0].name!r}, got {roles.pelvis!r}")

    merged = data.get("merged_bones", [])
    if not isinstance(merged, list):
        raise RigError("merged_bones must be a list")
    merged_bones = []
    for i, m in enumerate(merged):
        m = _obj(m, f"merged_bones[{i}]", None)
        _unknown_keys(m, MergedBone.__dataclass_fields__, f"merged_bones[{i}]", None)
        entry = MergedBone(bone=_str(m.get("bone"), f"merged_bones[{i}] bone", None),
                           body=_str(m.get("body"), f"merged_bones[{i}] body", None),
                           reason=str(m.get("reason", "")))
        if entry.body not in names:
            raise RigError(f"merged_bones[{i}]: bone {entry.bone!r} is merged into unknown body {entry.body!r}")
        merged_bones.append(entry)
    spec = RigSpec(
        name=_str(data.get("name"), "rig name", None),
        bodies=bodies,
        roles=roles,
        hand_site=_vec(data.get("hand_site", (0, 0, 0)), 3, "hand_site", roles.right_hand),
        gains_source=str(data.get("gains_source", "")),
        notes=str(data.get("notes", "")),
        merged_bones=merged_bones,
    )
    return spec


# ------------------------------------------------------------------ colliders
def colliders_from_vertices(vertices: Sequence[Sequence[float]], kind: str) -> Collider:
    """The collider of a mesh from its axis-aligned bounding box in the body frame.

    kind "box": the box itself. kind "capsule": a capsule along the box's longest
    axis, radius half the larger of the other two extents, its ends inside the box.
    Raises RigError for an empty or degenerate (all-zero) box.
    """
    v = np.asarray(vertices, dtype=float)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) == 0:
        raise RigError("collider needs at least one vertex")
    lo, hi = v.min(axis=0), v.max(axis=0)
    centre = (lo + hi) / 2.0
    ext = hi - lo
    if not np.all(np.isfinite(ext)) or float(ext.max()) < 1e-6:
        raise RigError("bounding box has zero size")
    if kind == "box":
        half = np.maximum(ext / 2.0, 1e-3)
        return Collider("box", tuple(float(x) for x in half), tuple(float(x) for x in centre))
    if kind != "capsule":
        raise RigError(f"unknown collider kind {kind!r}")
    axis = int(np.argmax(ext))
    others = [i for i in range(3) if i != axis]
    radius = max(float(max(ext[others])) / 2.0, 1e-3)
    half_len = max(float(ext[axis]) / 2.0 - radius, 0.0)
    # MuJoCo capsules run along the geom's local z: rotate z onto the axis.
    quat = {2: (1.0, 0.0, 0.0, 0.0),
            0: (math.sqrt(0.5), 0.0, math.sqrt(0.5), 0.0),   # z -> x
            1: (math.sqrt(0.5), -math.sqrt(0.5), 0.0, 0.0)}[axis]  # z -> y
    return Collider("capsule", (radius, half_len), tuple(float(x) for x in centre), quat)
