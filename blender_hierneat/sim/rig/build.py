"""Build a RigSpec from bones in world space: one code path for every rig.

The default humanoid (``rigs/make_default_rig.py``) and any Blender armature
(``ops/rig_extract.py``) both describe their bones as :class:`BoneInput` —
world rest frame, length, the mesh vertices that belong to the bone, DoFs —
and :func:`build_rigspec` turns them into a validated :class:`RigSpec`:
frames relative to the parent, mesh and collider in the bone frame
(colliders from the axis-aligned bounding box of the bone's vertices in the
bone frame: boxes for feet and toes, capsules elsewhere), masses shared out by
collider volume unless given. Feet and toes stand on one flat sole per foot,
level at rest, from the heel to the toe tip (:func:`_soles`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np

from ..util.geometry import forward_kinematics, mat_to_quat, quat_to_mat
from .anthropometry import (MASS_MODELS, MASS_SOURCE, NotHumanoid, human_masses, human_segments,
                            segment_com_fraction)
from .spec import Body, Collider, Dof, Mesh, RigError, RigSpec, Roles, colliders_from_vertices

BOX_ROLES = ("left_foot", "right_foot", "left_toes", "right_toes")
FLESH_FENCE = 1.5    # Tukey's fence: a vertex farther from the bone's axis than Q3 + 1.5 IQR is another part's flesh


def trim_flesh(local: np.ndarray) -> np.ndarray:
    """The vertices (bone frame, (N, 3)) that shape a capsule: without those whose distance from
    the bone's axis (its local y) is an outlier above Tukey's fence, Q3 + FLESH_FENCE x IQR of
    the distances (the IQR taken as at least 0.1 Q3). Automatic weights give a thigh the buttock's vertices (Rigify: 44 of 854, up
    to 18 cm from the femur against a median of 9 cm), which made its capsule 14.5 cm thick and
    put its centre 3 cm behind the bone; trimmed, 11.8 cm and 0.5 cm. A mesh whose vertices lie
    about as far from the axis (a limb, a box) keeps them all."""
    if len(local) < 8:
        return local
    r = np.hypot(local[:, 0], local[:, 2])
    q1, q3 = np.percentile(r, [25.0, 75.0])
    keep = r <= q3 + FLESH_FENCE * max(q3 - q1, 0.1 * q3)     # (an IQR of at least 10 % of Q3: a round limb)
    return local[keep] if keep.sum() >= 4 else local


# ------------------------------------------------------------------ frames
def bone_frame(head: Sequence[float], tail: Sequence[float], up: Sequence[float]) -> np.ndarray:
    """Rotation matrix of a bone frame: +Y from head to tail, +Z as close to ``up`` as possible."""
    y = np.asarray(tail, float) - np.asarray(head, float)
    n = np.linalg.norm(y)
    if n < 1e-9:
        raise RigError("zero-length bone")
    y /= n
    u = np.asarray(up, float)
    z = u - np.dot(u, y) * y
    if np.linalg.norm(z) < 1e-6:
        raise RigError("bone 'up' direction is parallel to the bone")
    z /= np.linalg.norm(z)
    x = np.cross(y, z)
    return np.column_stack([x, y, z])


# ------------------------------------------------------------------ inputs
@dataclass
class DofInput:
    """A hinge in the bone frame; kp None means "from the gain table by kind"."""

    name: str
    axis: tuple[float, float, float]
    range: tuple[float, float]
    kp: Optional[float] = None
    stiffness: float = 0.0
    damping: float = 0.0
    armature: Optional[float] = None


@dataclass
class BoneInput:
    """One bone in world space, as a rig source (Blender or a script) sees it."""

    name: str
    parent: Optional[str]
    pos: tuple[float, float, float]           # bone head, world
    rot: np.ndarray                           # 3x3 world rotation of the bone frame (+Y along the bone)
    length: float
    vertices: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # world, (N, 3)
    faces: Optional[np.ndarray] = None        # (M, 3) into vertices; None: no visual mesh
    dofs: list[DofInput] = field(default_factory=list)
    mass: Optional[float] = None
    kind: str = "generic"                     # a key of GAIN_TABLE
    # Feet only: world points the sole must reach (e.g. a heel marker bone merged into the foot).
    sole_points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))


# Position-actuator gains (Nm/rad) per kind of joint. Source: dm_control's CMU
# humanoid, position actuators (humanoid_CMU, V2020), mapped onto our joints;
# the ankle raised to 800 because below about m*g*h (~670 Nm/rad for 70 kg at
# a COM height of ~1 m) the body topples at the ankles (measured, see README).
GAIN_TABLE = {
    "spine": 300.0,     # CMU lowerback/upperback 300
    "neck": 40.0,       # CMU head 40
    "shoulder": 120.0,  # CMU humerus 120
    "elbow": 90.0,      # CMU radius 90
    "hip": 300.0,       # CMU femur 200-300
    "knee": 800.0,      # CMU tibia 160, raised: the straight-knee stance buckles below ~550 (measured)
    "ankle": 800.0,     # CMU foot 50-120, raised (see above)
    "toes": 20.0,       # CMU toes 20
    "generic": 100.0,
}
GAINS_SOURCE = (
    "kp per joint kind from dm_control's CMU humanoid position actuators (V2020): "
    "spine 300, head 40, humerus 120, radius 90, femur 300, tibia 160 (raised to 800: with rest-pose "
    "targets the straight-knee stance buckled at 300 (fell at 3.6 s) and 500 (6.2 s), stood > 20 s at 600), "
    "foot 50-120 (ankle raised to 800 > m*g*h), toes 20; kv = 2*sqrt(kp); torques clamped to +-200 Nm; "
    "toes also carry a passive spring of 30 Nm/rad with damping 1 Nm*s/rad (paper)."
)
# Load-scaled gains (build_rigspec(gains="load")): the joint's load (Nm/rad) is the mass it
# holds x g x the distance from the joint to that mass's centre at rest. A joint on the path
# from the pelvis to a foot holds everything but its own subtree (the body standing on it);
# any other joint holds its subtree; joints of one kind in series (a spine) all hold what the
# lowest of them holds (a chain is as stiff as its weakest link). REFERENCE_LOAD is that load on the default humanoid's
# most loaded joint of each kind (measured, tests/test_gains.py re-measures it), so
# kp = GAIN_TABLE[kind] x load / REFERENCE_LOAD[kind] keeps the measured safety factor of the
# default humanoid's gains (ankle 1.26, knee 2.2, hip 2.7, spine 3.1, neck 4.5, shoulder 11,
# elbow 27) on a character of any size. Kinds without a reference use SAFETY_GENERIC. A leg
# joint that holds a gravity torque in the rest pose (a bent knee: Rigify's stand 4.5 cm
# forward) gets at least that torque / MAX_REST_SAG (measured on the generated Rigify rig:
# the knees at the load gain sagged, the COM crept back over its short heels and it fell at
# 3.2 s; 1.34x that gain fell at 5.6 s, 1.6x and 2x stood 20 s).
REFERENCE_LOAD = {"spine": 95.7, "neck": 8.92, "shoulder": 10.74, "elbow": 3.32, "hip": 110.0,
                  "knee": 358.9, "ankle": 634.1, "toes": 0.0700}
SAFETY_GENERIC = 10.0
KP_FLOOR = 1.0                 # Nm/rad: the least gain a load-scaled joint gets
GAIN_MODELS = ("table", "load")
TORQUE_LIMIT = 200.0           # Nm: the clamp, raised only where holding the load needs more:
HOLD_TILT = 0.3                # rad: ... the load tilted this far (m g l sin 0.3: the default's ankle 188 Nm)
MAX_REST_SAG = 0.005           # rad: a leg joint that holds a torque at rest (a bent knee) sags at most this

# Distal, light joints need armature to stay stable at dt = 0.005 (measured).
ARMATURE_TABLE = {"elbow": 0.1, "neck": 0.1, "toes": 0.1, "shoulder": 0.05, "ankle": 0.05}


def _relative(parent_pos, parent_rot, pos, rot):
    prot = np.asarray(parent_rot, float)
    local_pos = prot.T @ (np.asarray(pos, float) - np.asarray(parent_pos, float))
    local_rot = prot.T @ np.asarray(rot, float)
    return local_pos, local_rot


def _level_frame(rot: np.ndarray) -> np.ndarray:
    """World Z up, Y along the bone's heading (its direction projected on the floor)."""
    heading = rot[:, 1].copy()
    heading[2] = 0.0
    if np.linalg.norm(heading) < 1e-6:  # vertical bone: use its X for heading
        heading = np.cross(rot[:, 0], [0.0, 0.0, 1.0])
        heading = np.cross([0.0, 0.0, 1.0], heading)
    y = heading / np.linalg.norm(heading)
    z = np.array([0.0, 0.0, 1.0])
    return np.column_stack([np.cross(y, z), y, z])


