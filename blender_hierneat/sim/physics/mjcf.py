"""RigSpec -> MJCF (MuJoCo XML), and the compiled model with its named parts.

The model has a floor, a free root joint, one hinge per DoF (a ball joint is
three orthogonal hinges), one ``position`` actuator per DoF (kp, kv,
forcerange = +-torque limit, ctrlrange = the joint range), passive
spring-dampers where the rig has them (toes), no collisions between parent and
child nor between bodies whose colliders overlap or nearly touch at rest
(:func:`rest_overlaps`, measured by MuJoCo on the home keyframe), the sensors the
controller reads, and a ``home`` keyframe with the rest pose standing on the floor.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from ..rig.spec import RigSpec

SENSOR_NAMES = (
    "pelvis_quat", "pelvis_angvel", "pelvis_pos",
    "com", "com_vel",
    "left_foot_pos", "right_foot_pos", "left_toes_pos", "right_toes_pos",
    "left_foot_touch", "right_foot_touch", "left_toes_touch", "right_toes_touch",
    "hand_pos", "shoulder_pos", "head_pos",
)


# What settings added later meant before they existed (files that lack them are read this way).
LEGACY_SIM_SETTINGS = {"cone": "pyramidal", "sole_contacts": "boxes"}


@dataclass(frozen=True)
class SimSettings:
    """Physics settings. Chosen by measurement (README): implicitfast at 5 ms
    stands stably; Euler jitters; implicit diverged in some random-target runs."""

    timestep: float = 0.005
    integrator: str = "implicitfast"
    control_hz: float = 50.0
    friction: float = 1.0
    iterations: int = 20
    # Contact cost (measured, docs/training.md): an elliptic friction cone has 3 constraint rows
    # a contact where the pyramid has 4; the soles touch the floor at "points" (one small sphere
    # per distinct bottom corner of the feet and toes boxes: the toes' back corners are the feet's
    # front corners, so 12 contacts instead of 16 with the same support polygon) or as "boxes".
    cone: str = "elliptic"
    sole_contacts: str = "points"

    @property
    def substeps(self) -> int:
        """Physics steps per control step."""
        n = round(1.0 / (self.control_hz * self.timestep))
        if n < 1 or abs(n * self.control_hz * self.timestep - 1.0) > 1e-9:
            raise ValueError(f"control rate {self.control_hz} Hz is not a whole number of "
                             f"{self.timestep} s steps")
        return n

    def to_dict(self) -> dict:
        return {"timestep": self.timestep, "integrator": self.integrator, "control_hz": self.control_hz,
                "friction": self.friction, "iterations": self.iterations, "cone": self.cone,
                "sole_contacts": self.sole_contacts}

    @classmethod
    def from_dict(cls, d: dict) -> "SimSettings":
        # a file written before a setting existed ran with that setting's old value
        d = {**LEGACY_SIM_SETTINGS, **d}
        s = cls(**{k: d[k] for k in cls.__dataclass_fields__ if k in d})
        if s.integrator not in ("implicitfast", "implicit", "Euler", "RK4"):
            raise ValueError(f"unknown integrator {s.integrator!r}")
        if s.cone not in ("elliptic", "pyramidal"):
            raise ValueError(f"unknown friction cone {s.cone!r} (elliptic or pyramidal)")
        if s.sole_contacts not in ("points", "boxes"):
            raise ValueError(f"unknown sole_contacts {s.sole_contacts!r} (points or boxes)")
        if not (0 < s.timestep <= 0.05):
            raise ValueError(f"timestep {s.timestep!r} s is out of range (0, 0.05]")
        s.substeps  # noqa: B018 - validates the control rate
        return s


def _fmt(values) -> str:
    return " ".join(f"{float(v):.9g}" for v in values)


def _sub(parent: ET.Element, tag: str, **attrs) -> ET.Element:
    el = ET.SubElement(parent, tag)
    for k, v in attrs.items():
        if v is None:
            continue
        el.set(k.rstrip("_"), v if isinstance(v, str) else _fmt(np.atleast_1d(v)))
    return el


def _collider_z_extent(spec: RigSpec, settings: SimSettings) -> tuple[float, float]:
    """Lowest and highest z of any collider at the rest pose as the spec places the root."""
    import mujoco

    model = mujoco.MjModel.from_xml_string(_build(spec, settings, root_z_offset=0.0, with_meshes=False))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    lowest, highest = math.inf, -math.inf
    for g in range(model.ngeom):
        if model.geom_bodyid[g] == 0:
            continue
        pos, mat, size = data.geom_xpos[g], data.geom_xmat[g].reshape(3, 3), model.geom_size[g]
        if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
            corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * size
            z = (pos + corners @ mat.T)[:, 2]
            lo, hi = z.min(), z.max()
        elif model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE:
            ends = np.array([[0, 0, -size[1]], [0, 0, size[1]]])
            z = (pos + ends @ mat.T)[:, 2]
            lo, hi = z.min() - size[0], z.max() + size[0]
        else:
            continue
        lowest, highest = min(lowest, float(lo)), max(highest, float(hi))
    return lowest, highest


# Two bodies (not parent and child) whose colliders are closer than this at rest, per metre of
# the character's height, never collide: 5 mm at 1.75 m. A gap that small is a modelling
# artefact (bounding-box capsules of neighbouring mesh parts), and a contact active at t = 0
# pushes the bodies apart against the PD targets (thighs, clavicle vs spine: the rig falls).
REST_GAP_PER_METRE = 0.005 / 1.75


@dataclass(frozen=True)
class RestOverlap:
    """A pair of bodies whose colliders overlap (distance < 0) or nearly touch at rest (m)."""

    body1: str
    body2: str
    distance: float


def rest_overlaps(spec: RigSpec, settings: Optional[SimSettings] = None) -> list[RestOverlap]:
    """Every pair of bodies, other than parent and child, whose colliders are closer than
    ``REST_GAP_PER_METRE`` x the character's height in the home keyframe, measured by MuJoCo
    (``mj_geomDistance`` on the compiled rest pose). Pairs in body order; these are the pairs
    :func:`build_mjcf` excludes from collision."""
    import mujoco

    settings = settings or SimSettings()
    lowest, highest = _collider_z_extent(spec, settings)
    gap = REST_GAP_PER_METRE * (highest - lowest)
    model = mujoco.MjModel.from_xml_string(_build(spec, settings, root_z_offset=-lowest, with_meshes=False))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    mujoco.mj_forward(model, data)
    excluded = {(int(sig) >> 16, int(sig) & 0xFFFF) for sig in model.exclude_signature}
    geoms = [g for g in range(model.ngeom)
             if model.geom_bodyid[g] > 0 and (model.geom_contype[g] or model.geom_conaffinity[g])]
    closest: dict[tuple[int, int], float] = {}
    for i, g1 in enumerate(geoms):
        for g2 in geoms[i + 1:]:
            b1, b2 = sorted((int(model.geom_bodyid[g1]), int(model.geom_bodyid[g2])))
            if b1 == b2 or (b1, b2) in excluded:
                continue
            dist = float(mujoco.mj_geomDistance(model, data, g1, g2, gap, None))
            if dist < gap:
                closest[(b1, b2)] = min(dist, closest.get((b1, b2), math.inf))
    return [RestOverlap(model.body(b1).name, model.body(b2).name, round(dist, 6))
            for (b1, b2), dist in sorted(closest.items())]


def build_mjcf(spec: RigSpec, settings: Optional[SimSettings] = None, *, with_meshes: bool = True) -> str:
    """The MJCF XML text for a rig, its rest pose standing on the floor."""
    settings = settings or SimSettings()
    offset = -_collider_z_extent(spec, settings)[0]
    overlaps = rest_overlaps(spec, settings)
    soles = sole_points(spec, settings) if settings.sole_contacts == "points" else {}
    return _build(spec, settings, root_z_offset=offset, with_meshes=with_meshes,
                  exclude=[(o.body1, o.body2) for o in overlaps], soles=soles)


# Collision bits. Floor: contype FLOOR, conaffinity 0. A collider: contype BODY, conaffinity
# BODY | FLOOR, except the sole boxes when the soles touch at points (conaffinity BODY: they still
# meet other bodies). A sole point is in no bit (out of the broad phase): an explicit <pair> with
# the floor, with the geoms' contact parameters (measured 5 % cheaper a step than bits).
BIT_BODY, BIT_FLOOR = 1, 2
SOLE_POINT_RADIUS = 0.005   # m; the sphere's lowest point is the box corner
SHARED_CORNER_TOL = 0.002   # m; corners of two sole boxes closer than this are one point (on the first)


def _sole_bodies(spec: RigSpec) -> list[str]:
    r = spec.roles
    return [b for b in (r.left_foot, r.right_foot, r.left_toes, r.right_toes) if b]


def sole_points(spec: RigSpec, settings: Optional[SimSettings] = None) -> dict[str, list[tuple]]:
    """Per sole body (feet, then toes) whose first collider is a box: the centres (body frame, m) of
    small spheres at the distinct bottom corners of the box in the home keyframe, where the soles
    meet the floor. A corner shared with an earlier sole box (a toes box's back edge on its foot's
    front edge) is kept once, on the earlier body, so the support polygon is that of the boxes."""
    import mujoco

    settings = settings or SimSettings()
    model = mujoco.MjModel.from_xml_string(_build(spec, settings, root_z_offset=0.0, with_meshes=False))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    taken: list[np.ndarray] = []
    out: dict[str, list[tuple]] = {}
    for name in _sole_bodies(spec):
        bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
        g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"{name}_col0")
        if g < 0 or model.geom_type[g] != mujoco.mjtGeom.mjGEOM_BOX:
            continue
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * model.geom_size[g]
        world = data.geom_xpos[g] + corners @ data.geom_xmat[g].reshape(3, 3).T
        bottom = world[np.argsort(world[:, 2], kind="stable")[:4]]
        bmat = data.xmat[bid].reshape(3, 3)
        pts = []
        for c in bottom:
            if any(np.linalg.norm(c - t) < SHARED_CORNER_TOL for t in taken):
                continue
            taken.append(c)
            centre = (c + np.array([0.0, 0.0, SOLE_POINT_RADIUS]) - data.xpos[bid]) @ bmat
            pts.append(tuple(round(float(v), 9) for v in centre))
        out[name] = pts
    return out


def _collider_inertia(c, mass: float) -> list[float]:
    """The inertia (ixx iyy izz ixy ixz iyz, body frame, about the collider's centre) of a
    uniform box or capsule collider of ``mass``: a body with a table centre of mass (Body.com)
    keeps its shape's inertia, placed at that centre."""
    from ..util.geometry import quat_to_mat

    if c.type == "box":
        a, b2, c2 = (2.0 * np.asarray(c.size, float)) ** 2
        diag = mass / 12.0 * np.array([b2 + c2, a + c2, a + b2])
    else:
        r, h = c.size
        v_cyl, v_sph = math.pi * r * r * 2 * h, 4.0 / 3.0 * math.pi * r ** 3
        m_cyl, m_sph = mass * v_cyl / (v_cyl + v_sph), mass * v_sph / (v_cyl + v_sph)
        axial = m_cyl * r * r / 2 + m_sph * 2 * r * r / 5
        across = m_cyl * (r * r / 4 + (2 * h) ** 2 / 12) + m_sph * (2 * r * r / 5 + h * h + 0.75 * h * r)
        diag = np.array([across, across, axial])
    rot = quat_to_mat(c.quat)
    full = rot @ np.diag(diag) @ rot.T
    return [full[0, 0], full[1, 1], full[2, 2], full[0, 1], full[0, 2], full[1, 2]]


def _build(spec: RigSpec, settings: SimSettings, *, root_z_offset: float, with_meshes: bool,
           exclude: Sequence[tuple[str, str]] = (), soles: Optional[dict] = None) -> str:
    roles = spec.roles
    root = ET.Element("mujoco", model=spec.name)
    _sub(root, "compiler", angle="radian", autolimits="true", inertiagrouprange="3 3")
    _sub(root, "option", timestep=settings.timestep, integrator=settings.integrator,
         iterations=str(settings.iterations), cone=None if settings.cone == "pyramidal" else settings.cone)
    default = _sub(root, "default")
    _sub(default, "geom", friction=(settings.friction, 0.005, 0.0001), condim="3", solref="0.01 1")
    visual = _sub(default, "default", class_="visual")
    _sub(visual, "geom", contype="0", conaffinity="0", group="1", mass="0", rgba="0.85 0.8 0.7 1")
    collider_cls = _sub(default, "default", class_="collider")
    soles = soles or {}
    # (MuJoCo's defaults where the bits change nothing: a model as written before they existed)
    bits = settings.sole_contacts == "points"
    _sub(collider_cls, "geom", group="3", rgba="0.3 0.5 0.8 0.35", contype=str(BIT_BODY) if bits else None,
         conaffinity=str(BIT_BODY | BIT_FLOOR) if bits else None)

    asset = _sub(root, "asset")
    _sub(asset, "texture", name="grid", type="2d", builtin="checker", width="256", height="256",
         rgb1="0.25 0.27 0.3", rgb2="0.35 0.37 0.4")
    _sub(asset, "material", name="grid", texture="grid", texrepeat="8 8", reflectance="0.1")
    if with_meshes:
        for b in spec.bodies:
            if b.mesh is not None and b.mesh.faces:
                _sub(asset, "mesh", name=f"{b.name}_mesh", inertia="shell",
                     vertex=_fmt(np.asarray(b.mesh.vertices).ravel()),
                     face=" ".join(str(int(i)) for i in np.asarray(b.mesh.faces).ravel()))

    world = _sub(root, "worldbody")
    _sub(world, "light", pos="0 -2 4", dir="0 0.5 -1", directional="true")
    _sub(world, "geom", name="floor", type="plane", size="20 20 0.1", material="grid",
         contype=str(BIT_FLOOR) if bits else None, conaffinity="0" if bits else None)

    elements: dict[str, ET.Element] = {}
    for b in spec.bodies:
        parent_el = world if b.parent is None else elements[b.parent]
        pos = np.array(b.pos, float)
        if b.parent is None:
            pos[2] += root_z_offset
        el = _sub(parent_el, "body", name=b.name, pos=pos, quat=b.quat)
        elements[b.name] = el
        if b.parent is None:
            _sub(el, "freejoint", name="root")
        for d in b.dofs:
            _sub(el, "joint", name=d.name, type="hinge", axis=d.axis, range=d.range,
                 armature=d.armature, damping=d.damping if d.damping else None,
                 stiffness=d.stiffness if d.stiffness else None, springref="0" if d.stiffness else None)
        if b.com is not None:
            _sub(el, "inertial", pos=b.com, mass=b.mass, fullinertia=_collider_inertia(b.colliders[0], b.mass))
        for i, c in enumerate(b.colliders):
            _sub(el, "geom", name=f"{b.name}_col{i}", class_="collider", type=c.type, size=c.size,
                 pos=c.pos, quat=c.quat, mass=b.mass / len(b.colliders),
                 conaffinity=str(BIT_BODY) if (i == 0 and b.name in soles) else None)
        for i, centre in enumerate(soles.get(b.name, ())):
            _sub(el, "geom", name=f"{b.name}_sole{i}", class_="collider", type="sphere", size=SOLE_POINT_RADIUS,
                 pos=centre, mass="0", contype="0", conaffinity="0")
        if with_meshes and b.mesh is not None and b.mesh.faces:
            _sub(el, "geom", name=f"{b.name}_vis", class_="visual", type="mesh", mesh=f"{b.name}_mesh")
        if b.name in (roles.left_foot, roles.right_foot, roles.left_toes, roles.right_toes):
            c = b.colliders[0]
            size = np.array(c.size) + 0.005
            _sub(el, "site", name=f"{b.name}_sole", type="box", size=size, pos=c.pos, quat=c.quat,
                 rgba="0 0 0 0", group="4")
        if b.name == roles.right_hand:
            _sub(el, "site", name="hand", pos=spec.hand_site, size="0.02", rgba="1 0.3 0.2 1")
    target = _sub(world, "body", name="reach_target", mocap="true", pos="0 -0.5 1.2")
    _sub(target, "geom", name="reach_target", type="sphere", size="0.03", contype="0", conaffinity="0",
         rgba="0.2 0.9 0.3 0.6", group="2")

    contact = _sub(root, "contact")
    for b in spec.bodies:
        if b.parent is not None:
            _sub(contact, "exclude", body1=b.parent, body2=b.name)
    for body1, body2 in exclude:  # named, so the model lists what rest_overlaps() found
        _sub(contact, "exclude", name=f"rest_overlap:{body1}:{body2}", body1=body1, body2=body2)
    for name, centres in soles.items():
        for i in range(len(centres)):
            _sub(contact, "pair", geom1="floor", geom2=f"{name}_sole{i}", condim="3", solref="0.01 1",
                 friction=(settings.friction, settings.friction, 0.005, 0.0001, 0.0001))

    act = _sub(root, "actuator")
    for _, d in spec.dofs:
        _sub(act, "position", name=d.name, joint=d.name, kp=d.kp, kv=d.kv_value,
             ctrlrange=d.range, forcerange=(-d.torque_limit, d.torque_limit))

    sens = _sub(root, "sensor")
    pel = roles.pelvis
    _sub(sens, "framequat", name="pelvis_quat", objtype="xbody", objname=pel)
    _sub(sens, "frameangvel", name="pelvis_angvel", objtype="xbody", objname=pel)
    _sub(sens, "framepos", name="pelvis_pos", objtype="xbody", objname=pel)
    _sub(sens, "subtreecom", name="com", body=pel)
    _sub(sens, "subtreelinvel", name="com_vel", body=pel)
    for role in ("left_foot", "right_foot", "left_toes", "right_toes"):
        _sub(sens, "framepos", name=f"{role}_pos", objtype="xbody", objname=getattr(roles, role))
    for role in ("left_foot", "right_foot", "left_toes", "right_toes"):
        _sub(sens, "touch", name=f"{role}_touch", site=f"{getattr(roles, role)}_sole")
    _sub(sens, "framepos", name="hand_pos", objtype="site", objname="hand")
    _sub(sens, "framepos", name="shoulder_pos", objtype="xbody", objname=roles.right_shoulder)
    _sub(sens, "framepos", name="head_pos", objtype="xbody", objname=roles.head)

    root_body = spec.bodies[0]
    qpos = [root_body.pos[0], root_body.pos[1], root_body.pos[2] + root_z_offset, *root_body.quat]
    qpos += [0.0] * len(spec.dofs)
    key = _sub(root, "keyframe")
    _sub(key, "key", name="home", qpos=qpos, ctrl=[0.0] * len(spec.dofs))
    ET.indent(root)
    return ET.tostring(root, encoding="unicode") + "\n"


@dataclass
class CompiledModel:
    """A compiled MuJoCo model and the indices the tasks read.

    ``sensor[name]`` is a slice into ``data.sensordata``; ``dof_qpos``/``dof_qvel``
    index the hinge DoFs in actuator order.
    """

    spec: RigSpec
    settings: SimSettings
    xml: str
    model: "object"
    sensor: dict
    dof_qpos: np.ndarray
    dof_qvel: np.ndarray
    pelvis_body: int
    home_qpos: np.ndarray
    home_qvel: np.ndarray
    ctrl_lo: np.ndarray
    ctrl_hi: np.ndarray
    rest_sensor: np.ndarray

    @property
    def nu(self) -> int:
        return int(self.model.nu)


def compile_model(spec: RigSpec, settings: Optional[SimSettings] = None, xml: Optional[str] = None) -> CompiledModel:
    """Build (or take) the MJCF and compile it; index its sensors and DoFs."""
    import mujoco

    settings = settings or SimSettings()
    xml = xml if xml is not None else build_mjcf(spec, settings)
    model = mujoco.MjModel.from_xml_string(xml)
    sensor = {}
    for name in SENSOR_NAMES:
        sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, name)
        adr, dim = int(model.sensor_adr[sid]), int(model.sensor_dim[sid])
        sensor[name] = slice(adr, adr + dim)
    jids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in spec.dof_names]
    key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "home")
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, key)
    mujoco.mj_forward(model, data)
    return CompiledModel(
        spec=spec, settings=settings, xml=xml, model=model, sensor=sensor,
        dof_qpos=np.array([model.jnt_qposadr[j] for j in jids]),
        dof_qvel=np.array([model.jnt_dofadr[j] for j in jids]),
        pelvis_body=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, spec.roles.pelvis),
        home_qpos=model.key_qpos[key].copy(), home_qvel=np.zeros(model.nv),
        ctrl_lo=model.actuator_ctrlrange[:, 0].copy(), ctrl_hi=model.actuator_ctrlrange[:, 1].copy(),
        rest_sensor=data.sensordata.copy(),
    )
