#!/usr/bin/env bash
# The test suite, from a fresh machine: builds its own environment, then runs pytest.
#   - .venv with the test, plot and cluster extras (pytest, bpy 5.0.1, matplotlib, ray)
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
exec .venv/bin/python -m pytest -q "$@"