def _level_box(verts_world: np.ndarray, pos: np.ndarray, rot: np.ndarray,
               floor_z: Optional[float] = None) -> Collider:
    """Foot and toe boxes: the bounding box in a level frame (world Z up, Y along
    the bone's heading), so the sole is flat on the floor whatever the bone's
    tilt; with ``floor_z`` (world), its bottom face is at that height. Returned
    in the bone frame."""
    level = _level_frame(rot)
    local = (verts_world - pos) @ level
    if floor_z is not None:
        local = np.vstack([local, [[local[0, 0], local[0, 1], floor_z - pos[2]]]])
    box = colliders_from_vertices(local, "box")
    to_bone = rot.T @ level
    return Collider("box", box.size, tuple(float(x) for x in to_bone @ np.asarray(box.pos)),
                    tuple(float(x) for x in mat_to_quat(to_bone)))


@dataclass
class _Sole:
    """One foot's sole: its height (world z) and the extra points its foot box must cover."""

    floor_z: float
    heel: np.ndarray             # (N, 3) world
    parent: Optional[str] = None  # the shin: its vertices below heel_z belong to the sole, not to its collider
    heel_z: float = -math.inf


# Two soles less than this apart in height (m) at rest are put on one level (the lower).
SOLE_LEVEL_TOLERANCE = 0.03


