"""The export report in the sidebar: :func:`draw_export_report` (place it in any panel).

Export MJCF stores the last report (``sim.rig.report.RigReport`` as JSON) on the
WindowManager (transient UI state, not saved in the .blend); this module draws it: the
headline (bodies, DoFs, merged bones, mass, height), the PD-alone check, and, folded, the
merged bones by body, the mass table and the reader's warnings. Text is wrapped to the
sidebar's width by ``panel.draw_wrapped`` (no truncated labels at Blender's default 229 px).
``register`` adds the drawer to ``panel.RIG_REPORT_DRAWERS`` (the end of the Rig section).
"""

# No `from __future__ import annotations`: Blender reads the property annotations as objects.
from typing import Optional

import bpy
from bpy.props import BoolProperty, StringProperty

from ..sim.rig.report import RigReport
from . import panel


def store_report(context: bpy.types.Context, report: Optional[RigReport]) -> None:
    """Keep ``report`` for the panel (None clears it)."""
    context.window_manager.hierneat_rig_report = report.to_json() if report is not None else ""


def current_report(context: bpy.types.Context) -> Optional[RigReport]:
    text = getattr(context.window_manager, "hierneat_rig_report", "")
    if not text:
        return None
    try:
        return RigReport.from_json(text)
    except (ValueError, KeyError, TypeError):
        return None


def pd_ok(report: RigReport) -> bool:
    pd = report.pd_check or {}
    stands = pd.get("stands", not pd.get("fell", True))       # check_rig's RigCheck, or rest_pose_stand's dict
    return bool(pd) and bool(stands) and not pd.get("warnings")


def draw_export_report(layout: bpy.types.UILayout, context: bpy.types.Context) -> None:
    """The last export's report, or nothing before the first export."""
    report = current_report(context)
    if report is None:
        return
    wm = context.window_manager
    box = layout.box()
    panel.draw_wrapped(box, context, f"Export of {report.name}", icon="INFO")
    panel.draw_wrapped(box, context, report.headline())
    panel.draw_wrapped(box, context, f"PD alone: {report.pd_line()}",
                       icon="CHECKMARK" if pd_ok(report) else "ERROR")
    for prop, title, lines in (
            ("hierneat_report_merged", f"Merged bones ({len(report.merged)})", report.merge_lines()),
            ("hierneat_report_masses", "Masses", report.mass_lines()),
            ("hierneat_report_warnings", f"Warnings ({len(report.warnings)})", report.warnings)):
        if not lines:
            continue
        shown = getattr(wm, prop)
        box.prop(wm, prop, text=title, icon="DOWNARROW_HLT" if shown else "RIGHTARROW", emboss=False)
        if shown:
            col = box.column(align=True)
            for line in lines:
                panel.draw_wrapped(col, context, line)


PROPERTIES = {
    "hierneat_rig_report": StringProperty(name="Rig Report", default="", options={"SKIP_SAVE"}),
    "hierneat_report_merged": BoolProperty(name="Merged Bones", default=False,
                                           description="Show which bones went into which body, and why"),
    "hierneat_report_masses": BoolProperty(name="Masses", default=False,
                                           description="Show the mass of every body"),
    "hierneat_report_warnings": BoolProperty(name="Warnings", default=True,
                                             description="Show what the rig reader warned about"),
}


def register() -> None:
    for name, prop in PROPERTIES.items():
        setattr(bpy.types.WindowManager, name, prop)
    if draw_export_report not in panel.RIG_REPORT_DRAWERS:
        panel.RIG_REPORT_DRAWERS.append(draw_export_report)       # drawn at the end of the Rig section


def unregister() -> None:
    if draw_export_report in panel.RIG_REPORT_DRAWERS:
        panel.RIG_REPORT_DRAWERS.remove(draw_export_report)
    for name in reversed(list(PROPERTIES)):
        if hasattr(bpy.types.WindowManager, name):
            delattr(bpy.types.WindowManager, name)
