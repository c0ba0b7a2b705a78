"""Dependencies: module folders on sys.path, the add-on waiting for them, Install Dependencies (pip --target)."""

import os
import re
import sys
import tomllib

import pytest

from ops_helpers import BPY_REASON, ROOT

bpy = pytest.importorskip("bpy", reason=BPY_REASON)
from ops_helpers import addon, fresh_blender_file  # noqa: E402,F401 - fixtures

from blender_hierneat.ops import deps  # noqa: E402

VER = "%d.%d" % sys.version_info[:2]


def _fake_python(path, version, pip_ok=True, installs=""):
    """A shell script that answers the version question, ``-m pip --version`` and ``-m pip install --target DIR``
    (writing the package ``installs`` there) the way Python's pip would."""
    path.write_text(
        "#!/bin/sh\n"
        f'case "$*" in *version_info*) echo {version}; exit 0;; esac\n'
        f'if [ "$1 $2 $3" = "-m pip --version" ]; then {"exit 0" if pip_ok else "exit 1"}; fi\n'
        'if [ "$1 $2 $3" = "-m pip install" ]; then\n'
        '  while [ $# -gt 0 ]; do if [ "$1" = "--target" ]; then t="$2"; fi; shift; done\n'
        f'  mkdir -p "$t/{installs}" && echo "x = 1" > "$t/{installs}/__init__.py" && echo "Successfully installed"\n'
        "  exit 0\nfi\nexit 9\n")
    path.chmod(0o755)
    return str(path)


def test_pinned_requirements_are_the_projects():
    with open(os.path.join(ROOT, "pyproject.toml"), "rb") as fh:
        project = tomllib.load(fh)["project"]["dependencies"]
    specs = {re.split(r"[=<>!~]", p, maxsplit=1)[0].strip(): p for p in project}
    for req in deps.REQUIREMENTS.values():
        name, version = req.split("==")
        assert name in specs, (req, specs)
        if "==" in specs[name]:
            assert specs[name] == req
        else:                                   # numpy>=1.26,<2
            lo, hi = re.findall(r">=([\d.]+)", specs[name]), re.findall(r"<([\d.]+)", specs[name])
            v = tuple(map(int, version.split(".")))
            assert (not lo or v >= tuple(map(int, lo[0].split(".")))) and \
                (not hi or v < tuple(map(int, hi[0].split(".")))), (req, specs[name])


def test_pip_command_targets_blenders_python_version(tmp_path):
    same = _fake_python(tmp_path / "same", VER)
    other = _fake_python(tmp_path / "other", "3.12")
    cmd = deps.pip_command(same, VER, "/t", ["numpy==1.26.4"])
    assert cmd[:4] == [same, "-m", "pip", "install"] and "--target" in cmd and "--python-version" not in cmd
    cmd = deps.pip_command(other, VER, "/t", ["numpy==1.26.4"])
    assert cmd[cmd.index("--python-version") + 1] == VER and "--only-binary=:all:" in cmd
    assert cmd[-1] == "numpy==1.26.4" and cmd[cmd.index("--target") + 1] == "/t"


def test_module_folders_come_from_the_environment_and_go_on_sys_path(tmp_path, monkeypatch):
    extra = tmp_path / "site"
    extra.mkdir()
    monkeypatch.setenv("HIERNEAT_PYTHONPATH", str(extra))
    assert str(extra) in deps.module_folders()
    before = list(sys.path)
    try:
        assert str(extra) in deps.add_module_folders()
        assert sys.path[0] == str(extra) or str(extra) in sys.path[:2]
    finally:
        sys.path[:] = before


def test_without_dependencies_only_the_installer_registers_then_install_registers_the_rest(addon, tmp_path,
                                                                                        monkeypatch):
    """A missing module: no scene properties, the sidebar offers Install Dependencies; installing (pip --target
    into the Module Folder, a fake pip here) puts the folder on sys.path and registers the add-on, no restart."""
    folder = tmp_path / "modules"
    monkeypatch.setattr(deps, "REQUIREMENTS", {"hierneat_fake_dep": "hierneat-fake-dep==1.0"})
    monkeypatch.setattr(deps, "default_module_folder", lambda: str(folder))
    monkeypatch.setattr(deps, "pip_candidates",
                        lambda: [_fake_python(tmp_path / "nopip", VER, pip_ok=False),
                                 _fake_python(tmp_path / "py", VER, installs="hierneat_fake_dep")])
    addon.unregister()
    before = list(sys.path)
    try:
        addon.register()
        assert not hasattr(bpy.types.Scene, "hierneat")                     # the add-on proper waits
        assert deps.HIERNEAT_PT_dependencies.poll(bpy.context)
        assert set(deps.missing_modules()) == {"hierneat_fake_dep"}
        assert bpy.ops.hierneat.install_dependencies() == {"FINISHED"}
        inst = deps.installer()
        inst.thread.join(30)
        assert inst.state == "DONE", inst.message
        assert deps._watch_install() is None                               # what the timer does when it ends
        assert hasattr(bpy.types.Scene, "hierneat") and str(folder) in sys.path
        assert bpy.ops.hierneat.add_humanoid() == {"FINISHED"}
        assert not deps.HIERNEAT_PT_dependencies.poll(bpy.context)
    finally:
        sys.path[:] = before
        sys.modules.pop("hierneat_fake_dep", None)
        addon.unregister()
        monkeypatch.undo()
        addon.register()
    assert hasattr(bpy.types.Scene, "hierneat")


def test_install_without_any_pip_says_what_to_do(tmp_path, monkeypatch):
    monkeypatch.setattr(deps, "pip_candidates", lambda: [_fake_python(tmp_path / "nopip", VER, pip_ok=False)])
    inst = deps.Installer(str(tmp_path / "m"), ["numpy==1.26.4"], deps.pip_candidates())
    inst.thread.join(30)
    assert inst.state == "FAILED"
    assert "no Python with pip found" in inst.message and "apt install python3-pip" in inst.message


def test_report_prints_in_background_mode(capsys):
    deps.report("ERROR", "training failed: something")
    assert "Error: training failed: something" in capsys.readouterr().out


def test_what_install_dependencies_needs_imports_without_numpy_mujoco_or_neat():
    """Install Dependencies runs where none of them import (Debian's Blender): its helpers must not need them."""
    import subprocess

    code = ("import sys\n"
            "for m in ('numpy', 'mujoco', 'neat'): sys.modules[m] = None\n"
            "from blender_hierneat.sim.training import interpreter\n"
            "print(interpreter.interpreter_version(sys.executable) == '%d.%d' % sys.version_info[:2])\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                         env={**os.environ, "PYTHONPATH": ROOT})
    assert out.returncode == 0 and out.stdout.strip() == "True", out.stderr[-2000:]
    source = open(os.path.join(ROOT, "blender_hierneat", "ops", "deps.py"), encoding="utf-8").read()
    assert "training.jobs" not in source and "import numpy" not in source
