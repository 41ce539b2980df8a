#!/usr/bin/env bash
# Creates .venv and installs silog with its test tools; a no-op when pyproject.toml is unchanged.
set -euo pipefail
cd "$(dirname "$0")/.."
python=${PYTHON:-python3}
stamp=.venv/.silog-installed
want=$(sha256sum pyproject.toml | cut -d' ' -f1)
if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; then
  exit 0
fi
[ -x .venv/bin/python ] || "$python" -m venv .venv
.venv/bin/python -m pip install --quiet --upgrade pip
# torch is pinned in pyproject.toml (==2.13.0): a CPU wheel, no multi-GB CUDA download.
.venv/bin/python -m pip install --quiet -e ".[dev]"
echo "$want" > "$stamp"
