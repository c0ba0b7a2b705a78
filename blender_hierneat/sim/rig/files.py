"""Where the default rigs live: ``<package>/rigs/`` in a built extension, ``<repo>/rigs/`` in a checkout."""

from __future__ import annotations

import os

DEFAULT_RIG = "humanoid16.json"
_PACKAGE_DIR = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def rig_dirs() -> list[str]:
    """The folders searched for rig files, in order (only those that exist)."""
    candidates = [os.path.join(_PACKAGE_DIR, "rigs"), os.path.join(os.path.dirname(_PACKAGE_DIR), "rigs")]
    return [d for d in candidates if os.path.isdir(d)]


def find_rig(name: str = DEFAULT_RIG) -> str:
    """The path of a rig file by name (or a path that exists). Raises FileNotFoundError naming the folders."""
    if os.path.isfile(name):
        return os.path.abspath(name)
    for d in rig_dirs():
        path = os.path.join(d, name)
        if os.path.isfile(path):
            return path
    searched = [os.path.join(_PACKAGE_DIR, "rigs"), os.path.join(os.path.dirname(_PACKAGE_DIR), "rigs")]
    raise FileNotFoundError(f"rig {name!r} not found in {' or '.join(searched)}")