def _soles(bones: Sequence[BoneInput], roles: Roles) -> dict[str, _Sole]:
    """A flat sole under each foot, heel to toe tip (foot body name -> _Sole).

    The sole's height is the lowest vertex of the foot and its toes (so a foot never
    stands on its toe box alone), the two soles on one level when they are within
    SOLE_LEVEL_TOLERANCE. The heel: the foot's own vertices, its ``sole_points`` (a heel
    bone), and the vertices of the foot's parent (the shin) well below the ankle, which
    automatic weights often give to the shin.
    """
    by = {b.name: b for b in bones}
    soles: dict[str, _Sole] = {}
    for foot_name, toes_name in ((roles.left_foot, roles.left_toes), (roles.right_foot, roles.right_toes)):
        foot = by.get(foot_name)
        if foot is None:
            continue
        parts = [np.asarray(foot.vertices, float).reshape(-1, 3)]
        if toes_name != foot_name and toes_name in by:
            parts.append(np.asarray(by[toes_name].vertices, float).reshape(-1, 3))
        extra = np.asarray(foot.sole_points, float).reshape(-1, 3)
        low = np.concatenate(parts + [extra])
        if not len(low):
            continue
        floor_z = float(low[:, 2].min())
        heel = [extra]
        ankle_z = float(foot.pos[2])
        heel_z = ankle_z - 0.25 * (ankle_z - floor_z)
        parent = by.get(foot.parent) if foot.parent else None
        if parent is not None and len(parent.vertices) and ankle_z > floor_z:
            pv = np.asarray(parent.vertices, float).reshape(-1, 3)
            heel.append(pv[pv[:, 2] < heel_z])
        soles[foot_name] = _Sole(floor_z, np.concatenate(heel), parent.name if parent else None, heel_z)
    if len(soles) == 2:
        a, b = soles.values()
        if abs(a.floor_z - b.floor_z) < SOLE_LEVEL_TOLERANCE:
            for sole in soles.values():
                sole.floor_z = min(a.floor_z, b.floor_z)
    return soles


def _collider_volume(c: Collider) -> float:
    if c.type == "box":
        return 8.0 * c.size[0] * c.size[1] * c.size[2]
    r, h = c.size
    return math.pi * r * r * (2 * h) + 4.0 / 3.0 * math.pi * r ** 3


