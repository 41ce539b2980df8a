"""Index build (incremental), safe queries, presets, windows and export, on real logs."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from mcap.reader import make_reader

from silog.annotate.choice import AnnotatorChoice
from silog.converters.wod.convert import ConvertOptions, convert_wod, log_path
from silog.queries.build import build_index
from silog.queries.engine import IndexQuery, QueryError
from silog.queries.presets import load_presets
from silog.window_cuts import export_windows
from silog.windows import Window, WindowFileError, merge_overlapping, read_windows
from tests.readback import read_metadata
from tests.wod_builders import sequence_frames, write_shards

A, B, C = "a" * 32, "b" * 32, "c" * 32
SILOG = [sys.executable, "-m", "silog"]


@pytest.fixture
def logs(tmp_path: Path) -> Path:
    frames = sequence_frames(A, 30) + sequence_frames(B, 20) + sequence_frames(C, 12)
    labels = tmp_path / "labels.jsonl"
    labels.write_text(
        "\n".join(
            json.dumps(x)
            for x in [
                {"frame_name": f"{A}-010", "intent": "following"},
                {"frame_name": f"{A}-015", "intent": "yielding"},
                {
                    "frame_name": f"{B}-005",
                    "intent": "turning_right",
                },  # overridden: straight motion
            ]
        )
        + "\n"
    )
    convert_wod(
        write_shards(tmp_path / "in", frames, shards=2),
        ConvertOptions(out_dir=tmp_path / "logs", annotator=AnnotatorChoice("import", labels)),
    )
    return tmp_path / "logs"


def _query(index: Path, expression: str, **kwargs) -> list[dict]:
    with IndexQuery(index) as engine:
        return engine.filter(expression, **kwargs).records()


def test_build_and_query_clips(tmp_path: Path, logs: Path) -> None:
    index = tmp_path / "index"
    report = build_index([logs], index)
    assert (report.logs, report.indexed, report.clips) == (3, 3, 6 + 4 + 3)
    rows = _query(index, "intent = 'yielding'")
    assert [(r["sequence_id"], r["clip_index"], r["t_anchor"]) for r in rows] == [(A, 3, 1.5)]
    (row,) = rows
    assert row["t_start"] == 0.0 and row["t_end"] == pytest.approx(2.9)  # clamped to the log
    assert row["lon_action"] == "maintain_speed" and row["intent_source"] == "import"
    assert row["log"] == str(log_path(logs, A).resolve()) and row["split"] == "val"
    overridden = _query(index, "validator_overrode")
    assert [(r["sequence_id"], r["proposed_intent"], r["intent"]) for r in overridden] == [
        (B, "turning_right", "lane_keeping")
    ]
    with IndexQuery(index) as engine:
        assert engine.filter("true", count=True).rows == [(13,)]
        ordered = engine.filter("true", order_by=["-t_anchor", "sequence_id"], limit=2)
        assert [r["t_anchor"] for r in ordered.records()] == [2.5, 2.0]
        logs_table = engine.select(
            "SELECT sequence_id, clip_count, duration FROM logs ORDER BY sequence_id"
        ).rows
        assert logs_table == [
            (A, 6, pytest.approx(2.9)),
            (B, 4, pytest.approx(1.9)),
            (C, 3, pytest.approx(1.1)),
        ]
        assert engine.select("SELECT count(*) FROM predictions").rows == [(0,)]


def test_incremental_rebuild_reads_only_changed_logs_and_drops_removed(
    tmp_path: Path, logs: Path
) -> None:
    index = tmp_path / "index"
    build_index([logs], index)
    again = build_index([logs], index)
    assert (again.indexed, again.unchanged, again.removed) == (0, 3, 0)
    # Replace B's log by one without the imported labels: it must be read again.
    convert_wod(
        [p for p in (tmp_path / "in").iterdir()], ConvertOptions(out_dir=tmp_path / "rules")
    )
    shutil.copy(log_path(tmp_path / "rules", B), log_path(logs, B))
    changed = build_index([logs], index)
    assert (changed.indexed, changed.unchanged) == (1, 2)
    assert _query(index, "validator_overrode") == []
    log_path(logs, C).unlink()
    removed = build_index([logs], index)
    assert (removed.removed, removed.clips) == (1, 10)
    assert _query(index, f"sequence_id = '{C}'") == []
    assert len(list((index / "clips").glob("*.parquet"))) == 2


def test_a_broken_log_is_reported_and_the_rest_indexed(tmp_path: Path, logs: Path) -> None:
    (logs / "broken.mcap").write_bytes(b"\x89MCAP0\r\n" + b"garbage")
    result = subprocess.run(
        [*SILOG, "index", "build", str(logs), "--index", str(tmp_path / "index"), "--json"],
        capture_output=True,
        text=True,
    )
    assert result.returncode == 3
    report = json.loads(result.stdout)
    assert report["indexed"] == 3 and len(report["errors"]) == 1
    assert "broken.mcap" in report["errors"][0]


@pytest.mark.parametrize(
    ("sql", "message"),
    [
        ("SELECT * FROM read_csv('/etc/passwd')", "Permission Error"),
        ("SELECT * FROM read_text('/etc/passwd')", "Permission Error"),
        ("COPY clips TO '/tmp/silog_leak.csv'", "only SELECT is allowed"),
        ("ATTACH '/tmp/silog_other.db' AS other", "only SELECT is allowed"),
        ("INSTALL httpfs", "only SELECT is allowed"),
        ("LOAD httpfs", "only SELECT is allowed"),
        ("SET enable_external_access = true", "only SELECT is allowed"),
        ("SELECT 1; DROP TABLE clips", "exactly one SELECT statement"),
        ("SELECT * FROM 'index.duckdb'", "Permission Error"),
    ],
)
def test_sql_that_reaches_outside_the_index_is_refused(
    tmp_path: Path, logs: Path, sql: str, message: str
) -> None:
    build_index([logs], tmp_path / "index")
    with IndexQuery(tmp_path / "index") as engine, pytest.raises(QueryError, match=message):
        engine.select(sql)
    assert not Path("/tmp/silog_leak.csv").exists()


@pytest.mark.parametrize(
    "expression",
    [
        "1=1) UNION ALL SELECT * FROM read_csv('/etc/passwd') --",
        "intent = 'x'; DROP TABLE clips; --",
        "length(getenv('HOME')) > 0",
    ],
)
def test_filter_injection_is_refused(tmp_path: Path, logs: Path, expression: str) -> None:
    build_index([logs], tmp_path / "index")
    with IndexQuery(tmp_path / "index") as engine, pytest.raises(QueryError):
        engine.filter(expression)
    with IndexQuery(tmp_path / "index") as engine:  # the index is intact afterwards
        assert engine.filter("true", count=True).rows == [(13,)]


def test_bad_sql_gets_duckdbs_message_and_the_columns(tmp_path: Path, logs: Path) -> None:
    build_index([logs], tmp_path / "index")
    with IndexQuery(tmp_path / "index") as engine, pytest.raises(QueryError) as info:
        engine.filter("intnet = 'yielding'")
    text = str(info.value)
    assert 'Referenced column "intnet" not found' in text
    assert "clips (log, log_key, sequence_id" in text and "lon_action" in text
    with IndexQuery(tmp_path / "index") as engine, pytest.raises(QueryError, match="order by"):
        engine.filter("true", order_by=["speed; DROP"])


def test_every_preset_runs(tmp_path: Path, logs: Path) -> None:
    build_index([logs], tmp_path / "index")
    presets = load_presets()
    assert {
        "yielding",
        "unprotected_left_turns",
        "hard_braking",
        "u_turns",
        "reversing_and_parking",
        "avoiding_obstacles",
        "intent_contradicts_route",
        "validator_overrides",
    } <= set(presets)
    with IndexQuery(tmp_path / "index") as engine:
        counts = {n: engine.filter(p.expression, count=True).rows[0][0] for n, p in presets.items()}
    assert counts["yielding"] == 1 and counts["validator_overrides"] == 1
    assert all(p.description for p in presets.values())


def test_cli_query_formats_windows_and_exit_codes(tmp_path: Path, logs: Path) -> None:
    index = tmp_path / "index"
    subprocess.run(
        [*SILOG, "index", "build", str(logs), "--index", str(index)],
        check=True,
        capture_output=True,
    )
    windows = tmp_path / "w.jsonl"
    found = subprocess.run(
        [
            *SILOG,
            "query",
            "intent IN ('yielding', 'following')",
            "--index",
            str(index),
            "--format",
            "json",
            "--windows-out",
            str(windows),
        ],
        capture_output=True,
        text=True,
    )
    assert found.returncode == 0, found.stderr
    assert [r["intent"] for r in json.loads(found.stdout)] == ["following", "yielding"]
    assert [(w.t_start, w.t_end) for w in read_windows(windows)] == [(0.0, 2.9), (0.0, 2.9)]
    csv_out = subprocess.run(
        [*SILOG, "query", "--preset", "yielding", "--index", str(index), "--format", "csv"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert csv_out.stdout.splitlines()[0].startswith("log,log_key,sequence_id")
    nothing = subprocess.run(
        [*SILOG, "query", "intent = 'u_turn'", "--index", str(index)],
        capture_output=True,
        text=True,
    )
    assert nothing.returncode == 1
    bad = subprocess.run(
        [*SILOG, "query", "intent = ", "--index", str(index)], capture_output=True, text=True
    )
    assert bad.returncode == 2 and "available tables and columns" in bad.stderr
    missing = subprocess.run(
        [*SILOG, "query", "true", "--index", str(tmp_path / "none")], capture_output=True, text=True
    )
    assert missing.returncode == 2 and "run `silog index build` first" in missing.stderr
    usage = subprocess.run([*SILOG, "query", "--index", str(index)], capture_output=True, text=True)
    assert usage.returncode == 2


def _messages(path: Path) -> list[tuple[str, int, bytes]]:
    with open(path, "rb") as stream:
        return [
            (c.topic, m.log_time, m.data)
            for _, c, m in make_reader(stream).iter_messages(log_time_order=True)
        ]


def test_export_cuts_windows_with_the_last_message_before_each(tmp_path: Path, logs: Path) -> None:
    source = log_path(logs, A)
    window = Window(str(source), 1.0, 1.5)
    (exported,) = export_windows([window], tmp_path / "cut", pre_roll_s=0.2)
    cut = _messages(exported.path)
    original = _messages(source)
    inside = [m for m in original if 800_000_000 <= m[1] <= 1_500_000_000]
    assert [m for m in cut if m[1] >= 800_000_000] == inside
    before = [m for m in cut if m[1] < 800_000_000]
    topics = {t for t, _, _ in before}
    assert "/tf_static" in topics and "/camera/front/camera_info" in topics
    assert all(m in original for m in before)  # copied as they were, at their own times
    assert {t for t, _, _ in cut} == {t for t, _, _ in original}
    metadata = read_metadata(exported.path)
    assert metadata["export"]["source"] == str(source) and metadata["wod"]["sequence_id"] == A


def test_overlapping_windows_merge_per_log_and_bad_window_files(tmp_path: Path) -> None:
    merged = merge_overlapping(
        [Window("a", 0, 2), Window("b", 1, 2), Window("a", 1.5, 3), Window("a", 4, 5)]
    )
    assert merged == [Window("a", 0, 3), Window("a", 4, 5), Window("b", 1, 2)]
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"log": "x", "t_start": 0, "t_end": 1}\n{"log": "x", "t_start": 2}\n')
    with pytest.raises(WindowFileError, match=r"bad.jsonl:2: needs 'log'"):
        read_windows(bad)


def test_cli_export_round_trip(tmp_path: Path, logs: Path) -> None:
    index = tmp_path / "index"
    subprocess.run(
        [*SILOG, "index", "build", str(logs), "--index", str(index)],
        check=True,
        capture_output=True,
    )
    windows = tmp_path / "w.jsonl"
    subprocess.run(
        [
            *SILOG,
            "query",
            f"sequence_id IN ('{A}', '{B}')",
            "--index",
            str(index),
            "--windows-out",
            str(windows),
        ],
        check=True,
        capture_output=True,
    )
    before = {p: p.stat().st_mtime_ns for p in logs.iterdir()}
    result = subprocess.run(
        [*SILOG, "export", "--windows", str(windows), "--out", str(tmp_path / "cuts"), "--json"],
        capture_output=True,
        text=True,
    )
    assert result.returncode == 0, result.stderr
    files = json.loads(result.stdout)
    assert len(files) == 2  # the clips of each log overlap into one window
    assert {p: p.stat().st_mtime_ns for p in logs.iterdir()} == before
    assert all(Path(f["path"]).stat().st_size > 0 for f in files)
    assert sorted(os.listdir(tmp_path / "cuts")) == [
        f"{A}_00000000-00002900.mcap",
        f"{B}_00000000-00001900.mcap",
    ]
