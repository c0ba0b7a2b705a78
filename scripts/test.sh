#!/usr/bin/env bash
# The test suite, from a fresh machine: builds its own environment, then runs pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup_env.sh test,plot
exec .venv/bin/python -m pytest -q "$@"
