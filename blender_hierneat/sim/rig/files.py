"""Where the shipped rigs live: ``blender_hierneat/rigs/`` inside the package (a checkout, a pip
install, the extension zip and a legacy add-on folder copy all have it). The generator scripts
stay outside the package, in the checkout's ``rigs/``, and write into this folder."""

from __future__ import annotations

import os

DEFAULT_RIG = "humanoid16.json"
DEFAULT_CONTROLLER = "humanoid16_controller.json"
RIGS_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))), "rigs")


def find_rig(name: str = DEFAULT_RIG) -> str:
    """The path of a shipped rig file by name (or a path that exists). Raises FileNotFoundError naming the folder."""
    if os.path.isfile(name):
        return os.path.abspath(name)
    path = os.path.join(RIGS_DIR, name)
    if os.path.isfile(path):
        return path
    raise FileNotFoundError(f"rig {name!r} not found in {RIGS_DIR}")


def default_controller() -> str:
    """The shipped trained controller of the default rig ("" if this install lacks it)."""
    path = os.path.join(RIGS_DIR, DEFAULT_CONTROLLER)
    return path if os.path.isfile(path) else ""
