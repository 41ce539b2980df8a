"""Query benchmark: `silog query` latency on an index of 1,000,000 clip rows, side by side with
answering the same question by scanning the `/label/clip` channels of real converted logs, plus
full and incremental `silog index build` times over 1,000 small logs, all in one run.

    .venv/bin/python bench/query.py [--fragments 1000] [--rows 1000] [--real-logs 100]

Prints p50/p95 latency (and the number of runs) of typical queries on the 1 M-row index, warm
(one connection reused) and per invocation as the CLI does (open the index, run, close); the
scan of real logs next to the index built from the same logs, with the ratio and the scan's cost
extrapolated to 1 M clips; and the build times.
Targets (the query issue): p50 under 50 ms at 1 M clips; incremental rebuild after touching one
log of 1,000 under 5 s; a full build of 1,000 small logs under a minute.

Data: the 1 M rows are written straight as Parquet fragments (CLIPS/LOGS schemas, one fragment
per log, realistic value distributions) and materialised with `build_database`, as `silog index
build` would after extracting them. The real logs are synthetic WOD-E2E sequences converted by
`convert_wod` (imported ground-truth labels, 2 Hz clips). The 1,000 small logs are byte copies
of those real logs under distinct paths (the index keys logs by path). Generated inputs are
cached under --work keyed by their parameters; indexes are built in a temporary directory there
that is removed at the end.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import duckdb
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from _cache import cached_folder  # noqa: E402

from silog.annotate.choice import AnnotatorChoice  # noqa: E402
from silog.cli.index import CLIP_TABLE_COLUMNS, TABLE_ROWS  # noqa: E402
from silog.converters.wod.convert import ConvertOptions, convert_wod  # noqa: E402
from silog.log_reader import iter_raw_messages  # noqa: E402
from silog.logformat import topics  # noqa: E402
from silog.logformat.taxonomy import (  # noqa: E402
    INTENTS,
    LATERAL_ACTIONS,
    LONGITUDINAL_ACTIONS,
    intent_span,
)
from silog.queries.build import build_database, build_index  # noqa: E402
from silog.queries.engine import IndexQuery  # noqa: E402
from silog.queries.presets import load_presets  # noqa: E402
from silog.queries.tables import CLIPS, LOGS, TABLES, WINDOW_FUTURE_S, WINDOW_PAST_S  # noqa: E402
from silog.schema_decoder import SchemaDecoder  # noqa: E402
from silog.synth import SynthConfig, generate_wod_split  # noqa: E402

P50_TARGET_S = 0.050
INCREMENTAL_TARGET_S = 5.0
MIN_RUNS = 10
QUERY_BUDGET_S = 2.0  # per query and mode, so that heavy queries stop at MIN_RUNS
FULL_BUILD_TARGET_S = 60.0

# The side-by-side question, asked of the scan and of both indexes.
QUESTION = ("yielding", "decelerate")
QUESTION_SQL = f"intent = '{QUESTION[0]}' AND lon_action = '{QUESTION[1]}'"

# ----------------------------------------------------------------------------- 1 M clip rows
# Share of clips per intent in driving data: a few common longitudinal intents, a long tail.
INTENT_SHARE = {
    "cruising": 22.0,
    "lane_keeping": 20.0,
    "following": 16.0,
    "stopping": 6.0,
    "waiting": 6.0,
    "starting": 5.0,
    "accelerating": 5.0,
    "decelerating": 4.0,
    "turning_left": 3.0,
    "turning_right": 3.0,
    "braking": 2.5,
    "lane_change_left": 2.0,
    "lane_change_right": 2.0,
    "yielding": 1.5,
    "merging": 0.8,
    "overtaking": 0.6,
    "avoiding_obstacle": 0.5,
    "u_turn": 0.3,
    "parking": 0.3,
    "reversing": 0.2,
}
# The meta-actions each intent mostly comes with (the rest are spread over all actions).
INTENT_LON = {
    "stopping": "stopping",
    "waiting": "stop",
    "starting": "starting",
    "accelerating": "accelerate",
    "decelerating": "decelerate",
    "braking": "decelerate",
    "yielding": "decelerate",
    "parking": "reverse",
    "reversing": "reverse",
}
INTENT_LAT = {
    "turning_left": "steer_left",
    "turning_right": "steer_right",
    "u_turn": "steer_left",
    "lane_change_left": "nudge_left",
    "lane_change_right": "nudge_right",
    "overtaking": "nudge_left",
    "merging": "nudge_right",
    "avoiding_obstacle": "nudge_left",
    "parking": "reverse_right",
    "reversing": "reverse_left",
}
INTENT_ROUTE = {"turning_left": "GO_LEFT", "turning_right": "GO_RIGHT", "u_turn": "GO_LEFT"}
ROUTES = ("GO_STRAIGHT", "GO_LEFT", "GO_RIGHT")
CLUSTERS = (
    "Construction",
    "Interections",
    "Pedestrian",
    "Cyclist",
    "Multi-Lane Maneuvers",
    "Single-Lane Maneuvers",
    "Cut_ins",
    "Foreign Object Debris",
    "Special Vehicles",
    "Spotlight",
    "Others",
)
JUDGE = {
    "cruising": "steady speed, free road ahead",
    "lane_keeping": "holding the lane through the curve",
    "following": "the lead vehicle sets the pace at a safe gap",
    "yielding": "a pedestrian is on the crosswalk ahead, so the ego gives way",
    "braking": "the car ahead brakes hard; the gap closes quickly",
}
PLAN = {
    "cruising": "Hold the lane and the current speed.",
    "following": "1. Match the lead vehicle's speed; 2. keep a 2 s gap; 3. watch its brake lights.",
    "yielding": "1. Slow down before the crosswalk; 2. stop if needed; 3. go once it is clear.",
}


def _codes(names: tuple[str, ...], mapping: dict[str, str], default: str) -> np.ndarray:
    return np.array([names.index(mapping.get(i, default)) for i in INTENTS])


def clip_fragment(rng: np.random.Generator, number: int, rows: int) -> tuple[pa.Table, pa.Table]:
    """The clips and logs rows of one synthetic log of ``rows`` 2 Hz clips."""
    sequence_id = hashlib.blake2b(f"seq{number}".encode(), digest_size=16).hexdigest()
    split = "val" if number % 5 else "training"
    log = f"/data/wod/{split}/{sequence_id}.mcap"
    key = hashlib.blake2b(log.encode(), digest_size=8).hexdigest()
    cluster = CLUSTERS[int(rng.integers(len(CLUSTERS)))]
    annotator = "vlm" if rng.random() < 0.7 else "rules"

    share = np.array([INTENT_SHARE[i] for i in INTENTS])
    intent = rng.choice(len(INTENTS), size=rows, p=share / share.sum())
    kin = rng.random(rows) >= 0.02  # clips at a log's end have no future: no kinematics
    lon = np.where(
        rng.random(rows) < 0.8,
        _codes(LONGITUDINAL_ACTIONS, INTENT_LON, "maintain_speed")[intent],
        rng.integers(len(LONGITUDINAL_ACTIONS), size=rows),
    )
    lon = np.where((intent == INTENTS.index("yielding")) & (rng.random(rows) < 0.3), 0, lon)
    lat = np.where(
        rng.random(rows) < 0.85,
        _codes(LATERAL_ACTIONS, INTENT_LAT, "maintain")[intent],
        rng.integers(len(LATERAL_ACTIONS), size=rows),
    )
    route = np.where(
        rng.random(rows) < 0.9,
        _codes(ROUTES, INTENT_ROUTE, "GO_STRAIGHT")[intent],
        rng.integers(len(ROUTES), size=rows),
    )
    route = np.where(rng.random(rows) < 0.25, rng.integers(len(ROUTES), size=rows), route)
    lon_name = np.array(LONGITUDINAL_ACTIONS)[lon]
    speed_start = np.clip(rng.gamma(3.0, 3.0, rows), 0.0, 35.0)
    speed_start = np.where(np.isin(lon_name, ["starting", "stop"]), rng.random(rows), speed_start)
    delta = np.select(
        [lon_name == "accelerate", lon_name == "decelerate", lon_name == "stopping"],
        [rng.gamma(2.0, 2.0, rows), -rng.gamma(2.0, 2.5, rows), -speed_start],
        rng.normal(0.0, 0.3, rows),
    )
    delta = np.where(lon_name == "starting", rng.gamma(2.0, 1.5, rows), delta)
    speed_end = np.clip(speed_start + delta, 0.0, 40.0)
    heading = np.select(
        [
            np.array(LATERAL_ACTIONS)[lat] == "steer_left",
            np.array(LATERAL_ACTIONS)[lat] == "steer_right",
        ],
        [rng.normal(80.0, 20.0, rows), rng.normal(-80.0, 20.0, rows)],
        rng.normal(0.0, 2.0, rows),
    )
    forward = (speed_start + speed_end) * 1.5
    lateral = rng.normal(0.0, 0.8, rows) + heading / 40.0
    overrode = rng.random(rows) < 0.03
    rule_intent = np.where(rng.random(rows) < 0.8, intent, rng.integers(len(INTENTS), size=rows))
    proposed = np.where(overrode, rng.integers(len(INTENTS), size=rows), intent)
    rated = np.zeros(rows, dtype=bool)
    rated[int(rng.integers(rows))] = True

    names = np.array(INTENTS)
    intent_s = np.where(kin, names[intent], "")
    frame_index = np.arange(rows, dtype=np.int32) * 5
    t_anchor = frame_index * 0.1
    duration = (rows * 5 - 1) * 0.1
    cot = [
        ""
        if not k
        else (
            f"Perceive: Ego moves at {s0:.1f} m/s in {cluster.lower()} traffic; the route "
            f"command is {r}. Predict: Over the next 3 s the ego reaches {s1:.1f} m/s, covering "
            f"{f:.1f} m forward and {la:.1f} m to the left, heading change {h:+.0f} deg. Judge: "
            f"Kinematics say {lo} and {lt}: {JUDGE.get(i, 'consistent with ' + i)}. Plan: "
            f"{PLAN.get(i, 'Keep the manoeuvre going and watch the surrounding road users.')} "
            f"{intent_span(i)}"
        )
        for k, s0, s1, f, la, h, r, lo, lt, i in zip(
            kin.tolist(),
            speed_start.tolist(),
            speed_end.tolist(),
            forward.tolist(),
            lateral.tolist(),
            heading.tolist(),
            np.array(ROUTES)[route].tolist(),
            lon_name.tolist(),
            np.array(LATERAL_ACTIONS)[lat].tolist(),
            intent_s.tolist(),
            strict=True,
        )
    ]
    source = np.where(overrode, "rules", annotator)
    columns = {
        "log": [log] * rows,
        "log_key": [key] * rows,
        "sequence_id": [sequence_id] * rows,
        "split": [split] * rows,
        "scenario_cluster": [cluster] * rows,
        "clip_index": np.arange(rows, dtype=np.int32),
        "frame_name": [f"{sequence_id}-{i:03d}" for i in frame_index.tolist()],
        "frame_index": frame_index,
        "t_anchor": t_anchor,
        "t_start": np.maximum(0.0, t_anchor - WINDOW_PAST_S),
        "t_end": np.minimum(duration, t_anchor + WINDOW_FUTURE_S),
        "route_command": np.array(ROUTES)[route],
        "has_kinematics": kin,
        "lon_action": np.where(kin, lon_name, ""),
        "lat_action": np.where(kin, np.array(LATERAL_ACTIONS)[lat], ""),
        "intent": intent_s,
        "intent_source": np.where(kin, source, ""),
        "rule_intent": np.where(kin, names[rule_intent], ""),
        "needs_llm": rng.random(rows) < 0.3,
        "validator_overrode": overrode & kin,
        "proposed_intent": np.where(kin, names[proposed], ""),
        "confidence": np.where(
            annotator == "rules", 0.5, np.clip(rng.beta(8.0, 2.0, rows), 0.0, 1.0)
        ).astype(np.float32),
        "annotator": [annotator] * rows,
        "speed_start": np.where(kin, speed_start, 0.0).astype(np.float32),
        "speed_end": np.where(kin, speed_end, 0.0).astype(np.float32),
        "heading_change": np.where(kin, heading, 0.0).astype(np.float32),
        "lateral_offset": np.where(kin, lateral, 0.0).astype(np.float32),
        "forward_offset": np.where(kin, forward, 0.0).astype(np.float32),
        "has_rated_trajectories": rated,
        "cot_text": cot,
        "vqa_count": np.where(annotator == "vlm", rng.integers(0, 7, rows), 0).astype(np.int32),
        "counterfactual_group": [""] * rows,
        "counterfactual_variant": [""] * rows,
        "counterfactual_decision": np.zeros(rows, dtype=bool),
    }
    clips = pa.table(
        {name: pa.array(columns[name], CLIPS.field(name).type) for name in CLIPS.names}
    )
    log_row = {
        "log": log,
        "log_key": key,
        "content_hash": hashlib.blake2b(log.encode(), digest_size=16).hexdigest(),
        "size_bytes": int(rows * 2.5e6),
        "sequence_id": sequence_id,
        "split": split,
        "scenario_cluster": cluster,
        "start": 0.0,
        "end": duration,
        "duration": duration,
        "message_count": rows * 5 * 25,
        "clip_count": rows,
        "topics": sorted([topics.LABEL_CLIP, "/camera/front/image", "/ego/state", "/tf"]),
        "annotator": annotator,
    }
    return clips, pa.Table.from_pylist([log_row], schema=LOGS)


def make_rows(work: Path, fragments: int, rows: int) -> Path:
    """An index directory of ``fragments`` x ``rows`` clip rows (fragments only, no database)."""

    def build(folder: Path) -> None:
        for table in TABLES:
            (folder / table).mkdir(parents=True)
        rng = np.random.default_rng(7)
        for number in range(fragments):
            clips, log_row = clip_fragment(rng, number, rows)
            key = log_row.column("log_key")[0].as_py()
            pq.write_table(clips, folder / "clips" / f"{key}.parquet", compression="zstd")
            pq.write_table(log_row, folder / "logs" / f"{key}.parquet", compression="zstd")

    return cached_folder(work / f"rows_{fragments}x{rows}_seed7", build)


# ----------------------------------------------------------------------------- real logs
def make_real_logs(work: Path, sequences: int, frames: int) -> list[Path]:
    """Synthetic WOD-E2E sequences converted to silog logs (shards removed once converted)."""

    def build(folder: Path) -> str:
        generate_wod_split(
            SynthConfig(
                out_dir=folder / "shards",
                split="val",
                sequences=sequences,
                seed=7,
                shards=4,
                image_size=(32, 36),
                frames_per_sequence=frames,
            )
        )
        labels = folder / "shards" / "val_silog_ground_truth.jsonl"
        report = convert_wod(
            [folder / "shards"],
            ConvertOptions(
                out_dir=folder / "logs",
                workers=2,
                annotator=AnnotatorChoice("import", labels=labels),
            ),
        )
        if report.sequences_written != sequences:
            raise SystemExit(f"conversion wrote {report.sequences_written} of {sequences} logs")
        shutil.rmtree(folder / "shards")
        return f"conversion {report.seconds:.1f} s"

    folder = cached_folder(work / f"real_{sequences}x{frames}_32x36_seed7", build)
    return sorted((folder / "logs").glob("*.mcap"))


def scan_logs(logs: list[Path], intent: str, lon_action: str, *, decode: bool = True) -> tuple:
    """The question answered without an index: read every log's /label/clip channel, decode
    each message with the log's schema and keep the matching clips. Returns (matches, clips)."""
    decoder = SchemaDecoder()
    matches: list[tuple[str, int]] = []
    clips = 0
    for path in logs:
        for schema, _, message in iter_raw_messages(path, topics=[topics.LABEL_CLIP]):
            clips += 1
            if not decode or schema is None:
                continue
            label = decoder.decode(schema.name, schema.data.decode(), message.data)
            if label.intent == intent and label.lon_action == lon_action:
                matches.append((str(path), label.clip_index))
    return matches, clips


