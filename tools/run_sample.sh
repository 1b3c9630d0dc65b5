#!/usr/bin/env bash
# The main job on the bundled sample capture: writes out/sample/ (a .blend, the
# C3D and a JSON report) and prints the report. Extra arguments go to `process`.
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/setup_env.sh
exec .venv/bin/python -m romo_blender process samples/sample_production.c3d -o out/sample --blend "$@"
