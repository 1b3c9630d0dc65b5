#!/usr/bin/env bash
# The whole test suite: core tests, bad-input tests, and bpy tests that build,
# install and drive the extension. Extra arguments go to pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/setup_env.sh
exec .venv/bin/python -m pytest "$@"
