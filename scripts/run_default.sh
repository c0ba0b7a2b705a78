#!/usr/bin/env bash
# The main job on the default rig, from a fresh machine: builds its own environment,
# then runs the pipeline (see `python -m blender_hierneat.sim demo --help`). Output in out/.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup_env.sh plot
exec .venv/bin/python -m blender_hierneat.sim demo --out out "$@"
