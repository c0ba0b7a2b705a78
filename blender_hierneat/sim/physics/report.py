"""The export report with its PD-alone check: :func:`export_report` (see ``sim/rig/report.py``)."""

from __future__ import annotations

from typing import Sequence

from ..rig.report import RigReport, rig_report
from ..rig.spec import RigSpec
from .mjcf import compile_model
from .pd_check import rest_pose_stand

PD_CHECK_SECONDS = 20.0


def export_report(spec: RigSpec, warnings: Sequence[str] = (), seconds: float = PD_CHECK_SECONDS) -> RigReport:
    """Bodies, DoFs, merged bones and masses of ``spec``, and whether its rest pose stands
    ``seconds`` under PD alone (no controller; MuJoCo warnings counted)."""
    return rig_report(spec, list(warnings), rest_pose_stand(compile_model(spec), seconds=seconds))
