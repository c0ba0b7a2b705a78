"""The Python that runs a worker, and its version. Standard library only: the add-on asks these
questions before numpy, mujoco or neat-python can be imported (Install Dependencies)."""

from __future__ import annotations

import os
import subprocess
import sys

_WINDOWS = sys.platform == "win32"


def default_interpreter(executable: str = sys.executable, prefix: str = sys.prefix,
                        blender_binary: str = "") -> str:
    """The Python that runs the worker: Blender's own, else one with the same version.

    Blender's bundled Python (``<version>/python/bin/python3.x``) is ``sys.executable``
    and lies under ``sys.prefix``; bpy from PyPI has the venv's Python there. A
    Blender built on the system Python (Debian's 3.4) reports the first
    ``python3.x`` on PATH as ``sys.executable``, which may be another
    installation: the one under ``sys.prefix`` (``/usr/bin/python3.11``) matches
    Blender's ABI, so it comes first. Returns "" if none is found.
    """
    import shutil

    ver = f"{sys.version_info.major}.{sys.version_info.minor}"
    exe = os.path.abspath(executable) if executable else ""
    blender = os.path.abspath(blender_binary) if blender_binary else ""

    def usable(path: str) -> bool:
        return bool(path) and os.path.isfile(path) and os.access(path, os.X_OK) and \
            path != blender and not os.path.basename(path).lower().startswith("blender")

    def under(path: str, folder: str) -> bool:
        try:
            return os.path.commonpath([os.path.abspath(path), os.path.abspath(folder)]) == os.path.abspath(folder)
        except ValueError:
            return False

    names = ("python.exe",) if _WINDOWS else (f"python{ver}", "python3", "python")
    candidates = []
    if exe and prefix and under(exe, prefix):
        candidates.append(exe)
    for sub in ("bin", ""):
        for n in names:
            candidates.append(os.path.join(prefix, sub, n) if sub else os.path.join(prefix, n))
    candidates.append(exe)
    for n in names:
        candidates.append(shutil.which(n) or "")
    for c in candidates:
        if usable(c):
            return c
    return ""


_VERSIONS: dict = {}


def interpreter_version(interpreter: str) -> str:
    """``"3.11"``: the Python version of ``interpreter`` (asked once per file and modification time).
    OSError naming the interpreter when it does not run."""
    try:
        key = (os.path.abspath(interpreter), os.stat(interpreter).st_mtime_ns)
    except OSError as exc:
        raise OSError(f"the training interpreter {interpreter!r} does not exist ({exc.strerror})") from None
    if key not in _VERSIONS:
        try:
            run = subprocess.run([interpreter, "-I", "-S", "-c", "import sys; print('%d.%d' % sys.version_info[:2])"],
                                 capture_output=True, text=True, timeout=30)
        except (OSError, subprocess.TimeoutExpired) as exc:
            raise OSError(f"the training interpreter {interpreter!r} does not run: {exc}") from None
        if run.returncode != 0 or not run.stdout.strip():
            raise OSError(f"the training interpreter {interpreter!r} does not run Python "
                          f"(exit code {run.returncode}: {run.stderr.strip()[-200:]})")
        _VERSIONS[key] = run.stdout.strip()
    return _VERSIONS[key]


def check_interpreter(interpreter: str, expected: str = f"{sys.version_info.major}.{sys.version_info.minor}") -> None:
    """OSError unless ``interpreter`` is Python ``expected`` (the version of this Python, whose
    numpy, mujoco and neat-python the worker is given)."""
    version = interpreter_version(interpreter)
    if version != expected:
        raise OSError(f"the training interpreter {interpreter} is Python {version}, Blender needs {expected} "
                      f"(its modules are built for {expected}): choose a python{expected} in the add-on "
                      f"preferences, or leave it empty")
