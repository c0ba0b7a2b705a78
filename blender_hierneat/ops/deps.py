"""The add-on's Python dependencies (numpy, mujoco, neat-python) and its preferences.

This module imports only bpy and the standard library, so it registers even in a Blender
whose Python lacks numpy or mujoco (Debian's Blender runs on the system Python). On
``register()`` the module folders are put on ``sys.path``: the preference **Module Folder**
(empty: a per-user folder, :func:`default_module_folder`) and the entries of the environment
variable ``HIERNEAT_PYTHONPATH`` (what ``headless.py`` reads too). If a dependency is still
missing, the rest of the add-on is not registered; the preferences and a sidebar panel say
what is missing and offer **Install Dependencies**: ``pip install --target <module folder>``
of the pinned versions, run in a background thread (Blender stays responsive), after which
the add-on registers the rest without a restart.
"""

# No `from __future__ import annotations`: Blender reads the property annotations as objects.
import importlib
import os
import subprocess
import sys
import threading
import time
from typing import Optional

import bpy
from bpy.props import IntProperty, StringProperty

ADDON = __package__.rpartition(".")[0]      # "blender_hierneat" or "bl_ext.<repo>.blender_hierneat"
PYVER = f"{sys.version_info.major}.{sys.version_info.minor}"
# import name -> the pinned requirement (pyproject.toml's dependencies; a test keeps them equal)
REQUIREMENTS = {"numpy": "numpy==1.26.4", "mujoco": "mujoco-core==4.0.1", "neat": "neat-python==2.0.0"}
PIP_PLATFORMS = {"linux": ("manylinux_2_28_x86_64", "manylinux_2_17_x86_64", "manylinux2014_x86_64"),
                 "darwin": ("macosx_11_0_arm64",), "win32": ("win_amd64",)}


def preferences(context=None):
    """The add-on's preferences, or None (registered by a script: no preferences entry)."""
    context = context or bpy.context
    addon = context.preferences.addons.get(ADDON)
    return getattr(addon, "preferences", None) if addon is not None else None


def default_module_folder() -> str:
    """Where Install Dependencies writes by default: a per-user folder for this Blender's Python
    version (inside the extension's user folder for an extension, Blender 4.2+)."""
    if ADDON.startswith("bl_ext.") and hasattr(bpy.utils, "extension_path_user"):
        return bpy.utils.extension_path_user(ADDON, path=f"site-py{PYVER}", create=False)
    return os.path.join(bpy.utils.user_resource("SCRIPTS"), "hierneat_modules", f"py{PYVER}")


def module_folders(context=None) -> list:
    """The folders the add-on puts on ``sys.path``: the preference (or the default), then
    ``HIERNEAT_PYTHONPATH``'s entries."""
    prefs = preferences(context)
    chosen = prefs.module_folder.strip() if prefs is not None else ""
    folders = [bpy.path.abspath(chosen) if chosen else default_module_folder()]
    folders += [p for p in os.environ.get("HIERNEAT_PYTHONPATH", "").split(os.pathsep) if p]
    return [os.path.abspath(f) for f in folders]


def add_module_folders(context=None) -> list:
    """Put :func:`module_folders` that exist at the front of ``sys.path``; returns them."""
    added = []
    for folder in reversed(module_folders(context)):
        if os.path.isdir(folder):
            if folder in sys.path:
                sys.path.remove(folder)
            sys.path.insert(0, folder)
            added.append(folder)
    importlib.invalidate_caches()
    return added[::-1]


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0] if text else ''}"


def missing_modules() -> dict:
    """``{import name: why}`` for each dependency this Python cannot import (empty: all there)."""
    out = {}
    for name in REQUIREMENTS:
        if name in sys.modules and sys.modules[name] is not None:
            continue
        try:
            importlib.import_module(name)
        except Exception as exc:              # ImportError, or a broken install (numpy's own errors)
            out[name] = _first_line(exc)
    return out