def build_rigspec(bones: Sequence[BoneInput], roles: Roles, *, name: str,
                  total_mass: Optional[float] = None, hand_site: Sequence[float] = (0, 0, 0),
                  notes: str = "", fallback_radius: float = 0.25, masses: str = "human",
                  gains: str = "table") -> RigSpec:
    """Turn world-space bones into a validated RigSpec.

    ``bones`` parent-first. A bone without vertices gets a capsule along its
    length with radius ``fallback_radius * length`` (documented fallback).
    Masses: bones with ``mass`` keep it; the rest share ``total_mass`` minus
    the given masses: ``masses="human"`` by Winter's segment table when the roles
    and tree make a humanoid (see anthropometry.py; otherwise by volume, and the
    notes say why), ``"volume"`` in proportion to collider volume (creatures).
    ``hand_site`` is in the right-hand body's frame. Gains: a DoF with ``kp`` keeps it; the
    others get ``gains="table"``, GAIN_TABLE by the bone's kind (the default humanoid's), or
    ``"load"``, scaled to the load the joint carries (see REFERENCE_LOAD; the torque limit rises
    above TORQUE_LIMIT only where the load is above the reference, and the notes say where).
    """
    if masses not in MASS_MODELS:
        raise RigError(f"unknown mass model {masses!r}; use one of {', '.join(MASS_MODELS)}")
    if gains not in GAIN_MODELS:
        raise RigError(f"unknown gain model {gains!r}; use one of {', '.join(GAIN_MODELS)}")
    scaled_dofs: list[tuple[str, str, str]] = []   # (body, dof, kind) whose kp comes from the load
    by_name = {}
    box_bodies = {getattr(roles, r) for r in BOX_ROLES}
    soles = _soles(bones, roles)
    sole_of, heel_cut = {}, {s.parent: s.heel_z for s in soles.values() if s.parent}
    for foot, toes in ((roles.left_foot, roles.left_toes), (roles.right_foot, roles.right_toes)):
        if foot in soles:
            sole_of[foot] = sole_of[toes] = soles[foot].floor_z
    bodies: list[Body] = []
    for bone in bones:
        if bone.name in by_name:
            raise RigError(f"body {bone.name!r}: duplicate body name")
        rot = np.asarray(bone.rot, float)
        if rot.shape != (3, 3) or not np.allclose(rot.T @ rot, np.eye(3), atol=1e-5):
            raise RigError(f"body {bone.name!r}: bone rotation is not orthonormal (scaled or sheared?)")
        if np.linalg.det(rot) < 0:
            raise RigError(f"body {bone.name!r}: bone frame is mirrored (negative scale)")
        if not bone.length > 1e-6:
            raise RigError(f"body {bone.name!r}: bone has zero or negative length ({bone.length!r})")
        if bone.parent is None:
            lpos, lrot = np.asarray(bone.pos, float), rot
        else:
            if bone.parent not in by_name:
                raise RigError(f"body {bone.name!r}: unknown parent {bone.parent!r} (or parent listed later)")
            p = by_name[bone.parent]
            lpos, lrot = _relative(p.pos, p.rot, bone.pos, rot)
        verts_world = np.asarray(bone.vertices, float).reshape(-1, 3)
        local = (verts_world - np.asarray(bone.pos, float)) @ rot  # world -> bone frame
        collider_local = local
        if bone.name in heel_cut and np.any(verts_world[:, 2] >= heel_cut[bone.name]):
            collider_local = local[verts_world[:, 2] >= heel_cut[bone.name]]   # its heel is in the foot's sole
        kind = "box" if bone.name in box_bodies else "capsule"
        if len(local):
            try:
                if kind == "box":
                    pts = verts_world
                    if bone.name in soles:   # the heel: footprint only, at sole height
                        heel = soles[bone.name].heel.copy()
                        heel[:, 2] = soles[bone.name].floor_z
                        pts = np.vstack([verts_world, heel])
                    collider = _level_box(pts, np.asarray(bone.pos, float), rot, sole_of.get(bone.name))
                else:
                    collider = colliders_from_vertices(trim_flesh(collider_local), kind)
            except RigError as exc:
                raise RigError(f"body {bone.name!r}: {exc}") from None
        else:
            r = max(fallback_radius * bone.length, 1e-3)
            if kind == "box":
                collider = Collider("box", (r, bone.length / 2, r), (0.0, bone.length / 2, 0.0))
            else:
                collider = colliders_from_vertices(
                    np.array([[-r, 0, -r], [r, bone.length, r]]), "capsule")
        mesh = None
        if bone.faces is not None and len(local):
            mesh = Mesh(vertices=[(round(x, 6), round(y, 6), round(z, 6)) for x, y, z in np.asarray(local).tolist()],
                        faces=[tuple(f) for f in np.asarray(bone.faces, dtype=np.int64).reshape(-1, 3).tolist()])
        dofs = []
        for d in bone.dofs:
            if d.kp is None and gains == "load":
                scaled_dofs.append((bone.name, d.name, bone.kind))
            kp = d.kp if d.kp is not None else GAIN_TABLE.get(bone.kind, GAIN_TABLE["generic"])
            arm = d.armature if d.armature is not None else ARMATURE_TABLE.get(bone.kind, 0.01)
            dofs.append(Dof(name=d.name, axis=tuple(float(a) for a in d.axis),
                            range=(float(d.range[0]), float(d.range[1])), kp=float(kp),
                            stiffness=d.stiffness, damping=d.damping, armature=float(arm)))
        body = Body(name=bone.name, parent=bone.parent, bone=bone.name,
                    pos=tuple(float(x) for x in lpos), quat=tuple(float(x) for x in mat_to_quat(lrot)),
                    length=float(bone.length), mass=float(bone.mass) if bone.mass else 0.0,
                    dofs=dofs, colliders=[collider], mesh=mesh)
        bodies.append(body)
        by_name[bone.name] = bone

    given = sum(b.mass for b in bodies)
    free = [b for b in bodies if b.mass == 0.0]
    if free:
        if total_mass is None:
            raise RigError("bodies without mass need total_mass")
        left = total_mass - given
        if left <= 0:
            raise RigError(f"total mass {total_mass} kg is not more than the given masses ({given} kg)")
        share = {b.name: _collider_volume(b.colliders[0]) for b in bodies}
        how = "masses by collider volume"
        if masses == "human":
            try:
                seg = human_segments([b.name for b in bones], [b.parent for b in bones],
                                     [b.pos for b in bones], [b.length for b in bones], roles)
                share = human_masses(seg, share, {b.name: b.length for b in bones}, total_mass)
                for b in free:        # Winter's centre along the bone; across it, the collider's
                    frac = segment_com_fraction(seg, b.name)
                    if frac is not None:
                        c = b.colliders[0].pos
                        b.com = (float(c[0]), float(frac * b.length), float(c[2]))
                how = f"masses: {MASS_SOURCE}" + (f" (no {', '.join(seg.missing)})" if seg.missing else "")
            except NotHumanoid as exc:
                how = f"masses by collider volume, not by the human table: {exc}"
        free_share = sum(share[b.name] for b in free)
        for b in free:
            b.mass = float(left * share[b.name] / free_share)
        notes = f"{notes} {how}.".strip()
    spec = RigSpec(name=name, bodies=bodies, roles=roles, hand_site=tuple(float(x) for x in hand_site),
                   gains_source=GAINS_SOURCE, notes=notes)
    if scaled_dofs:
        _scale_gains(spec, scaled_dofs)
    return spec.validate()


