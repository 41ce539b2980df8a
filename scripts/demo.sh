#!/usr/bin/env bash
# Sets everything up and runs the demo on the embedded default: a synthetic WOD-E2E validation
# split, converted to MCAP logs, then inspected. Everything lands in demo_out/.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export PATH="$PWD/.venv/bin:$PATH"
out=demo_out
rm -rf "$out"

echo "== 1. synthesize a WOD-E2E validation split (4 sequences, 2 shards)"
silog synth wod --out "$out/wod" --split val --sequences 4 --seed 0 --shards 2

echo "== 2. convert it: one MCAP log per sequence"
silog convert wod "$out/wod" --out "$out/logs" --workers 2

echo "== 3. inspect the first log"
first=$(ls "$out"/logs/*.mcap | head -n 1)
silog info "$first"

echo
echo "Logs are in $out/logs/: open one in Foxglove or Lichtblick (Image panel: /camera/front/image;"
echo "3D panel: frames odom/base_link, /ego/future_path, /ego/marker)."
