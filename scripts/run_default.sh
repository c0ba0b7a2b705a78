#!/usr/bin/env bash
# The main job on the default rig, from a fresh machine: builds its own environment, then
#   1. python -m blender_hierneat.sim demo: model -> rest-pose check -> train the hierarchy until each
#      module meets its behaviour target (its budget a cap), then the baseline for the same wall time
#      -> evaluate both -> fitness plot (saying which run met which target)
#   2. headless Blender (bpy from PyPI): bake the trained controller onto the default humanoid
#      standing under pushes and reaching for a moving target -> .blend, .glb, .fbx and a picture
# Everything lands in out/. Extra arguments go to the demo (e.g. --budget quick for a toy run).
# A missed target is one line in the output; the job still finishes.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup_env.sh plot,blender
.venv/bin/python -m blender_hierneat.sim demo --out out "$@"
.venv/bin/python blender_hierneat/headless.py --add-humanoid --frames 1 300 --fps 30 \
    --add-target -0.3 -0.4 1.3 -0.15 -0.45 1.5 --controller out/controller_hierarchical.json \
    --bake --pushes --reach --save out/humanoid.blend --export out/humanoid.glb --export out/humanoid.fbx \
    --render out/humanoid.png
echo "done: out/humanoid.blend out/humanoid.glb out/humanoid.fbx out/humanoid.png out/fitness.png out/evaluate.json"