def _held(spec: RigSpec, gravity: float) -> dict[str, tuple[float, np.ndarray, np.ndarray, np.ndarray, bool]]:
    """Per non-root body: (mass its joint holds, that mass's centre, joint position, body
    rotation, on a foot's path) at rest, world frame. A body's centre is its ``com`` if given,
    else its first collider's centre (MuJoCo's, for one geom of uniform density)."""
    xpos, xquat = forward_kinematics(spec.bodies)
    world = {b.name: (xpos[i], quat_to_mat(xquat[i])) for i, b in enumerate(spec.bodies)}
    com = {b.name: world[b.name][0] + world[b.name][1] @ np.asarray(b.com if b.com is not None
                                                                    else b.colliders[0].pos, float)
           for b in spec.bodies}
    mass = {b.name: b.mass for b in spec.bodies}
    parent = {b.name: b.parent for b in spec.bodies}
    subtree: dict[str, list[str]] = {b.name: [b.name] for b in spec.bodies}
    for b in reversed(spec.bodies):
        if b.parent is not None:
            subtree[b.parent] += subtree[b.name]
    support = set()
    for foot in (spec.roles.left_foot, spec.roles.right_foot):
        cur = foot
        while cur is not None and cur != spec.roles.pelvis:
            support.add(cur)
            cur = parent[cur]
    total = sum(mass.values())
    centre = sum(mass[n] * com[n] for n in mass) / total
    out = {}
    for b in spec.bodies[1:]:
        m_sub = sum(mass[n] for n in subtree[b.name])
        c_sub = sum(mass[n] * com[n] for n in subtree[b.name]) / m_sub
        if b.name in support:
            m, c = total - m_sub, (total * centre - m_sub * c_sub) / (total - m_sub)
        else:
            m, c = m_sub, c_sub
        out[b.name] = (m, c, world[b.name][0], world[b.name][1], b.name in support)
    return out


