"""The export report: what became of an armature (bodies, DoFs, merged bones, masses) and
whether the rest pose stands under PD alone.

Plain data, shown by the panel (``ops/report_panel.py``), the CLI (``report``) and the headless
script. The PD-alone check is run by :func:`blender_hierneat.sim.physics.report.export_report`
(this module is below physics and only formats its result).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from typing import Any, Optional

import numpy as np

from .spec import MergedBone, RigSpec

REPORT_FORMAT = "hierneat-rig-report/1"


@dataclass
class MassRow:
    """One body's mass (kg), its share of the total (0-1), and its segment of Winter's table
    (``"thigh/left"``; empty when the rig is no humanoid)."""

    body: str
    mass: float
    share: float
    segment: str = ""


def mass_rows(spec: RigSpec) -> list[MassRow]:
    """The mass table of ``spec``: one row per body, in body order."""
    from .anthropometry import NotHumanoid, spec_segments

    try:
        seg = spec_segments(spec).segment
    except NotHumanoid:
        seg = {}
    total = spec.total_mass
    return [MassRow(b.name, float(b.mass), float(b.mass / total) if total else 0.0, seg.get(b.name, ""))
            for b in spec.bodies]


@dataclass
class RigReport:
    name: str
    bodies: int
    dofs: int
    total_mass: float
    height: float                                   # m, floor to the top of the highest body
    masses: list[MassRow]
    merged: list[MergedBone] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    pd_check: Optional[dict] = None                 # the PD-alone check's result as plain data
    mass_source: str = ""

    def to_json(self) -> str:
        return json.dumps({"format": REPORT_FORMAT, **asdict(self)}, allow_nan=False)

    @classmethod
    def from_json(cls, text: str) -> "RigReport":
        d = json.loads(text)
        if d.pop("format", None) != REPORT_FORMAT:
            raise ValueError("not a rig report")
        d["masses"] = [MassRow(**m) for m in d["masses"]]
        d["merged"] = [MergedBone(**m) for m in d["merged"]]
        return cls(**d)

    # ------------------------------------------------------------------ text
    def headline(self) -> str:
        return f"{self.bodies} bodies, {self.dofs} DoFs, {len(self.merged)} bones merged, " \
               f"{self.total_mass:.1f} kg, {self.height:.2f} m"

    def pd_line(self) -> str:
        return pd_summary(self.pd_check)

    def merge_lines(self) -> list[str]:
        """One line per body that took bones: ``body <- bone (reason), bone (reason)``."""
        by_body: dict[str, list[MergedBone]] = {}
        for m in self.merged:
            by_body.setdefault(m.body, []).append(m)
        out = []
        for body, ms in by_body.items():
            reasons: dict[str, list[str]] = {}
            for m in ms:
                reasons.setdefault(m.reason, []).append(m.bone)
            parts = [f"{', '.join(bones)} ({reason})" for reason, bones in reasons.items()]
            out.append(f"{body} <- {'; '.join(parts)}")
        return out

    def mass_lines(self) -> list[str]:
        return [f"{r.body}: {r.mass:.2f} kg ({100 * r.share:.1f} %{', ' + r.segment if r.segment else ''})"
                for r in self.masses]

    def lines(self) -> list[str]:
        """The whole report as text lines (CLI, console)."""
        out = [f"rig {self.name!r}: {self.headline()}", f"PD alone: {self.pd_line()}"]
        if self.merged:
            out.append("merged bones:")
            out += [f"  {line}" for line in self.merge_lines()]
        out.append(f"masses{' (' + self.mass_source + ')' if self.mass_source else ''}:")
        out += [f"  {line}" for line in self.mass_lines()]
        if self.warnings:
            out.append("warnings:")
            out += [f"  {w}" for w in self.warnings]
        return out


def pd_summary(result: Optional[dict]) -> str:
    """One line for a PD-alone check result (``physics.pd_check.rest_pose_stand``'s fields; a
    ``summary`` or ``cause`` given by the check is used as it is)."""
    if not result:
        return "not checked"
    if result.get("summary"):
        return str(result["summary"])
    warnings = result.get("warnings") or {}
    warn = f"; MuJoCo warnings: {', '.join(f'{k} x{v}' for k, v in warnings.items())}" if warnings else ""
    if not result.get("fell"):
        text = f"stands {result.get('simulated_s', 0):g} s"
    else:
        text = f"falls after {result.get('upright_s', 0):g} s"
        if result.get("cause"):
            text += f": {result['cause']}"
    return text + warn


def collider_height(spec: RigSpec) -> float:
    """Floor-to-top extent (m) of the rest pose's colliders in the world."""
    from ..util.geometry import forward_kinematics, quat_to_mat

    xpos, xquat = forward_kinematics(spec.bodies)
    lo, hi = float("inf"), float("-inf")
    for body, p, q in zip(spec.bodies, xpos, xquat):
        rot = quat_to_mat(q)
        for c in body.colliders:
            crot = rot @ quat_to_mat(c.quat)
            centre = p + rot @ np.asarray(c.pos, float)
            if c.type == "box":
                reach = float(np.abs(crot[2, :]) @ np.asarray(c.size, float))
            else:
                reach = float(c.size[0] + abs(crot[2, 2]) * c.size[1])
            lo, hi = min(lo, centre[2] - reach), max(hi, centre[2] + reach)
    return hi - lo


def rig_report(spec: RigSpec, warnings: list[str] = (), pd_check: Optional[dict] = None) -> RigReport:
    """The report of ``spec`` (``warnings`` from reading it; ``pd_check`` a plain-data result)."""
    total = spec.total_mass
    masses = mass_rows(spec)
    source = ""
    for line in spec.notes.splitlines():
        if "mass" in line.lower():
            source = line.strip()
            break
    return RigReport(name=spec.name, bodies=len(spec.bodies), dofs=len(spec.dofs), total_mass=total,
                     height=collider_height(spec), masses=masses, merged=list(spec.merged_bones), warnings=list(warnings),
                     pd_check=_plain(pd_check), mass_source=source)


def _plain(value: Any) -> Any:
    """A check result as JSON-able plain data (a dataclass becomes a dict)."""
    if value is None or isinstance(value, dict):
        return value
    if hasattr(value, "__dataclass_fields__"):
        return asdict(value)
    if hasattr(value, "to_dict"):
        return value.to_dict()
    raise TypeError(f"cannot report a PD check of type {type(value).__name__}")