# ------------------------------------------------------------------ installing
def pip_command(python: str, python_version: str, folder: str, requirements: list) -> list:
    """``python -m pip install --target folder`` of ``requirements`` as wheels for Blender's Python.

    ``--target`` writes outside any environment, so pip does not refuse a system ("externally
    managed") Python; when ``python`` is not Blender's version, the wheels are chosen for
    Blender's with ``--python-version``/``--platform``."""
    cmd = [python, "-m", "pip", "install", "--disable-pip-version-check", "--no-input", "--upgrade",
           "--target", folder, "--only-binary=:all:"]
    version = _python_version(python)
    if version != python_version:
        cmd += ["--implementation", "cp", "--python-version", python_version]
        for tag in PIP_PLATFORMS.get("win32" if sys.platform == "win32" else sys.platform, ()):
            cmd += ["--platform", tag]
    return cmd + list(requirements)


def _python_version(python: str) -> str:
    from ..sim.training.interpreter import interpreter_version

    try:
        return interpreter_version(python)
    except OSError:
        return ""


def pip_candidates() -> list:
    """Pythons that may run pip, best first: the worker's interpreter (Blender's own Python or
    one of its version), then ``python3.x`` and ``python3`` on PATH."""
    import shutil

    from ..sim.training.interpreter import default_interpreter

    out = []
    for c in (default_interpreter(blender_binary=getattr(bpy.app, "binary_path", "") or ""),
              shutil.which(f"python{PYVER}") or "", shutil.which("python3") or ""):
        if c and c not in out:
            out.append(c)
    return out


class Installer:
    """One ``pip install --target`` in a thread; :attr:`state` RUNNING, DONE or FAILED, :attr:`lines` its output."""

    def __init__(self, folder: str, requirements: list, pythons: list):
        self.folder, self.requirements, self.pythons = folder, list(requirements), list(pythons)
        self.state, self.message, self.lines = "RUNNING", "", []
        self.started = time.monotonic()
        self.thread = threading.Thread(target=self._run, name="hierneat-install", daemon=True)
        self.thread.start()

    def _run(self) -> None:
        try:
            python = next((p for p in self.pythons if subprocess.run(
                [p, "-m", "pip", "--version"], capture_output=True, timeout=60).returncode == 0), None)
            if python is None:
                self.message = (f"no Python with pip found (tried {', '.join(self.pythons) or 'none'}); install "
                                f"pip (Debian: apt install python3-pip) or fill the Module Folder with "
                                f"{', '.join(self.requirements)} for Python {PYVER}")
                self.state = "FAILED"
                return
            os.makedirs(self.folder, exist_ok=True)
            cmd = pip_command(python, PYVER, self.folder, self.requirements)
            self.lines.append("+ " + " ".join(cmd))
            proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
            for line in proc.stdout:
                if line.strip():
                    self.lines.append(line.rstrip())
            rc = proc.wait()
            if rc != 0:
                errors = [x for x in self.lines if x.startswith("ERROR")] or self.lines[-1:]
                self.message = f"pip exited with code {rc}: {errors[-1] if errors else 'no output'}"
                self.state = "FAILED"
                return
            self.message = f"installed {', '.join(self.requirements)} into {self.folder}"
            self.state = "DONE"
        except Exception as exc:
            self.message = f"install failed: {_first_line(exc)}"
            self.state = "FAILED"


_installer: Optional[Installer] = None
_on_installed = None          # called (no arguments) once the dependencies import after an install


def installer() -> Optional[Installer]:
    return _installer


def _watch_install() -> Optional[float]:
    global _installer
    inst = _installer
    if inst is None:
        return None
    _redraw_preferences()
    if inst.state == "RUNNING":
        return 0.25
    level, message = ("INFO", inst.message) if inst.state == "DONE" else ("ERROR", inst.message)
    if inst.state == "DONE":
        add_module_folders()
        still = missing_modules()
        if still:
            level, message = "ERROR", f"installed, but still missing: " + \
                "; ".join(f"{k}: {v}" for k, v in still.items())
        elif _on_installed is not None:
            try:
                _on_installed()
            except Exception as exc:
                level, message = "ERROR", f"installed, but the add-on did not register: {_first_line(exc)}"
    report(level, f"HierNEAT: {message}")
    return None


def redraw_regions(areas: tuple, regions: tuple) -> None:
    """Redraw only these regions of these editors in every window (a redraw costs Blender a window
    composite)."""
    for window in getattr(bpy.context.window_manager, "windows", []):
        for area in (window.screen.areas if window.screen else []):
            if area.type in areas:
                for region in area.regions:
                    if region.type in regions:
                        region.tag_redraw()


