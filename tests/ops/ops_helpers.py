"""Shared paths and small builders for the tests in tests/ops (imported as a plain module)."""

from __future__ import annotations

import os

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
DEFAULT_RIG = os.path.join(ROOT, "rigs", "humanoid16.json")
BPY_REASON = "bpy is not importable here (install it: pip install bpy==5.0.1)"
