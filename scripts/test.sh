#!/usr/bin/env bash
# The test suite, from a fresh machine: builds its own environment, then runs pytest.
#   - .venv with the test, plot and cluster extras (pytest, bpy 5.0.1, matplotlib, ray)
#   - bpy 4.2.0 in .bpy42/ (pip --target), for the ops tests on the extension's minimum Blender
#   - Debian's Blender 3.4.1 and its Python deps, for the end-to-end tests through a real binary
#   - node and npm, for the Khronos glTF validator (the test installs the validator itself)
#   - xvfb and xdotool, for the real-window tests (tests/window: Blender's UI on a virtual display)
# Set HIERNEAT_SKIP_SYSTEM=1 to leave apt alone (the tests that need those then skip, saying why).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup_env.sh test,plot,cluster
if [ "${HIERNEAT_SKIP_SYSTEM:-0}" != 1 ]; then
    sudo=""
    if [ "$(id -u)" != 0 ]; then sudo="sudo"; fi
    if ! command -v npm >/dev/null 2>&1; then
        $sudo apt-get update -q
        DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -q --no-install-recommends nodejs npm
    fi
    if ! command -v xvfb-run >/dev/null 2>&1 || ! command -v xdotool >/dev/null 2>&1; then
        $sudo apt-get update -q
        DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -q --no-install-recommends xvfb xauth xdotool
    fi
    bash scripts/install_blender_debian.sh
fi
# bpy 4.2 LTS, the extension's minimum (blender_manifest.toml), beside the venv's 5.0.1, for a representative
# subset of the ops tests (registration, dependencies, panel, rig, bake with legacy F-curves, bake in the
# worker, export, training from Blender); HIERNEAT_BPY_VERSION makes them check which bpy they got.
bpy42=.bpy42
if ! PYTHONPATH="$bpy42" .venv/bin/python -c "import bpy, sys; sys.exit(bpy.app.version[:2] != (4, 2))" >/dev/null 2>&1; then
    rm -rf "$bpy42"
    .venv/bin/python -m pip install -q --disable-pip-version-check --no-deps --target "$bpy42" "bpy==4.2.0"
fi
rc=0
.venv/bin/python -m pytest -q "$@" || rc=$?
if [ "$#" = 0 ]; then
    PYTHONPATH="$bpy42" HIERNEAT_BPY_VERSION=4.2 .venv/bin/python -m pytest -q -p no:cacheprovider \
        tests/ops/test_ops_register.py tests/ops/test_ops_deps.py tests/ops/test_ops_panel.py \
        tests/ops/test_ops_rig.py tests/ops/test_ops_bake.py tests/ops/test_ops_bake_controller.py \
        tests/ops/test_ops_export.py tests/ops/test_ops_train.py || rc=$?
fi
exit $rc