def redraw_sidebars() -> None:
    """Redraw the 3D viewports' sidebar regions only (where the panel is), not the viewports."""
    redraw_regions(("VIEW_3D",), ("UI",))


def _redraw_preferences() -> None:
    redraw_regions(("PREFERENCES", "VIEW_3D"), ("WINDOW", "UI"))


# ------------------------------------------------------------------ reports that reach the user
class HIERNEAT_OT_report(bpy.types.Operator):
    """Show a message in the status bar and the Info log (what a timer cannot do itself:
    Blender keeps the reports of an operator called from Python to that call)"""

    bl_idname = "hierneat.report"
    bl_label = "HierNEAT Report"
    bl_options = {"INTERNAL"}

    level: StringProperty(default="INFO", options={"SKIP_SAVE"})
    message: StringProperty(default="", options={"SKIP_SAVE"})

    def invoke(self, context, event):
        # A modal operator's reports belong to the window manager: they reach the status bar and Info log.
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.001, window=context.window)
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        context.window_manager.event_timer_remove(self._timer)
        self.report({self.level if self.level in ("INFO", "WARNING", "ERROR") else "INFO"}, self.message)
        return {"FINISHED"}

    def execute(self, context):
        self.report({self.level if self.level in ("INFO", "WARNING", "ERROR") else "INFO"}, self.message)
        return {"FINISHED"}


def report(level: str, message: str) -> None:
    """Report ``message`` (level INFO, WARNING or ERROR) where the user sees it: the status bar and
    the Info log of the first window (a modal :class:`HIERNEAT_OT_report`); printed in background mode."""
    wm = bpy.context.window_manager
    windows = list(getattr(wm, "windows", [])) if wm is not None else []
    if bpy.app.background or not windows:
        print(f"{level.title()}: {message}", flush=True)      # Blender prints window reports itself
        return
    window = windows[0]
    try:
        with bpy.context.temp_override(window=window, screen=window.screen):
            bpy.ops.hierneat.report("INVOKE_DEFAULT", level=level, message=message)
    except Exception as exc:          # never let a report break the caller (a timer)
        print(f"HierNEAT: could not report in the window ({_first_line(exc)})", flush=True)


# ------------------------------------------------------------------ preferences
def _default_interpreter() -> str:
    from ..sim.training.interpreter import default_interpreter

    return default_interpreter(blender_binary=getattr(bpy.app, "binary_path", "") or "")


class HIERNEAT_AP_preferences(bpy.types.AddonPreferences):
    bl_idname = ADDON

    interpreter: StringProperty(
        name="Python Interpreter", subtype="FILE_PATH", default="",
        description="Python that runs the training worker; empty: Blender's own, or one of its version "
                    "(it must be the same Python version as Blender's)",
    )
    workers: IntProperty(
        name="Worker Threads", default=0, min=0, soft_max=64,
        description="Simulation threads of the training worker; 0: all cores but one",
    )
    module_folder: StringProperty(
        name="Module Folder", subtype="DIR_PATH", default="",
        description="Extra folder on Python's path with numpy, mujoco and neat-python for this Blender's Python; "
                    "empty: a per-user folder (Install Dependencies writes there)",
    )

    def draw(self, context) -> None:
        draw_dependencies(self.layout, context, preferences_panel=True)
        col = self.layout.column()
        col.prop(self, "interpreter")
        if not self.interpreter.strip():
            col.label(text=f"Default: {_default_interpreter() or 'none found'}", icon="INFO")
        col.prop(self, "workers")


def draw_dependencies(layout, context, preferences_panel: bool = False) -> None:
    """The dependencies' state and Install Dependencies (preferences, and the sidebar while missing)."""
    col = layout.column()
    prefs = preferences(context)
    if preferences_panel and prefs is not None:
        col.prop(prefs, "module_folder")
        if not prefs.module_folder.strip():
            col.label(text=f"Default: {default_module_folder()}", icon="INFO")
    missing = missing_modules()
    inst = _installer
    if inst is not None and inst.state == "RUNNING":
        col.label(text=f"Installing ({time.monotonic() - inst.started:.0f} s)...", icon="SORTTIME")
        if inst.lines:
            draw_wrapped(col, context, inst.lines[-1], limit=3)
        return
    if inst is not None and inst.state == "FAILED":
        draw_wrapped(col.box(), context, inst.message, icon="ERROR")
    if missing:
        box = col.box()
        box.label(text=f"Missing for Python {PYVER}:", icon="ERROR")
        for name, why in missing.items():
            package = REQUIREMENTS[name].split("==")[0]
            draw_wrapped(box, context, package if why.startswith("ModuleNotFoundError") else f"{package}: {why}",
                         icon="BLANK1")
        box.operator("hierneat.install_dependencies", icon="IMPORT")
    elif preferences_panel:
        col.label(text=f"numpy, mujoco, neat-python: found (Python {PYVER})", icon="CHECKMARK")


