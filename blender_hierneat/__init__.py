"""blender_hierneat: physics-based, self-balancing characters evolved with hierarchical NEAT.

This package imports nothing from Blender at module level, so ``blender_hierneat.sim``
runs in plain Python (servers, clusters, tests). Blender calls ``register()``,
which imports ``ops`` only then.
"""

bl_info = {
    "name": "HierNEAT",
    "author": "blender_hierneat developers",
    "version": (0, 1, 0),
    "blender": (3, 4, 0),          # legacy add-on (tested on Debian's 3.4.1); the extension needs 4.2 (manifest)
    "location": "View3D > Sidebar > HierNEAT",
    "description": "Physics-based self-balancing characters: MuJoCo + hierarchical NEAT",
    "category": "Animation",
}


def register() -> None:
    from . import ops

    ops.register()


def unregister() -> None:
    from . import ops

    ops.unregister()
