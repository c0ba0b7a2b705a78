"""The export report with its PD-alone check: :func:`export_report` (see ``sim/rig/report.py``)."""

from __future__ import annotations

from typing import Sequence

from ..rig.report import RigReport, rig_report
from ..rig.spec import RigSpec
from .pd_check import check_rig

PD_CHECK_SECONDS = 20.0


def export_report(spec: RigSpec, warnings: Sequence[str] = (), seconds: float = PD_CHECK_SECONDS) -> RigReport:
    """Bodies, DoFs, merged bones and masses of ``spec``, and whether its rest pose stands
    ``seconds`` under PD alone, or what fails first and why (``pd_check``: physics.pd_check.RigCheck
    as plain data, with its ``summary``)."""
    return rig_report(spec, list(warnings), check_rig(spec, seconds=seconds).to_dict())
