import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)
RIGS = os.path.join(ROOT, "blender_hierneat", "rigs")     # the shipped rigs (inside the package)
GENERATORS = os.path.join(ROOT, "rigs")                  # the scripts that write them
DEFAULT_RIG = os.path.join(RIGS, "humanoid16.json")
