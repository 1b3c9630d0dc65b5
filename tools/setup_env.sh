#!/usr/bin/env bash
# Creates the dev virtual environment (Python 3.11, as Blender 4.2 and 5.0 ship) with
# the dev requirements; quick when already there. ROMO_BPY=5.0.1 makes .venv-bpy5.0.1
# with that bpy instead of 4.2.0, to run the same tests against Blender 5.0.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3.11}
VENV=.venv${ROMO_BPY:+-bpy$ROMO_BPY}
if ! command -v "$PY" >/dev/null; then
  echo "error: $PY not found; Blender's Python is 3.11 (set PYTHON=/path/to/python3.11)" >&2
  exit 2
fi
[ -x "$VENV/bin/python" ] || "$PY" -m venv "$VENV"
# Reinstall only when the requirements changed since the last successful install.
stamp="$(cat requirements.txt requirements-dev.txt; echo "bpy==${ROMO_BPY:-4.2.0}")"
if [ "$(cat "$VENV/.romo-requirements" 2>/dev/null)" != "$stamp" ]; then
  "$VENV/bin/python" -m pip install -q --upgrade pip
  "$VENV/bin/python" -m pip install -q -r requirements-dev.txt "bpy==${ROMO_BPY:-4.2.0}"
  printf '%s' "$stamp" > "$VENV/.romo-requirements"
fi