# ----------------------------------------------------------------------------- measuring
def timed(
    function: Callable[[], object], runs: int, warmup: int = 1, budget_s: float | None = None
) -> tuple[list[float], object]:
    """Times of up to ``runs`` calls after ``warmup``; with ``budget_s``, stops once that much
    time is spent (after at least ``MIN_RUNS``)."""
    result = None
    for _ in range(warmup):
        result = function()
    times: list[float] = []
    while len(times) < runs:
        started = time.perf_counter()
        result = function()
        times.append(time.perf_counter() - started)
        if budget_s is not None and len(times) >= MIN_RUNS and sum(times) > budget_s:
            break
    return times, result


def pct(times: list[float], q: float) -> float:
    return float(np.percentile(times, q))


def ms(seconds: float) -> str:
    return f"{seconds * 1e3:8.1f}"


def typical_queries() -> list[tuple[str, Callable[[IndexQuery], object]]]:
    """The calls `silog query` makes: the table view fetches its columns and first rows."""
    braking = load_presets()["hard_braking"].expression
    table = list(CLIP_TABLE_COLUMNS)

    def shown(expression: str) -> Callable[[IndexQuery], object]:
        return lambda q: q.filter(expression, columns=table, limit=TABLE_ROWS + 1)

    return [
        ("query intent='yielding' (table view)", shown("intent = 'yielding'")),
        (f"query {QUESTION_SQL}", shown(QUESTION_SQL)),
        ("query --preset hard_braking", shown(braking)),
        ("query --count intent='yielding'", lambda q: q.filter("intent = 'yielding'", count=True)),
        (
            "query validator_overrode --order-by -speed_start --limit 20",
            lambda q: q.filter(
                "validator_overrode", order_by=["-speed_start"], limit=20, columns=table
            ),
        ),
        (
            "query --sql: intent, count(*) group by intent",
            lambda q: q.select("SELECT intent, count(*) AS clips FROM clips GROUP BY intent"),
        ),
        (
            "query intent='yielding' --format json (every row and column)",
            lambda q: q.filter("intent = 'yielding'"),
        ),
    ]


