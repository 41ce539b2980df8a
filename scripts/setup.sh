#!/usr/bin/env bash
# Creates .venv and installs silog with its test tools (and the viewer check's npm packages when
# npm is present); a no-op when nothing it installs or compiles from has changed.
set -euo pipefail
cd "$(dirname "$0")/.."
python=${PYTHON:-python3}
stamp=.venv/.silog-installed
# The C module is compiled at install, so a change to its source reinstalls too.
want=$(cat pyproject.toml setup.py silog/replay/_chunk_records.c \
  tools/viewer_check/package-lock.json | sha256sum | cut -d' ' -f1)
if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; then
  exit 0
fi
[ -x .venv/bin/python ] || "$python" -m venv .venv
.venv/bin/python -m pip install --quiet --upgrade pip
# torch is pinned in pyproject.toml (==2.13.0): a CPU wheel, no multi-GB CUDA download.
.venv/bin/python -m pip install --quiet -e ".[dev]"
# The viewer check reads logs with the JavaScript libraries Foxglove and Lichtblick use.
if command -v npm >/dev/null 2>&1; then
  npm ci --prefix tools/viewer_check --no-audit --no-fund --loglevel=error
fi
echo "$want" > "$stamp"
