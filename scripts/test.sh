#!/usr/bin/env bash
# Sets everything up and runs the test suite (pytest exits non-zero when no test ran).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
.venv/bin/ruff check .
exec .venv/bin/python -m pytest "$@"
