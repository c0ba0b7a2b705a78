import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)
RIGS = os.path.join(ROOT, "blender_hierneat", "rigs")     # the shipped rigs (inside the package)
GENERATORS = os.path.join(ROOT, "rigs")                  # the scripts that write them
DEFAULT_RIG = os.path.join(RIGS, "humanoid16.json")
PRETRAINED = os.path.join(RIGS, "humanoid16_controller.json")   # the shipped trained controller

_exit_status = {}


def pytest_sessionfinish(session, exitstatus):
    _exit_status["code"] = int(exitstatus)


def pytest_unconfigure(config):
    """bpy 4.2 from PyPI (a module, not a Blender binary) segfaults in its own interpreter teardown
    after add-ons were registered (headless.leave does the same for the same reason). Under
    ``HIERNEAT_BPY_VERSION=4.2`` (scripts/test.sh's second run) everything has run and been
    reported by now: leave with pytest's own exit status, without that teardown."""
    if os.environ.get("HIERNEAT_BPY_VERSION") == "4.2" and "bpy" in sys.modules:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(_exit_status.get("code", 1))