# Not what the CLI runs: where the time of the queries above goes.
VIEW_COLUMNS = (
    "log, t_start, t_end, sequence_id, clip_index, t_anchor, route_command, lon_action, "
    "lat_action, intent, intent_source, speed_start, speed_end"
)
DIAGNOSTICS: list[tuple[str, Callable[[IndexQuery], object]]] = [
    (
        "intent='yielding', only the table view's columns",
        lambda q: q.select(
            f"SELECT {VIEW_COLUMNS} FROM clips WHERE intent = 'yielding' ORDER BY log, t_anchor"
        ),
    ),
    (
        "intent='yielding', all columns but cot_text",
        lambda q: q.select(
            "SELECT * EXCLUDE (cot_text) FROM clips WHERE intent = 'yielding' "
            "ORDER BY log, t_anchor"
        ),
    ),
    ("SELECT 1 (open + close, nothing read)", lambda q: q.select("SELECT 1")),
]


def query_latency(
    index_dir: Path, query: Callable[[IndexQuery], object], runs: int
) -> tuple[list[float], list[float], int]:
    """(warm times, per-invocation times, rows returned)."""
    with IndexQuery(index_dir, timeout_s=None) as engine:
        warm, result = timed(lambda: query(engine), runs, budget_s=QUERY_BUDGET_S)

    def invocation() -> object:
        with IndexQuery(index_dir, timeout_s=None) as engine:
            return query(engine)

    cold, _ = timed(invocation, runs, budget_s=QUERY_BUDGET_S)
    return warm, cold, len(result.rows)  # type: ignore[attr-defined]


