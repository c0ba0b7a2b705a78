#!/usr/bin/env python3
"""Build the Blender extension zips, one per platform, wheels bundled, each validated.

    python build.py [--platforms linux-x64,macos-arm64,windows-x64] [--out dist]

Needs a Python with bpy installed (``pip install bpy==5.0.1``): Blender's own
extension tool (``addons_core/bl_pkg/cli/blender_ext.py`` under
``bpy.utils.system_resource('SCRIPTS')``) does the building and validating.

Steps: download the wheels named in ``blender_hierneat/blender_manifest.toml``
with ``pip download --only-binary=:all: --platform ... --python-version 3.11
--no-deps`` (into ``build/wheels``, reused when present; numpy is never
bundled, Blender ships it); stage the package in a temporary folder (its rig data
``blender_hierneat/rigs/`` included; the generator scripts in ``rigs/`` and the tests stay out); ``blender_ext build --split-platforms``;
``blender_ext validate`` on every zip; and a check of each zip's contents.
Exit code 0 only if every zip was built and validated.
"""

from __future__ import annotations

import argparse
import glob
import os
import re
import shutil
import subprocess
import sys
import tempfile
import tomllib
import zipfile

ROOT = os.path.dirname(os.path.abspath(__file__))
PACKAGE = os.path.join(ROOT, "blender_hierneat")
RIGS = os.path.join(PACKAGE, "rigs")
MANIFEST = os.path.join(PACKAGE, "blender_manifest.toml")
PYTHON_VERSION = "3.11"
# Blender platform -> the pip platform tag its wheels are downloaded for.
PIP_PLATFORMS = {
    "linux-x64": "manylinux_2_28_x86_64",
    "macos-arm64": "macosx_11_0_arm64",
    "windows-x64": "win_amd64",
}
# How a wheel's platform tag names a Blender platform ("any" fits all).
WHEEL_PLATFORM_MARKERS = {"linux-x64": ("linux", "x86_64"), "macos-arm64": ("macosx", "arm64"),
                          "windows-x64": ("win", "amd64")}
FORBIDDEN_IN_ZIP = ("tests/", "make_default_rig.py", "__pycache__/", ".pyc")


class BuildError(RuntimeError):
    pass


def blender_ext_path() -> str:
    """The path of Blender's extension CLI inside the installed bpy."""
    try:
        import bpy  # only to locate Blender's scripts
    except ImportError:
        raise BuildError("bpy is not installed in this Python; run: pip install bpy==5.0.1") from None

    path = os.path.join(bpy.utils.system_resource("SCRIPTS"), "addons_core", "bl_pkg", "cli", "blender_ext.py")
    if not os.path.isfile(path):
        raise BuildError(f"Blender's extension tool is not at {path}")
    return path


def wheel_fits(wheel: str, platform: str) -> bool:
    tag = os.path.basename(wheel)[:-4].split("-")[-1]
    if tag == "any":
        return True
    system, machine = WHEEL_PLATFORM_MARKERS[platform]
    return any(system in t and machine in t for t in tag.split("."))


def requirement_of(wheel: str) -> str:
    """``mujoco_core-4.0.1-cp311-...whl`` -> ``mujoco-core==4.0.1``."""
    dist, version = os.path.basename(wheel).split("-")[:2]
    return f"{dist.replace('_', '-')}=={version}"


def download_wheels(wheels: list[str], platforms: list[str], cache: str) -> None:
    os.makedirs(cache, exist_ok=True)
    for platform in platforms:
        needed = [w for w in wheels if wheel_fits(w, platform)]
        missing = [w for w in needed if not os.path.isfile(os.path.join(cache, os.path.basename(w)))]
        if not missing:
            continue
        reqs = sorted({requirement_of(w) for w in missing})
        cmd = [sys.executable, "-m", "pip", "download", "--only-binary=:all:", "--no-deps",
               "--platform", PIP_PLATFORMS[platform], "--python-version", PYTHON_VERSION,
               "--implementation", "cp", "-d", cache, *reqs]
        print("+", " ".join(cmd), flush=True)
        subprocess.run(cmd, check=True)
        still = [w for w in missing if not os.path.isfile(os.path.join(cache, os.path.basename(w)))]
        if still:
            got = sorted(os.path.basename(p) for p in glob.glob(os.path.join(cache, "*.whl")))
            raise BuildError(f"pip did not produce {', '.join(os.path.basename(w) for w in still)} "
                             f"(it has: {', '.join(got)}); update the wheel names in {MANIFEST}")


def _toml_list(key: str, values: list[str]) -> str:
    body = "".join(f'  "{v}",\n' for v in values)
    return f"{key} = [\n{body}]"