def joint_loads(spec: RigSpec, gravity: float = 9.81) -> dict[str, float]:
    """The load (Nm/rad) on each non-root body's joint at rest: the mass it holds x g x the
    distance from the joint to that mass's centre (see REFERENCE_LOAD)."""
    return {n: float(m * gravity * np.linalg.norm(c - p)) for n, (m, c, p, _, _) in _held(spec, gravity).items()}


def rest_torques(spec: RigSpec, gravity: float = 9.81) -> dict[str, float]:
    """The gravity torque (Nm) about each DoF's axis that a leg joint (on a foot's path) holds
    in the rest pose standing on both feet (half of the mass above it each), e.g. a bent knee."""
    out, held = {}, _held(spec, gravity)
    for b in spec.bodies[1:]:
        m, c, p, rot, support = held[b.name]
        if not support:
            continue
        moment = np.cross(c - p, [0.0, 0.0, -m * gravity]) / 2.0
        for d in b.dofs:
            out[d.name] = float(abs(np.dot(moment, rot @ np.asarray(d.axis, float))))
    return out


def _scale_gains(spec: RigSpec, dofs: Sequence[tuple[str, str, str]]) -> None:
    """Set kp (and where needed the torque limit) of ``dofs`` from the joint loads."""
    loads = joint_loads(spec)
    sag_torque = rest_torques(spec)
    parent = {b.name: b.parent for b in spec.bodies}
    kind_of = {b: k for b, _, k in dofs}

    def series_load(body: str) -> float:
        """Joints of one kind in series (a spine, a neck and head, clavicle and shoulder) all hold
        what the lowest holds: the largest load among this joint's same-kind ancestors and itself,
        and its same-kind descendants."""
        best, cur = loads[body], parent[body]
        while cur is not None and kind_of.get(cur) == kind_of[body]:
            best, cur = max(best, loads[cur]), parent[cur]
        for other, k in kind_of.items():
            up = parent[other]
            while up is not None and kind_of.get(up) == k == kind_of[body]:
                if up == body:
                    best = max(best, loads[other])
                    break
                up = parent[up]
        return best

    raised = []
    for body_name, dof_name, kind in dofs:
        load = series_load(body_name)
        d = next(d for d in spec.body(body_name).dofs if d.name == dof_name)
        if kind in REFERENCE_LOAD:
            d.kp = max(KP_FLOOR, GAIN_TABLE[kind] * load / REFERENCE_LOAD[kind])
        else:
            d.kp = max(KP_FLOOR, SAFETY_GENERIC * load)
        held = sag_torque.get(dof_name, 0.0)
        d.kp = float(round(max(d.kp, held / MAX_REST_SAG), 3))
        needed = max(loads[body_name] * math.sin(HOLD_TILT), 2.0 * held)
        if needed > TORQUE_LIMIT:
            d.torque_limit = float(round(needed, 3))
            raised.append(f"{dof_name} {d.torque_limit:.0f} Nm")
    spec.gains_source = GAINS_SOURCE + LOAD_GAINS_SOURCE
    if raised:
        spec.notes = (f"{spec.notes} Torque limits raised above {TORQUE_LIMIT:g} Nm where holding the load "
                      f"tilted by {HOLD_TILT:g} rad (or twice the rest torque) needs more: {', '.join(raised)}.").strip()


LOAD_GAINS_SOURCE = (" Scaled to this character: kp = table kp x joint load / the default humanoid's load for the "
                     "kind (load = mass held x g x lever arm to its centre at rest; kinds without a reference: "
                     f"{SAFETY_GENERIC:g} x load), at least {KP_FLOOR:g} Nm/rad.")
