"""Everything that touches bpy: properties, operators, panel, rig extraction, bake, export, training jobs.

Imported only from the package's ``register()``. :mod:`.deps` (preferences, reports, the
dependency installer; bpy and the standard library only) registers first and puts the module
folders on ``sys.path``; the other submodules need numpy and mujoco, so they are imported and
registered only once those import (at once, or after Install Dependencies). Each submodule
registers its own CLASSES; unregistration runs in reverse.
"""

from __future__ import annotations

import importlib

from . import deps

_NAMES = ("props", "training", "report_panel", "baking", "pushes", "operators", "panel")
_registered: list = []


def register_main() -> None:
    """Register the add-on proper (needs numpy, mujoco, neat-python)."""
    if _registered:
        return
    for name in _NAMES:
        module = importlib.import_module(f".{name}", __name__)
        module.register()
        _registered.append(module)
    _drop_mp_main_alias()


def _drop_mp_main_alias() -> None:
    """neat-python imports multiprocessing, which aliases ``sys.modules['__mp_main__']`` to the
    ``__main__`` of that moment; Blender (3.4 measured) frees that module before it disables the
    add-ons at quit, and walking ``sys.modules`` then crashes Blender (segfault). The alias only
    serves multiprocessing's spawned children, which Blender never starts from here."""
    import sys

    if sys.modules.get("__mp_main__") is not None and sys.modules.get("__mp_main__") is sys.modules.get("__main__"):
        del sys.modules["__mp_main__"]


def register() -> None:
    deps.register(on_installed=register_main)
    missing = deps.missing_modules()
    _drop_mp_main_alias()
    if not missing:
        register_main()
    else:
        print(f"HierNEAT: missing {', '.join(missing)} for Python {deps.PYVER}; "
              f"Edit > Preferences > Add-ons > HierNEAT > Install Dependencies", flush=True)


def unregister() -> None:
    while _registered:
        _registered.pop().unregister()
    deps.unregister()
