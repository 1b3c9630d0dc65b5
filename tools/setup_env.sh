#!/usr/bin/env bash
# Creates .venv (Python 3.11, as Blender 4.2 ships) with the dev requirements; quick when already there.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3.11}
if ! command -v "$PY" >/dev/null; then
  echo "error: $PY not found; Blender 4.2's Python is 3.11 (set PYTHON=/path/to/python3.11)" >&2
  exit 2
fi
[ -x .venv/bin/python ] || "$PY" -m venv .venv
if ! .venv/bin/python -c "import bpy, ezc3d, onnxruntime, pytest, matplotlib" 2>/dev/null; then
  .venv/bin/python -m pip install -q --upgrade pip
  .venv/bin/python -m pip install -q -r requirements-dev.txt
fi
