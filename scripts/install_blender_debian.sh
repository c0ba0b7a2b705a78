#!/usr/bin/env bash
# Debian's Blender (bookworm: 3.4.1, on the system Python 3.11) plus what blender_hierneat needs on its path:
# mujoco-core, neat-python and numpy installed with pip --target into one folder, for Python 3.11 / x86_64.
#
#   bash scripts/install_blender_debian.sh [--deps-only] [TARGET_DIR]
#
# TARGET_DIR defaults to $HIERNEAT_BLENDER_SITE, else ~/.cache/blender_hierneat/blender-site-py311.
# Then run Blender with that folder in HIERNEAT_PYTHONPATH (Blender ignores PYTHONPATH; headless.py reads it):
#
#   HIERNEAT_PYTHONPATH=TARGET_DIR blender -b --python-exit-code 1 --python blender_hierneat/headless.py -- ...
#
# Needs root (or sudo) for apt-get unless --deps-only; pip comes from python3.11 -m pip, else the
# project's .venv, else Debian's python3-pip.
set -euo pipefail
cd "$(dirname "$0")/.."

deps_only=0
if [ "${1:-}" = "--deps-only" ]; then deps_only=1; shift; fi
target="${1:-${HIERNEAT_BLENDER_SITE:-$HOME/.cache/blender_hierneat/blender-site-py311}}"

if [ "$deps_only" = 0 ] && ! command -v blender >/dev/null 2>&1; then
    sudo=""
    if [ "$(id -u)" != 0 ]; then sudo="sudo"; fi
    $sudo apt-get update -q
    DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -q --no-install-recommends blender
fi

# A pip that can write wheels for another interpreter (--target with --python-version/--platform).
pip=""
for py in .venv/bin/python python3.11 python3; do
    if command -v "$py" >/dev/null 2>&1 && "$py" -m pip --version >/dev/null 2>&1; then pip="$py -m pip"; break; fi
done
if [ -z "$pip" ]; then
    sudo=""
    if [ "$(id -u)" != 0 ]; then sudo="sudo"; fi
    $sudo apt-get install -y -q --no-install-recommends python3-pip
    pip="python3 -m pip"
fi

# Blender's Python version (Debian bookworm's Blender 3.4.1 runs on its python3.11).
pyver="3.11"
if command -v blender >/dev/null 2>&1; then
    v=$(blender -b --factory-startup --python-expr 'import sys; print("PYVER=%d.%d" % sys.version_info[:2])' 2>/dev/null \
        | sed -n 's/^PYVER=//p' | head -n1)
    if [ -n "$v" ]; then pyver="$v"; fi
fi

if [ -f "$target/.hierneat-deps-$pyver" ]; then
    echo "deps already in $target (Python $pyver)"
else
    rm -rf "$target"
    mkdir -p "$target"
    $pip install -q --disable-pip-version-check --no-compile --target "$target" \
        --only-binary=:all: --implementation cp --python-version "$pyver" \
        --platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64 \
        "mujoco-core==4.0.1" "neat-python==2.0.0" "numpy==1.26.4"
    touch "$target/.hierneat-deps-$pyver"
fi
echo "HIERNEAT_PYTHONPATH=$target"
