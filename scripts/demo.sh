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

echo "== 4. relabel with the scene script's ground truth (intents, CoT, VQA), originals untouched"
silog annotate "$out/logs" --out "$out/logs-gt" --annotator import \
    --labels "$out/wod/val_silog_ground_truth.jsonl"

echo "== 5. index the relabelled logs and find long-tail clips"
silog index build "$out/logs-gt" --index "$out/index"
silog query --sql "SELECT intent, count(*) AS clips FROM clips GROUP BY intent ORDER BY clips DESC" \
    --index "$out/index"
silog query "lat_action LIKE 'steer_%' OR intent IN ('yielding', 'avoiding_obstacle')" \
    --index "$out/index" --limit 8 --windows-out "$out/windows.jsonl"

echo "== 6. cut those clips into their own logs"
silog export --windows "$out/windows.jsonl" --out "$out/cuts" --pre-roll 1.0
ls "$out/cuts"

echo "== 7. replay a log over Zenoh (loopback only) to a recorder in a second process"
port=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
silog record "silog/demo/**" --out "$out/recorded.mcap" --listen "tcp/127.0.0.1:$port" --idle 2 &
recorder=$!
silog replay "$first" --publish zenoh --key-prefix silog/demo --connect "tcp/127.0.0.1:$port" \
    --rate 4 --wait-subscribers 10
wait "$recorder"
silog info "$out/recorded.mcap"

echo "== 8. train a tiny SI planner on the relabelled logs and distil it"
silog train "$out/logs-gt" --out "$out/planner" --preset tiny --epochs 3 --cache-dir "$out/cache"
silog distill --teacher "$out/planner" --out "$out/planner-distilled" --epochs 1 \
    --cache-dir "$out/cache"

echo "== 9. plan every log with the CFG teacher (with intent sweeps), then the distilled student"
silog plan "$out/logs-gt" --checkpoint "$out/planner" --run teacher --intent-sweep \
    --out "$out/planned" --cache-dir "$out/cache"
silog plan "$out/planned" --checkpoint "$out/planner-distilled" --run student --distilled \
    --out "$out/planned2" --cache-dir "$out/cache"
silog info "$out/planned2/$(basename "$first")" | grep -E "^/plan/|^topic"

echo "== 10. evaluate both runs (stored in the index), query them, and diff them into a report"
silog index build "$out/planned2" --index "$out/index-planned"
silog eval "$out/planned2" --run teacher --run student --by intent --index "$out/index-planned"
silog query "ade5 > 2" --run student --index "$out/index-planned" --limit 5 || true
silog diff "$out/planned2" --a teacher --b student --worst 5 --report "$out/diff-report" \
    --out "$out/diff.mcap"

echo
echo "Logs are in $out/logs/ (rules labels) and $out/logs-gt/ (ground truth), cuts in $out/cuts/."
echo "Open one in Foxglove or Lichtblick (Image panel: /camera/front/image;"
echo "3D panel: frames odom/base_link, /ego/future_path, /ego/marker)."
echo "Planned logs (runs 'teacher' and 'student' on /plan/<run>/...) are in $out/planned2/,"
echo "the diff report in $out/diff-report/index.html, the diff log in $out/diff.mcap."