def cli_seconds(index_dir: Path, expression: str, runs: int) -> float | None:
    """Median wall time of a whole `silog query --count` process (interpreter start included)."""
    times = []
    for _ in range(runs):
        started = time.perf_counter()
        result = subprocess.run(
            [
                sys.executable,
                "-m",
                "silog",
                "query",
                "--index",
                str(index_dir),
                "--count",
                expression,
            ],
            capture_output=True,
            cwd=ROOT,
        )
        times.append(time.perf_counter() - started)
        if result.returncode != 0:
            return None
    return float(np.median(times))


def disk_mb(folder: Path) -> float:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file()) / 1e6


def verdict(ok: bool) -> str:
    return "met" if ok else "MISSED"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--fragments", type=int, default=1000, help="logs of the 1 M-row index")
    parser.add_argument("--rows", type=int, default=1000, help="clips per log of that index")
    parser.add_argument("--real-logs", type=int, default=100, help="converted logs to scan")
    parser.add_argument("--frames", type=int, default=60, help="10 Hz frames per real log")
    parser.add_argument("--small-logs", type=int, default=1000, help="logs of the build test")
    parser.add_argument("--runs", type=int, default=30, help="timed runs per query and mode")
    parser.add_argument("--work", type=Path, default=ROOT / "bench_out" / "query")
    args = parser.parse_args()
    args.work.mkdir(parents=True, exist_ok=True)
    total = args.fragments * args.rows
    print(
        f"data: {args.fragments} logs x {args.rows} clips = {total:,} clip rows; "
        f"{args.real_logs} real logs x {args.frames} frames; {args.small_logs} small logs; "
        f"{os.cpu_count()} cores"
    )
    rows_dir = make_rows(args.work, args.fragments, args.rows)
    real = make_real_logs(args.work, args.real_logs, args.frames)
    summary: list[tuple[str, str, str]] = []

    # 1. The 1 M-row index: materialise, then the typical queries.
    started = time.perf_counter()
    clip_count = build_database(rows_dir)
    database_s = time.perf_counter() - started
    touched = sorted((rows_dir / "clips").glob("*.parquet"))[0]
    os.utime(touched)
    started = time.perf_counter()
    build_database(rows_dir, changed={touched.stem}, removed=set())
    incremental_1m_s = time.perf_counter() - started
    print(
        f"\n1. index of {clip_count:,} clips: build_database {database_s:.1f} s "
        f"(fragments {disk_mb(rows_dir / 'clips'):.0f} MB, "
        f"index.duckdb {(rows_dir / 'index.duckdb').stat().st_size / 1e6:.0f} MB); "
        f"replacing one log's rows: {incremental_1m_s:.2f} s"
    )
    print(f"{'query':58}{'rows':>8}{'warm p50':>9}{'p95':>9}{'call p50':>9}{'p95':>9}  runs")
    worst_warm = worst_call = 0.0
    question_call = 0.0
    for label, query in typical_queries():
        warm, call, returned = query_latency(rows_dir, query, args.runs)
        if "--format json" not in label:  # a bulk export, not an interactive question
            worst_warm = max(worst_warm, pct(warm, 50))
            worst_call = max(worst_call, pct(call, 50))
        if label.endswith(QUESTION_SQL):
            question_call = pct(call, 50)
        print(
            f"{label:58}{returned:8d} {ms(pct(warm, 50))} {ms(pct(warm, 95))} "
            f"{ms(pct(call, 50))} {ms(pct(call, 95))}  {len(warm)}+{len(call)}"
        )
    print("where the time goes (not counted for the target):")
    for label, query in DIAGNOSTICS:
        warm, call, returned = query_latency(rows_dir, query, args.runs)
        print(
            f"  {label:56}{returned:8d} {ms(pct(warm, 50))} {ms(pct(warm, 95))} "
            f"{ms(pct(call, 50))} {ms(pct(call, 95))}  {len(warm)}+{len(call)}"
        )
    print(
        f"(ms; warm: one IndexQuery reused; call: open IndexQuery + run + close each time, as one "
        f"`silog query` does after its imports; duckdb {duckdb.__version__}, "
        f"{QUERY_BUDGET_S:g} s per query and mode, at least {MIN_RUNS} runs)"
    )
    process = cli_seconds(rows_dir, "intent = 'yielding'", 3)
    print(
        "whole `silog query --count` process, interpreter start and imports included: "
        + (f"{process * 1e3:.0f} ms (median of 3)" if process is not None else "n/a (failed)")
    )
    summary.append(
        (
            f"p50 < 50 ms at {total / 1e6:g} M clips, warm",
            f"worst {worst_warm * 1e3:.1f} ms",
            verdict(worst_warm < P50_TARGET_S),
        )
    )
    summary.append(
        (
            f"p50 < 50 ms at {total / 1e6:g} M clips, per call",
            f"worst {worst_call * 1e3:.1f} ms",
            verdict(worst_call < P50_TARGET_S),
        )
    )
    (rows_dir / "index.duckdb").unlink()

    with tempfile.TemporaryDirectory(dir=args.work) as scratch:
        scratch_path = Path(scratch)

        # 2. Side by side: scanning the label channels vs the index of the same logs.
        real_index = scratch_path / "real_index"
        build_index(real, real_index)
        scan_times, (matches, scanned) = timed(lambda: scan_logs(real, *QUESTION), 3, warmup=1)
        read_times, _ = timed(lambda: scan_logs(real, *QUESTION, decode=False), 3, warmup=0)
        with IndexQuery(real_index, timeout_s=None) as engine:
            index_warm, result = timed(lambda: engine.filter(QUESTION_SQL), args.runs)

        def invocation() -> object:
            with IndexQuery(real_index, timeout_s=None) as engine:
                return engine.filter(QUESTION_SQL)

        index_call, _ = timed(invocation, args.runs)
        found = len(result.rows)  # type: ignore[attr-defined]
        scan_s, read_s = float(np.median(scan_times)), float(np.median(read_times))
        per_million = scan_s / scanned * 1e6
        print(
            f"\n2. {QUESTION_SQL!r} over {len(real)} real logs ({scanned} clips, "
            f"{sum(p.stat().st_size for p in real) / 1e6:.0f} MB)"
        )
        print(f"{'':58}{'ms':>9}{'matches':>9}{'vs index':>10}")
        index_p50 = pct(index_call, 50)
        for label, seconds, hits in (
            ("scan /label/clip, decode + filter (median of 3)", scan_s, len(matches)),
            ("  of which reading the channel only", read_s, None),
            ("index query, warm p50", pct(index_warm, 50), found),
            ("index query, per call p50", index_p50, found),
        ):
            print(
                f"{label:58} {ms(seconds)}{'' if hits is None else f'{hits:9d}':>9}"
                f"{seconds / index_p50:9.1f}x"
            )
        if len(matches) != found:
            print(f"  MISMATCH: the scan found {len(matches)} clips, the index {found}")
        print(
            f"scan extrapolated to 1 M clips: {per_million:.0f} s; the {total / 1e6:g} M-row index "
            f"answers it in {question_call * 1e3:.1f} ms per call "
            f"({per_million / question_call:,.0f}x)"
        )
        print(
            "(the real logs have 32x36 images and one chunk each: reading the label channel "
            "decompresses the chunks it shares with every other topic, so on full-size logs the "
            "scan costs far more per clip)"
        )
        summary.append(
            (
                "scan vs index, same logs (per call p50)",
                f"{scan_s * 1e3:.0f} vs {index_p50 * 1e3:.1f} ms",
                f"{scan_s / index_p50:.0f}x",
            )
        )

        # 3. Build times over small logs: full, no change, one log touched.
        small = scratch_path / "small"
        small.mkdir()
        for number in range(args.small_logs):
            source = real[number % len(real)]
            shutil.copyfile(source, small / f"{number:04d}_{source.name}")
        small_logs = sorted(small.glob("*.mcap"))
        small_mb = sum(p.stat().st_size for p in small_logs) / 1e6
        index_dir = scratch_path / "small_index"
        full = build_index([small], index_dir)
        again = build_index([small], index_dir)
        touched = small_logs[len(small_logs) // 2]
        replacement = next(p for p in real if p.name not in touched.name)
        shutil.copyfile(replacement, touched)  # new content (another sequence), new mtime
        incremental = build_index([small], index_dir)
        started = time.perf_counter()
        build_database(index_dir)
        database_only = time.perf_counter() - started
        print(
            f"\n3. build_index over {len(small_logs)} small logs ({small_mb:.0f} MB, "
            f"{full.clips} clips)"
        )
        print(f"{'':58}{'s':>9}{'read':>7}{'unchanged':>10}{'target':>9}")
        for label, report, target in (
            ("full build", full, FULL_BUILD_TARGET_S),
            ("rebuild, nothing changed", again, None),
            ("rebuild after touching one log", incremental, INCREMENTAL_TARGET_S),
        ):
            mark = "" if target is None else ("< " + f"{target:g}")
            print(
                f"{label:58}{report.seconds:9.2f}{report.indexed:7d}{report.unchanged:10d}{mark:>9}"
            )
        print(f"  full build per log: {full.seconds / len(small_logs) * 1e3:.1f} ms")
        print(
            "  build_database alone (all fragments -> index.duckdb), part of every build: "
            f"{database_only:.2f} s"
        )
        summary.append(
            (
                f"full build, {len(small_logs)} small logs < 60 s",
                f"{full.seconds:.1f} s",
                verdict(full.seconds < FULL_BUILD_TARGET_S),
            )
        )
        summary.append(
            (
                f"incremental, 1 of {len(small_logs)} touched < 5 s",
                f"{incremental.seconds:.2f} s",
                verdict(incremental.seconds < INCREMENTAL_TARGET_S and incremental.indexed == 1),
            )
        )
        summary.append(("rebuild, nothing changed", f"{again.seconds:.2f} s", ""))

    print("\nsummary")
    for label, value, result in summary:
        print(f"  {label:46}{value:>22}  {result}")


if __name__ == "__main__":
    main()
