"""Issue 19's reproducers (shards, workers, checkpoints, label files, mapping YAML, index and
query), each as a regression test on real files through the real commands."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import duckdb
import pytest
import torch
from click.testing import CliRunner

from silog.annotate.imported import LabelFileError, load_label_file
from silog.cli import main
from silog.converters.rosbag.mapping import MappingError, load_mapping
from silog.converters.wod.catalog import catalog_split
from silog.converters.wod.codec import encode_frame
from silog.converters.wod.convert import ConvertOptions, convert_wod, log_path
from silog.converters.wod.issues import IssueKind, StrictModeError
from silog.converters.wod.splits import shard_name
from silog.converters.wod.tfrecord import encode_record
from silog.log_reader import is_complete_mcap
from silog.output_lock import output_lock
from silog.planner.checkpoint import MANIFEST, STATE_JSON, CheckpointError, load_checkpoint
from silog.planner.checkpoint import load_train_state as restore_train_state
from silog.planner.manifest import with_digest
from tests.hostile_builders import tiny_checkpoint, train_state
from tests.rosbag_builders import write_bag, write_mapping
from tests.wod_builders import sequence_frames, write_shards

A, B = "a" * 32, "b" * 32
SILOG = [sys.executable, "-m", "silog"]


def _cli(*args: object) -> tuple[int, str]:
    result = CliRunner().invoke(main, [str(a) for a in args])
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        raise result.exception  # a traceback: the test fails with it
    return result.exit_code, result.output


def _shard(path: Path, frames_and_damage: list[tuple[bytes, bool]]) -> Path:
    """Records in this order; a damaged one has its frame name's index flipped after its CRC
    was computed (so the name lies and the data CRC fails)."""
    blob = b""
    for payload, damaged in frames_and_damage:
        record = bytearray(encode_record(payload))
        if damaged:
            at = bytes(record).find(f"{A}-003".encode()) + len(A) + 3
            record[at] = ord("5")  # "-003" -> "-005": now it claims a good frame's name
        blob += bytes(record)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(blob)
    return path


# ------------------------------------------------------------------------------------------------
# shards


@pytest.mark.parametrize("damaged_first", [True, False], ids=["damaged-first", "good-first"])
def test_flipped_digit_in_a_frame_name_never_drops_the_good_frame(
    tmp_path: Path, damaged_first: bool
) -> None:
    frames = [encode_frame(f) for f in sequence_frames(A, 6)]
    order = [(frames[i], i == 3) for i in range(6)]
    if damaged_first:  # the damaged copy of "-005" comes before the good one
        order = [order[3], *order[:3], *order[4:]]
    shard = _shard(tmp_path / "in" / shard_name("val", 0, 1), order)
    catalog = catalog_split([shard])
    assert [r.index for r in catalog.sequences[A]] == [0, 1, 2, 4, 5]  # the good -005 is kept
    kinds = sorted(i.kind.value for i in catalog.issues)
    assert kinds == ["corrupt_data", "missing_frames"]  # no "duplicate_frame"
    corrupt = next(i for i in catalog.issues if i.kind is IssueKind.CORRUPT_DATA)
    damaged_offset = 0 if damaged_first else sum(len(encode_record(f)) for f in frames[:3])
    assert corrupt.offset == damaged_offset and corrupt.path == str(shard)

    with pytest.raises(StrictModeError) as info:  # --strict blames the damaged copy
        catalog_split([shard], strict=True)
    assert info.value.issue.kind is IssueKind.CORRUPT_DATA
    assert info.value.issue.offset == damaged_offset


def test_a_cut_at_a_record_boundary_that_loses_frame_000_is_reported(tmp_path: Path) -> None:
    shards = write_shards(tmp_path / "in", sequence_frames(A, 8) + sequence_frames(B, 8), 2)
    # Cut the shard holding A's frame 000 just before that record: it looks whole.
    for shard in shards:
        data = shard.read_bytes()
        at = data.find(f"{A}-000".encode())
        if at >= 0:
            start = max(i for i in range(at) if _is_record_start(data, i))
            cut = shard
            shard.write_bytes(data[:start])
    code, output = _cli("convert", "wod", tmp_path / "in", "--out", tmp_path / "out", "--json")
    assert code == 3
    report = json.loads(output[output.index("{") :])
    (issue,) = [i for i in report["issues"] if i["frame"] == A]
    assert issue["kind"] == "missing_frames" and "0" in issue["message"]
    assert str(cut) in issue["path"]  # the cut shard is named


def _is_record_start(data: bytes, offset: int) -> bool:
    from silog.converters.wod.tfrecord import HEADER_SIZE, masked_crc32c

    head = data[offset : offset + HEADER_SIZE]
    return len(head) == HEADER_SIZE and masked_crc32c(head[:8]) == int.from_bytes(
        head[8:], "little"
    )


def test_a_mid_record_cut_blames_the_cut_shard(tmp_path: Path) -> None:
    shards = write_shards(tmp_path / "in", sequence_frames(A, 12), shards=3)
    shards[2].write_bytes(shards[2].read_bytes()[:-100])
    report = convert_wod(shards, ConvertOptions(out_dir=tmp_path / "out"))
    missing = [i for i in report.issues if i.kind is IssueKind.MISSING_FRAMES]
    assert missing and all(i.path == str(shards[2]) for i in missing)


def test_all_empty_shards_are_named(tmp_path: Path) -> None:
    (tmp_path / "in").mkdir()
    empty = [tmp_path / "in" / shard_name("val", n, 2) for n in range(2)]
    for path in empty:
        path.write_bytes(b"")
    code, output = _cli("convert", "wod", tmp_path / "in", "--out", tmp_path / "out")
    assert code == 1 and "every shard is empty" in output
    assert all(str(p) in output.replace("\n", "") for p in empty)


@pytest.mark.parametrize("value", [["x"], 7, {"scenario_cluster": 3}, None])
def test_a_scenario_cluster_that_is_not_a_string_is_a_located_error(
    tmp_path: Path, value: object
) -> None:
    write_shards(tmp_path / "in", sequence_frames(A, 3), shards=1)
    side = tmp_path / "in" / "val_sequence_name_to_scenario_cluster.json"
    side.write_text(json.dumps({A: value}))
    code, output = _cli("convert", "wod", tmp_path / "in", "--out", tmp_path / "out")
    assert code == 1 and f"{side}: {A}: a scenario cluster must be a string" in output
    assert not (tmp_path / "out").exists()  # nothing was written


def test_shards_matching_no_split_warn(tmp_path: Path) -> None:
    (tmp_path / "in").mkdir()
    records = b"".join(encode_record(encode_frame(f)) for f in sequence_frames(A, 3))
    (tmp_path / "in" / "drive.tfrecord").write_bytes(records)
    code, output = _cli("convert", "wod", tmp_path / "in", "--out", tmp_path / "out")
    assert code == 0 and "no shard name starts with a split name" in output


# ------------------------------------------------------------------------------------------------
# workers and the output lock


def _children(pid: int) -> list[int]:
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                found.append(int(entry.name))
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads /proc")
def test_workers_and_the_resource_tracker_exit_when_the_parent_is_killed(tmp_path: Path) -> None:
    ids = [f"{n:032x}" for n in range(6)]
    write_shards(tmp_path / "in", [f for i in ids for f in sequence_frames(i, 40)], shards=2)
    out = tmp_path / "out"
    command = [*SILOG, "convert", "wod", tmp_path / "in", "--out", out, "--workers", "2"]
    parent = subprocess.Popen(list(map(str, command)), stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        children: list[int] = []
        while time.monotonic() < deadline and parent.poll() is None:
            children = _children(parent.pid)
            if len(children) >= 3 and list(out.glob(".*.partial")):  # 2 workers + tracker
                break
            time.sleep(0.05)
        assert parent.poll() is None, "finished before it could be killed; make it bigger"
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait()
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and any(_alive(c) for c in children):
            time.sleep(0.05)
        assert not any(_alive(c) for c in children), "orphans still running"
    finally:
        if parent.poll() is None:
            parent.kill()
    # The next run takes the folder over and finishes every log.
    code, _ = _cli("convert", "wod", tmp_path / "in", "--out", out, "--resume")
    assert code == 0 and all(is_complete_mcap(log_path(out, i)) for i in ids)
    assert not list(out.glob(".*partial"))


def test_a_second_run_into_a_locked_folder_fails_clearly(tmp_path: Path) -> None:
    write_shards(tmp_path / "in", sequence_frames(A, 3), shards=1)
    with output_lock(tmp_path / "out"):
        code, output = _cli("convert", "wod", tmp_path / "in", "--out", tmp_path / "out")
    assert code == 1 and "another silog run" in output and "is writing into this folder" in output
    assert not list((tmp_path / "out").glob("*.mcap"))
    code, _ = _cli("convert", "wod", tmp_path / "in", "--out", tmp_path / "out")
    assert code == 0 and sorted(p.name for p in (tmp_path / "out").iterdir()) == [f"{A}.mcap"]


# ------------------------------------------------------------------------------------------------
# checkpoints


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tiny_checkpoint(tmp_path_factory.mktemp("checkpoint") / "ckpt")


@pytest.mark.parametrize(
    ("section", "field", "value", "reason"),
    [
        ("model", "n_heads", 0, r"model\.n_heads: must be in \[1, 256\], got 0"),
        ("model", "n_heads", 3, r"model\.n_heads: 3 does not divide d_model 64"),
        ("model", "image_size", [32], r"model\.image_size: must hold 2 values, got 1"),
        ("model", "image_size", [32, 0], r"model\.image_size\[1\]: must be in"),
        ("model", "cameras", -1, r"model\.cameras: must be in \[1, 8\], got -1"),
        ("model", "d_model", 2**40, r"model\.d_model: must be in \[1, 8192\]"),
        ("model", "scene_to_text", 1, None),  # a bool field given a number (if the field exists)
        ("model", "fm_cot_visibility", "sometimes", r"model\.fm_cot_visibility: 'sometimes'"),
        ("sampling", "denoise_steps", 0, r"sampling\.denoise_steps: must be in \[1, 10000\]"),
        ("sampling", "denoise_steps", -3, r"sampling\.denoise_steps: must be in"),
        ("sampling", "guidance_scale", 1e308, r"sampling\.guidance_scale: must be in \[0, 100\]"),
        ("sampling", "guidance_scale", True, r"sampling\.guidance_scale: must be a number"),
        ("train", "epochs", 0, r"train\.epochs: must be in"),
        ("train", "cfg_dropout", 1.5, r"train\.cfg_dropout: must be in \[0, 1\]"),
        (None, "kind", "student", r"kind: 'student' is not one of teacher, distilled"),
        (None, "preset", "huge", r"preset: 'huge' is not one of"),
    ],
)
def test_bad_manifest_fields_are_named(
    checkpoint: Path, tmp_path: Path, section: str | None, field: str, value: object, reason
) -> None:
    manifest = json.loads((checkpoint / MANIFEST).read_text())
    target = manifest if section is None else manifest[section]
    if field not in target:
        pytest.skip(f"{section}.{field} is not a field of this version")
    if reason is None:
        reason = rf"{section}\.{field}: must be true or false"
    target[field] = value
    edited = _copy(checkpoint, tmp_path / "edited")
    # Edited by hand or written so by a buggy writer (re-hashed): FILE: FIELD: reason.
    for content in (manifest, with_digest(manifest)):
        (edited / MANIFEST).write_text(json.dumps(content))
        with pytest.raises(CheckpointError, match=reason) as info:
            load_checkpoint(edited)
        assert str(info.value).startswith(f"{edited / MANIFEST}: ")


def test_an_edited_manifest_is_detected_by_its_hash(checkpoint: Path, tmp_path: Path) -> None:
    manifest = json.loads((checkpoint / MANIFEST).read_text())
    manifest["model"]["n_heads"] = 2  # valid, and still the same weights' shapes
    manifest["stats"]["epochs"] = 99
    edited = _copy(checkpoint, tmp_path / "edited")
    (edited / MANIFEST).write_text(json.dumps(manifest, indent=4))
    with pytest.raises(CheckpointError, match="manifest_sha256: does not match"):
        load_checkpoint(edited)
    # Re-indenting alone changes no content: the canonical hash still matches.
    (edited / MANIFEST).write_text(json.dumps(json.loads((checkpoint / MANIFEST).read_text())))
    assert load_checkpoint(edited).preset == "tiny"


def test_a_damaged_hash_key_is_not_a_manifest_without_hash(
    checkpoint: Path, tmp_path: Path
) -> None:
    # One flipped byte in the key name must not turn the self-hash into an unknown extra field.
    edited = _copy(checkpoint, tmp_path / "key")
    text = (edited / MANIFEST).read_text()
    (edited / MANIFEST).write_text(text.replace('"manifest_sha256"', '"manifest_{ha256"'))
    with pytest.raises(CheckpointError, match=r"manifest_\{ha256: is not a field"):
        load_checkpoint(edited)


def test_nan_guidance_is_not_json(checkpoint: Path, tmp_path: Path) -> None:
    edited = _copy(checkpoint, tmp_path / "nan")
    text = (edited / MANIFEST).read_text()
    manifest = json.loads(text)
    old = json.dumps(manifest["sampling"]["guidance_scale"])
    (edited / MANIFEST).write_text(
        text.replace(f'"guidance_scale": {old}', '"guidance_scale": NaN')
    )
    with pytest.raises(CheckpointError, match="NaN is not a JSON number"):
        load_checkpoint(edited)


def test_the_checkpoint_loads_and_plans_finite(checkpoint: Path) -> None:
    loaded = load_checkpoint(checkpoint)
    assert loaded.sampling.denoise_steps >= 1
    assert all(torch.isfinite(p).all() for p in loaded.model.parameters())


def test_train_state_without_progress_is_a_clear_error(tmp_path: Path) -> None:
    optimizer, scheduler = train_state(tmp_path)
    payload = json.loads((tmp_path / STATE_JSON).read_text())
    assert restore_train_state(tmp_path, optimizer, scheduler) is not None
    del payload["progress"]
    (tmp_path / STATE_JSON).write_text(json.dumps(payload))
    with pytest.raises(CheckpointError, match=r"train_state\.json: progress: missing"):
        restore_train_state(tmp_path, optimizer, scheduler)
    payload["progress"] = {"epochs_done": "two", "history": []}
    (tmp_path / STATE_JSON).write_text(json.dumps(payload))
    with pytest.raises(CheckpointError, match=r"progress\.epochs_done: must be an integer"):
        restore_train_state(tmp_path, optimizer, scheduler)


def _copy(source: Path, target: Path) -> Path:
    import shutil

    shutil.copytree(source, target)
    return target


# ------------------------------------------------------------------------------------------------
# label files


def _label_file(path: Path, *lines: str) -> Path:
    good = json.dumps({"frame_name": f"{A}-000", "intent": "cruising"})
    path.write_text("\n".join([good, *lines]) + "\n", encoding="utf-8", errors="surrogatepass")
    return path


@pytest.mark.parametrize(
    ("line", "message"),
    [
        ('{"frame_name": "%s-001", "intent": ["yielding"]}', "intent: must be a string or null"),
        ('{"frame_name": "%s-001", "intent": {"name": "x"}}', "intent: must be a string or null"),
        ('{"frame_name": "%s-001", "vqa": 5}', "vqa: must be a list"),
        ('{"frame_name": "%s-001", "vqa": [5]}', r"vqa\[0\]: needs string category"),
        ('{"frame_name": "%s-001", "confidence": true}', "confidence: must be a number in"),
        (
            '{"frame_name": "%s-001", "cot": {"perceive": "\\ud800", "predict": "p", '
            '"judge": "j", "plan": "q"}}',
            r"cot\.perceive: a lone surrogate",
        ),
        ('{"frame_name": 5}', "frame_name: must be a string"),
        ("[" * 100_000 + "]" * 100_000, "nested more than 32 levels deep"),
        ('{"frame_name": "%s-001", "x": ' + "[" * 5000 + "]" * 5000 + "}", "nested more"),
    ],
)
def test_bad_label_lines_are_file_line_field_reason(tmp_path: Path, line: str, message: str):
    path = _label_file(tmp_path / "labels.jsonl", line.replace("%s", A))
    with pytest.raises(LabelFileError, match=message) as info:
        load_label_file(path)
    assert str(info.value).startswith(f"{path}:2: ")


def test_jsonl_lines_end_at_newline_only(tmp_path: Path) -> None:
    cot = {"perceive": "a\u2028b", "predict": "c\u0085d", "judge": "e\u2029f", "plan": "g\x1ch"}
    path = tmp_path / "labels.jsonl"
    line = json.dumps(
        {"frame_name": f"{A}-001", "intent": "cruising", "cot": cot}, ensure_ascii=False
    )
    path.write_text(line + "\n", encoding="utf-8")
    labels = load_label_file(path)
    assert labels[f"{A}-001"].proposal.cot.perceive == "a\u2028b" and labels[f"{A}-001"].line == 1


def test_invalid_utf8_in_a_label_file_names_the_line(tmp_path: Path) -> None:
    path = tmp_path / "labels.jsonl"
    path.write_bytes(b'{"frame_name": "%s-000"}\n{"frame_name": "\xff"}\n' % A.encode())
    with pytest.raises(LabelFileError, match=r"labels\.jsonl:2: not UTF-8"):
        load_label_file(path)


# ------------------------------------------------------------------------------------------------
# mapping YAML and --out


def test_mapping_with_invalid_utf8_or_a_duplicated_key(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_bytes(b"cameras:\n  front: {topic: /cam/\xff}\n")
    with pytest.raises(MappingError, match=r"bad\.yaml:2: not UTF-8"):
        load_mapping(bad)
    twice = tmp_path / "twice.yaml"
    twice.write_text(
        "cameras:\n  a: {topic: /a}\ncameras:\n  b: {topic: /b}\nego: {odometry: /o}\n"
    )
    with pytest.raises(MappingError, match=r"twice\.yaml:3: cameras: key given twice"):
        load_mapping(twice)
    code, output = _cli("convert", "rosbag", tmp_path, "--out", tmp_path / "x.mcap", "--map", bad)
    assert code == 1 and "not UTF-8" in output


def test_out_with_a_trailing_slash_is_a_folder(tmp_path: Path) -> None:
    bag, _ = write_bag(tmp_path / "drive", "ros2-sqlite3")
    mapping = write_mapping(tmp_path / "m.yaml")
    code, output = _cli(
        "convert", "rosbag", bag, "--out", f"{tmp_path / 'newdir'}/", "--map", mapping
    )
    assert code in (0, 3), output
    assert (tmp_path / "newdir").is_dir()
    assert [p.suffix for p in (tmp_path / "newdir").iterdir()] == [".mcap"]


# ------------------------------------------------------------------------------------------------
# index and query


@pytest.fixture(scope="module")
def index(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("index")
    shards = write_shards(root / "in", sequence_frames(A, 12) + sequence_frames(B, 12), 2)
    convert_wod(shards, ConvertOptions(out_dir=root / "logs"))
    code, _ = _cli("index", "build", root / "logs", "--index", root / "idx")
    assert code == 0
    return root


def test_a_garbage_parquet_fragment_is_rejected_by_index_build(index: Path) -> None:
    fragment = next((index / "idx" / "clips").glob("*.parquet"))
    original = fragment.read_bytes()
    fragment.write_bytes(original[:4] + b"garbage" * 50 + original[-8:])
    stray = index / "idx" / "clips" / "junk.parquet"
    stray.write_bytes(b"PAR1 not parquet PAR1")
    code, output = _cli("index", "build", index / "logs", "--index", index / "idx")
    assert code == 0 and "damaged or replaced; rebuilt from its log" in output
    assert "not written by an index build; removed" in output and not stray.exists()
    import pyarrow.parquet as pq

    assert pq.read_table(fragment).num_rows > 0  # rebuilt, readable by any engine again
    with duckdb.connect(str(index / "idx" / "index.duckdb"), read_only=True) as con:
        assert con.execute("SELECT count(DISTINCT log_key) FROM clips").fetchone() == (2,)


def test_query_timeout(index: Path) -> None:
    sql = "SELECT sum(hash(i)) FROM range(100000000000) t(i)"
    started = time.monotonic()
    code, output = _cli("query", "--index", index / "idx", "--sql", sql, "--timeout", "0.5")
    assert code == 5 and "stopped after the time limit of 0.5 s" in output
    assert time.monotonic() - started < 10


@pytest.mark.parametrize(
    "sql",
    [
        "SELECT * FROM duckdb_settings()",
        "SELECT value FROM DUCKDB_SETTINGS() WHERE name = 'home_directory'",
        "SELECT current_setting('home_directory')",
        "SELECT * FROM pg_catalog.pg_settings",
        "SHOW ALL",
        "SELECT * FROM duckdb_databases()",
        "SELECT * FROM duckdb_extensions()",
        "SELECT (SELECT max(path) FROM duckdb_databases()) AS p FROM clips",
    ],
)
def test_nothing_about_the_machine_is_readable(index: Path, sql: str) -> None:
    code, output = _cli("query", "--index", index / "idx", "--sql", sql)
    assert code == 2 and "not available" in output
    assert str(Path.home()) not in output.replace("\n", "")


def test_ordinary_queries_still_work(index: Path) -> None:
    code, _ = _cli("query", "--index", index / "idx", "--sql", "SELECT count(*) FROM clips")
    assert code == 0
    code, _ = _cli("query", "intent IS NOT NULL OR intent IS NULL", "--index", index / "idx")
    assert code == 0