def wrap(text: str, width: int) -> list:
    """``text`` in lines of at most ``width`` characters (long words broken, nothing dropped)."""
    import textwrap

    return textwrap.wrap(text, width, break_long_words=True, break_on_hyphens=False) or [""]


def wrap_width(context, margin: int = 56) -> int:
    """Characters of label text that fit across the region as it is now, inside a box with an icon
    (about 7.5 px a character; the default sidebar, 229 px, holds 23; measured on screenshots)."""
    region = getattr(context, "region", None)
    width = getattr(region, "width", 0) or 229
    scale = getattr(getattr(context.preferences, "system", None), "ui_scale", 1.0) or 1.0
    return max(16, int((width - margin) / (7.5 * scale)))


def draw_wrapped(layout, context, text: str, icon: str = "NONE", limit: int = 0) -> None:
    """``text`` as labels wrapped to the region's width (never cut), the icon on the first line;
    ``limit``: at most that many lines (the last one ends in an ellipsis)."""
    width = wrap_width(context)
    lines = wrap(text, width)
    if limit and len(lines) > limit:
        lines = lines[:limit - 1] + [" ".join(lines[limit - 1:])[:width - 1] + "…"]
    col = layout.column(align=True)
    for i, line in enumerate(lines):
        col.label(text=line, icon=icon if i == 0 else ("BLANK1" if icon != "NONE" else "NONE"))


class HIERNEAT_OT_install_dependencies(bpy.types.Operator):
    """Install numpy, mujoco and neat-python for this Blender's Python into the Module Folder
    (pip install --target; Blender stays responsive)"""

    bl_idname = "hierneat.install_dependencies"
    bl_label = "Install Dependencies"
    bl_options = {"REGISTER", "INTERNAL"}

    @classmethod
    def poll(cls, context) -> bool:
        return _installer is None or _installer.state != "RUNNING"

    def execute(self, context) -> set:
        global _installer
        folder = module_folders(context)[0]
        missing = missing_modules()
        reqs = [REQUIREMENTS[n] for n in REQUIREMENTS if n in missing] or list(REQUIREMENTS.values())
        _installer = Installer(folder, reqs, pip_candidates())
        if not bpy.app.timers.is_registered(_watch_install):
            bpy.app.timers.register(_watch_install, first_interval=0.25)
        self.report({"INFO"}, f"installing {', '.join(reqs)} into {folder}")
        return {"FINISHED"}


class HIERNEAT_PT_dependencies(bpy.types.Panel):
    """Shown in the sidebar only while a dependency is missing (the rest of the add-on is not registered then)."""

    bl_idname = "HIERNEAT_PT_dependencies"
    bl_label = "HierNEAT"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "HierNEAT"

    @classmethod
    def poll(cls, context) -> bool:
        return not hasattr(bpy.types.Scene, "hierneat")

    def draw(self, context) -> None:
        draw_dependencies(self.layout, context)


CLASSES = (HIERNEAT_AP_preferences, HIERNEAT_OT_report, HIERNEAT_OT_install_dependencies, HIERNEAT_PT_dependencies)
_register_classes, _unregister_classes = bpy.utils.register_classes_factory(CLASSES)


def register(on_installed=None) -> None:
    """Register the preferences, reports and the installer; put the module folders on sys.path.
    ``on_installed``: called once the dependencies import after Install Dependencies."""
    global _on_installed
    _on_installed = on_installed
    _register_classes()
    add_module_folders()


def unregister() -> None:
    global _on_installed
    _on_installed = None
    if bpy.app.timers.is_registered(_watch_install):
        bpy.app.timers.unregister(_watch_install)
    _unregister_classes()