def stage(platforms: list[str], wheels: list[str], cache: str, stage_root: str) -> str:
    """Copy the package (with its rig data) and wheels into ``stage_root``; returns the package folder."""
    dest = os.path.join(stage_root, "blender_hierneat")
    if not glob.glob(os.path.join(RIGS, "*.json")):
        raise BuildError(f"no rig data (*.json) in {RIGS}")
    shutil.copytree(PACKAGE, dest, ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "wheels"))
    os.makedirs(os.path.join(dest, "wheels"))
    used = [w for w in wheels if any(wheel_fits(w, p) for p in platforms)]
    for w in used:
        shutil.copy2(os.path.join(cache, os.path.basename(w)), os.path.join(dest, "wheels"))
    text = open(MANIFEST, encoding="utf-8").read()
    text = re.sub(r"^platforms = \[.*?\]", _toml_list("platforms", platforms), text, flags=re.S | re.M)
    text = re.sub(r"^wheels = \[.*?\]", _toml_list("wheels", used), text, flags=re.S | re.M)
    with open(os.path.join(dest, "blender_manifest.toml"), "w", encoding="utf-8") as fh:
        fh.write(text)
    return dest


def check_zip(path: str, platform: str, wheels: list[str]) -> None:
    with zipfile.ZipFile(path) as zf:
        names = zf.namelist()
    bad = [n for n in names if any(f in n for f in FORBIDDEN_IN_ZIP)]
    if bad:
        raise BuildError(f"{path} contains files that must stay out: {', '.join(bad[:5])}")
    for required in ("blender_manifest.toml", "__init__.py", "ops/__init__.py", "sim/__init__.py", "headless.py",
                     "rigs/humanoid16.json"):
        if required not in names:
            raise BuildError(f"{path} lacks {required}")
    zipped = sorted(n for n in names if n.startswith("wheels/"))
    expected = sorted(f"wheels/{os.path.basename(w)}" for w in wheels if wheel_fits(w, platform))
    if zipped != expected:
        raise BuildError(f"{path}: wheels {zipped}, expected {expected}")
    if any("numpy" in n for n in zipped):
        raise BuildError(f"{path} bundles numpy; Blender ships its own")


def build(platforms: list[str], out: str, cache: str) -> list[str]:
    """Build and validate one zip per platform; returns their paths."""
    with open(MANIFEST, "rb") as fh:
        manifest = tomllib.load(fh)
    unknown = [p for p in platforms if p not in PIP_PLATFORMS]
    if unknown:
        raise BuildError(f"unknown platform(s) {', '.join(unknown)}; known: {', '.join(PIP_PLATFORMS)}")
    wheels = list(manifest.get("wheels", []))
    if any("numpy" in w for w in wheels):
        raise BuildError("the manifest lists a numpy wheel; Blender ships numpy, never bundle it")
    tool = blender_ext_path()
    download_wheels(wheels, platforms, cache)
    staging = tempfile.mkdtemp(prefix="hierneat-stage-")
    try:
        return _build_from_stage(manifest, platforms, wheels, cache, out, tool,
                                 stage(platforms, wheels, cache, staging))
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def _build_from_stage(manifest: dict, platforms: list[str], wheels: list[str], cache: str, out: str, tool: str,
                      source: str) -> list[str]:
    os.makedirs(out, exist_ok=True)
    for p in platforms:
        old = os.path.join(out, f"{manifest['id']}-{manifest['version']}-{p.replace('-', '_')}.zip")
        if os.path.exists(old):
            os.unlink(old)
    cmd = [sys.executable, tool, "build", "--source-dir", source, "--output-dir", out, "--split-platforms"]
    print("+", " ".join(cmd), flush=True)
    subprocess.run(cmd, check=True)
    zips = []
    for p in platforms:
        path = os.path.join(out, f"{manifest['id']}-{manifest['version']}-{p.replace('-', '_')}.zip")
        if not os.path.isfile(path):
            raise BuildError(f"Blender's build did not write {path}")
        cmd = [sys.executable, tool, "validate", path]
        print("+", " ".join(cmd), flush=True)
        subprocess.run(cmd, check=True)
        check_zip(path, p, wheels)
        zips.append(path)
        print(f"ok {path} ({os.path.getsize(path) / 1e6:.1f} MB)", flush=True)
    return zips


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Build and validate the Blender extension zips.")
    ap.add_argument("--platforms", default=",".join(PIP_PLATFORMS),
                    help="comma-separated Blender platforms (default: all of %(default)s)")
    ap.add_argument("--out", default=os.path.join(ROOT, "dist"), help="output folder (default: dist/)")
    ap.add_argument("--wheel-cache", default=os.path.join(ROOT, "build", "wheels"),
                    help="where downloaded wheels are kept (default: build/wheels/)")
    args = ap.parse_args(argv)
    try:
        build([p.strip() for p in args.platforms.split(",") if p.strip()], os.path.abspath(args.out),
              os.path.abspath(args.wheel_cache))
    except BuildError as exc:
        print(f"build.py: error: {exc}", file=sys.stderr)
        return 1
    except subprocess.CalledProcessError as exc:
        print(f"build.py: error: {' '.join(map(str, exc.cmd))} exited with {exc.returncode}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
