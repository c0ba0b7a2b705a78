"""Fixtures for the Blender-side tests.

Modules that need Blender start with ``bpy = pytest.importorskip("bpy", ...)``
and ``pytestmark = pytest.mark.bpy``: they skip with a clear reason only when
bpy cannot be imported (CI installs bpy==5.0.1, so they run there). Every bpy
test starts from an empty factory-startup file with the add-on registered.
"""

from __future__ import annotations

import os
import sys

import pytest

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from ops_helpers import BPY_REASON, ROOT  # noqa: E402

if ROOT not in sys.path:
    sys.path.insert(0, ROOT)


def pytest_configure(config):
    config.addinivalue_line("markers", "bpy: needs Blender as a Python module (bpy from PyPI)")


@pytest.fixture(scope="session")
def addon():
    """The add-on, registered once for the session (unregistered at the end)."""
    bpy = pytest.importorskip("bpy", reason=BPY_REASON)
    import blender_hierneat

    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    blender_hierneat.register()
    yield blender_hierneat
    blender_hierneat.unregister()


@pytest.fixture(autouse=True)
def _fresh_blender_file(request):
    """For bpy tests: an empty factory-startup file before each test, the add-on registered."""
    if request.node.get_closest_marker("bpy") is None or request.node.get_closest_marker("no_addon"):
        yield
        return
    bpy = pytest.importorskip("bpy", reason=BPY_REASON)
    request.getfixturevalue("addon")
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    yield
