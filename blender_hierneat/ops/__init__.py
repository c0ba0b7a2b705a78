"""Everything that touches bpy: properties, operators, panel, rig extraction, bake, export, training jobs.

Imported only from the package's ``register()``; each submodule registers its
own CLASSES. Registration runs in order, unregistration in reverse.
"""

from __future__ import annotations

from . import operators, panel, props, training

_MODULES = (props, training, operators, panel)


def register() -> None:
    for module in _MODULES:
        module.register()


def unregister() -> None:
    for module in reversed(_MODULES):
        module.unregister()
