"""The rest pose held by PD alone: how long a character stands, and if it falls, why.

:func:`rest_pose_stand` is the short figure (seconds upright, drift, warnings) the demo prints;
:func:`check_rig` is the export report of any rig as plain data (:class:`RigCheck`): bodies,
DoFs, the mass table, the body pairs excluded because they overlap at rest, and "stands 20 s
under PD alone" or what fails first and why (colliders overlapping at rest, the centre of mass
outside the support polygon, MuJoCo warnings, or the joint that gives way first and whether
its actuator was at its torque limit).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Optional

import numpy as np

from ..rig.report import MassRow, mass_rows
from .mjcf import CompiledModel, SimSettings, compile_model, rest_overlaps
from .tasks import FALL_HEAD_DROP, fallen, size_of
GIVE_WAY_RAD = 0.2       # a joint has given way once it is this far (rad) from its rest angle
SATURATED = 0.98         # an actuator at this fraction of its torque limit is saturated


@dataclass
class _Run:
    """What one PD-alone run saw (internal)."""

    nstep: int
    timestep: float
    fall_step: Optional[int]
    diverged_step: Optional[int]
    max_com_drift: float
    warnings: dict
    com_exit_step: Optional[int]                 # first step the COM left the rest support polygon
    give_way: Optional[tuple[int, int, float, bool]]   # (step, dof index, error rad, saturated)


def _run(cm: CompiledModel, seconds: float, support: Optional[np.ndarray] = None) -> _Run:
    import mujoco

    m = cm.model
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    mujoco.mj_forward(m, d)
    head, com = cm.sensor["head_pos"], cm.sensor["com"]
    head0 = float(d.sensordata[head][2])
    drop = FALL_HEAD_DROP * size_of(head0)     # the fall rule scaled to the rig's size, as in training
    com0 = d.sensordata[com].copy()
    limits = np.abs(m.actuator_forcerange[:, 1])
    nstep = int(round(seconds / m.opt.timestep))
    fall = diverged = com_exit = None
    give_way = None
    drift = 0.0
    for i in range(nstep):
        mujoco.mj_step(m, d)
        if not np.all(np.isfinite(d.qpos)):
            diverged = i + 1
            break
        c = d.sensordata[com]
        drift = max(drift, float(np.linalg.norm(c[:2] - com0[:2])))
        if support is not None and com_exit is None and polygon_margin(support, c[:2]) < 0:
            com_exit = i + 1
        if give_way is None:
            err = np.abs(d.qpos[cm.dof_qpos] - cm.home_qpos[cm.dof_qpos])
            j = int(np.argmax(err))
            if err[j] > GIVE_WAY_RAD:
                give_way = (i + 1, j, float(err[j]), bool(abs(d.actuator_force[j]) >= SATURATED * limits[j]))
        if fall is None and fallen(d.sensordata[head][2], head0, drop):
            fall = i + 1
    warnings = {mujoco.mjtWarning(k).name: int(w.number) for k, w in enumerate(d.warning) if w.number}
    return _Run(nstep, float(m.opt.timestep), fall, diverged, drift, warnings, com_exit, give_way)


def rest_pose_stand(cm: CompiledModel, seconds: float = 20.0) -> dict:
    """Simulate the home pose with PD targets at the rest angles and no controller.

    Returns seconds upright (head above rest height - FALL_HEAD_DROP x the rig's size), the
    largest centre-of-mass drift (m), MuJoCo's warning counts and step count.
    """
    r = _run(cm, seconds)
    end = r.fall_step if r.fall_step is not None else r.nstep
    return {
        "simulated_s": r.nstep * r.timestep,
        "upright_s": round(end * r.timestep, 3),
        "fell": r.fall_step is not None,
        "max_com_drift_m": round(r.max_com_drift, 4),
        "warnings": r.warnings,
        "steps": r.nstep,
    }


# ------------------------------------------------------------------ support polygon
def convex_hull(points: np.ndarray) -> np.ndarray:
    """2-D convex hull (counter-clockwise, no repeated first point) of (N, 2) points."""
    pts = sorted({(round(float(x), 9), round(float(y), 9)) for x, y in np.asarray(points)[:, :2]})
    if len(pts) < 3:
        return np.array(pts, float).reshape(-1, 2)

    def half(seq):
        out = []
        for p in seq:
            while len(out) >= 2 and ((out[-1][0] - out[-2][0]) * (p[1] - out[-2][1])
                                     - (out[-1][1] - out[-2][1]) * (p[0] - out[-2][0])) <= 0:
                out.pop()
            out.append(p)
        return out

    lower, upper = half(pts), half(reversed(pts))
    return np.array(lower[:-1] + upper[:-1], float)


def polygon_margin(hull: np.ndarray, p: np.ndarray) -> float:
    """Signed distance (m) from point ``p`` to the edge of a convex CCW polygon: > 0 inside."""
    if len(hull) < 3:
        return -math.inf
    margin = math.inf
    for a, b in zip(hull, np.roll(hull, -1, axis=0)):
        e = b - a
        n = np.array([-e[1], e[0]]) / np.linalg.norm(e)     # inward normal of a CCW edge
        margin = min(margin, float(np.dot(p - a, n)))
    return margin


def polygon_reach(hull: np.ndarray, p: np.ndarray, direction: np.ndarray) -> float:
    """How far (m) from ``p`` (inside a convex CCW polygon) the polygon's edge is along ``direction``."""
    u = np.asarray(direction, float) / np.linalg.norm(direction)
    best = math.inf
    for a, b in zip(hull, np.roll(hull, -1, axis=0)):
        e = b - a
        n = np.array([-e[1], e[0]]) / np.linalg.norm(e)     # inward normal
        toward = -float(np.dot(u, n))                      # > 0: moving along u approaches this edge
        if toward > 1e-12:
            best = min(best, float(np.dot(p - a, n)) / toward)
    return best


def rest_support(cm: CompiledModel) -> tuple[np.ndarray, np.ndarray]:
    """(support polygon at rest (CCW hull of the floor-level collider points, xy), centre of mass (xyz))."""
    m, d = _at_rest(cm)
    return _hull(m, d), d.sensordata[cm.sensor["com"]].copy()


def _at_rest(cm: CompiledModel):
    """(model, data at the home keyframe, forward-computed)."""
    import mujoco

    m = cm.model
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    mujoco.mj_forward(m, d)
    return m, d


def _hull(m, d) -> np.ndarray:
    support = _support_points(m, d)
    return convex_hull(np.array(support)) if support else np.zeros((0, 2))


# ------------------------------------------------------------------ the report
@dataclass
class ExcludedPair:
    body1: str
    body2: str
    distance_m: float  # at rest; < 0: the colliders overlap


@dataclass
class RigCheck:
    """The PD-alone check of a rig, as plain data (``to_dict()`` for JSON; ``summary`` for people).

    ``stands``: upright for ``seconds``, no MuJoCo warning, and no two bodies in contact in the
    home keyframe (a contact at rest pushes the bodies apart from t = 0). Otherwise ``failure`` says what
    fails first (``"overlapping colliders"``, ``"centre of mass outside the support polygon"``,
    ``"unstable simulation"``, ``"a joint gives way"``, ``"falls"``) and ``cause`` the details.
    """

    rig: str
    bodies: int
    dofs: int
    total_mass_kg: float
    masses: list[MassRow]             # rig.report's mass table (with Winter's segments)
    excluded_pairs: list[ExcludedPair]
    seconds: float
    upright_s: float
    stands: bool
    max_com_drift_m: float
    com_margin_m: Optional[float]       # at rest: distance of the COM inside the support polygon (None: no polygon)
    warnings: dict = field(default_factory=dict)
    failure: Optional[str] = None
    cause: Optional[str] = None
    notes: str = ""

    @property
    def summary(self) -> str:
        if self.stands:
            return f"stands {self.seconds:g} s under PD alone"
        return f"does not stand under PD alone ({self.failure}, upright {self.upright_s:g} s): {self.cause}"

    def to_dict(self) -> dict:
        return {**asdict(self), "summary": self.summary}

    def text(self) -> str:
        """The report as lines of text (the CLI prints it)."""
        lines = [f"rig {self.rig}: {self.bodies} bodies, {self.dofs} DoFs, {self.total_mass_kg:.1f} kg",
                 "masses:"]
        for row in self.masses:
            lines.append(f"  {row.body:24s} {row.segment:18s} {row.mass:7.2f} kg {100 * row.share:5.1f} %")
        if self.excluded_pairs:
            lines.append("not colliding (overlap or nearly touch at rest):")
            lines += [f"  {p.body1} - {p.body2} ({1000 * p.distance_m:+.1f} mm)" for p in self.excluded_pairs]
        else:
            lines.append("no body pairs overlap at rest")
        if self.com_margin_m is None:
            lines.append("no support polygon at rest: fewer than three collider points at the floor")
        else:
            lines.append(f"centre of mass {100 * self.com_margin_m:+.1f} cm inside the support polygon at rest")
        lines.append(self.summary)
        return "\n".join(lines)


SUPPORT_TOL = 0.002   # m: a collider point this close to the floor at rest supports the body


def _support_points(m, d) -> list[np.ndarray]:
    """Floor-level points (xy) of the character's colliders at rest: box corners, sphere and
    capsule bottoms within SUPPORT_TOL of the floor (z = 0), whether or not MuJoCo has made a
    contact there yet (a sole 1e-17 m above the floor has none at t = 0)."""
    import mujoco

    pts = []
    signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    for g in range(m.ngeom):
        if m.geom_bodyid[g] == 0 or m.geom_group[g] != 3:       # collider class only
            continue
        pos, mat, size = d.geom_xpos[g], d.geom_xmat[g].reshape(3, 3), m.geom_size[g]
        if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
            cand = pos + (signs * size) @ mat.T
        elif m.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE:
            cand = (pos - [0.0, 0.0, size[0]])[None]
        elif m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE:
            cand = pos + np.array([[0, 0, -size[1]], [0, 0, size[1]]]) @ mat.T - [0.0, 0.0, size[0]]
        else:
            continue
        pts += [c[:2] for c in cand if c[2] < SUPPORT_TOL]
    return pts


def _rest_state(cm: CompiledModel):
    """At home: character-character contacts (body pairs), the support polygon, COM xy."""
    m, d = _at_rest(cm)
    touching = set()
    for c in d.contact[:d.ncon]:
        b1, b2 = int(m.geom_bodyid[c.geom1]), int(m.geom_bodyid[c.geom2])
        if b1 and b2:
            touching.add(tuple(sorted((m.body(b1).name, m.body(b2).name))))
    return sorted(touching), _hull(m, d), d.sensordata[cm.sensor["com"]][:2].copy()


def check_rig(spec, seconds: float = 20.0, settings: Optional[SimSettings] = None,
              cm: Optional[CompiledModel] = None) -> RigCheck:
    """Build the rig's model, hold its rest pose by PD alone for ``seconds`` and say what happened."""
    cm = cm or compile_model(spec, settings)
    excluded = [ExcludedPair(o.body1, o.body2, o.distance) for o in rest_overlaps(spec, cm.settings)]
    touching, hull, com_xy = _rest_state(cm)
    margin = polygon_margin(hull, com_xy)
    run = _run(cm, seconds, support=hull if len(hull) >= 3 else None)
    end = run.fall_step or run.diverged_step or run.nstep
    upright = round(end * run.timestep, 3)
    stands = run.fall_step is None and run.diverged_step is None and not run.warnings and not touching
    failure = cause = None
    dof_names = spec.dof_names
    if touching:
        failure = "overlapping colliders"
        cause = "bodies in contact at rest push apart from t = 0: " + ", ".join(f"{a} - {b}" for a, b in touching)
        if run.fall_step is None and run.diverged_step is None:
            cause += " (it stays upright, pushed)"
    elif not stands and len(hull) < 3:
        failure = "no support polygon"
        cause = "at rest fewer than three collider points touch the floor (the feet do not stand flat)"
    elif not stands and margin < 0:
        failure = "centre of mass outside the support polygon"
        cause = (f"at rest the centre of mass is {100 * -margin:.1f} cm outside the polygon of the foot contacts "
                 f"(the feet do not reach under the body)")
    elif run.warnings or run.diverged_step is not None:
        failure = "unstable simulation"
        cause = f"MuJoCo warnings {run.warnings or 'none'}" + (
            f", non-finite state at {run.diverged_step * run.timestep:.2f} s" if run.diverged_step else "")
    elif not stands:
        if run.give_way is not None and run.give_way[0] <= end:   # it gave way before the fall
            step, j, err, saturated = run.give_way
            why = (f"its actuator was at the torque limit ({spec.dofs[j][1].torque_limit:g} Nm): the joint needs "
                   f"a higher limit") if saturated else "its gain is too low for the load it holds"
            failure = "a joint gives way"
            cause = (f"joint {dof_names[j]!r} is the first to leave its rest angle by more than "
                     f"{GIVE_WAY_RAD:g} rad (at {step * run.timestep:.2f} s); {why}")
        else:
            failure = "falls"
            cause = (f"it topples as a whole: no joint leaves its rest angle by {GIVE_WAY_RAD:g} rad first, and the "
                     f"centre of mass was only {100 * margin:.1f} cm inside the support polygon at rest (small "
                     f"drifts of stiff but not rigid joints carry it over the edge of the feet)")
        if run.com_exit_step is not None:
            cause += f"; the centre of mass left the support polygon at {run.com_exit_step * run.timestep:.2f} s"
    return RigCheck(rig=spec.name, bodies=len(spec.bodies), dofs=len(spec.dofs),
                    total_mass_kg=round(spec.total_mass, 4), masses=mass_rows(spec), excluded_pairs=excluded,
                    seconds=float(seconds), upright_s=upright, stands=stands,
                    max_com_drift_m=round(run.max_com_drift, 4),
                    com_margin_m=round(margin, 4) if len(hull) >= 3 else None,
                    warnings=run.warnings, failure=failure, cause=cause, notes=spec.notes)
