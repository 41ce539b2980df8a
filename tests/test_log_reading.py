"""Every valid MCAP is read by every command, logs cut short are recovered, damaged logs are
located errors (issues 23 and 19).

The variant matrix: one small converted log's content written with every combination of the
mcap Writer's options (chunking, statistics, summary offsets, index types, repeated channels
and schemas, compression), and by hand with padded records and unknown record kinds; each
command reads all of them in one run and must give back exactly what was written.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import struct
from pathlib import Path

import pytest
import yaml
from click.testing import CliRunner, Result
from mcap.writer import Writer

from silog.cli import main
from silog.log_reader import (
    DamagedLogError,
    LogError,
    is_complete_mcap,
    iter_raw_messages,
    read_summary,
)
from silog.replay.source import merged_messages
from tests.mcap_variants import (
    Content,
    Written,
    empty_log,
    record_boundaries,
    variant_name,
    write_by_hand,
    write_content,
    write_variant,
    writer_variants,
)
from tests.replay_helpers import make_log


def _cli(*args: object) -> Result:
    # catch_exceptions=False: a traceback fails the test instead of passing as exit 1.
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


def _read(log: Path) -> list[Written]:
    return [(c.topic, m.log_time, m.sequence, m.data) for _, c, m in iter_raw_messages(log)]


@pytest.fixture(scope="module")
def source(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_log(tmp_path_factory.mktemp("source"), 6)


@pytest.fixture(scope="module")
def content(source: Path) -> Content:
    return Content.of(source)


@pytest.fixture(scope="module")
def variants(tmp_path_factory: pytest.TempPathFactory, content: Content) -> Path:
    folder = tmp_path_factory.mktemp("variants")
    for options in writer_variants():
        write_variant(content, folder / variant_name(options), options)
    for chunked in (True, False):
        write_by_hand(
            content,
            folder / f"by-hand_{'chunked' if chunked else 'unchunked'}.mcap",
            chunked=chunked,
        )
    return folder


def test_the_matrix_is_every_writer_combination(variants: Path) -> None:
    assert len(writer_variants()) == 320  # 2 x 2 x 2 x 5 x 2 x 2 x (3 chunked + 1 not)
    assert len(list(variants.glob("*.mcap"))) == 322


def test_every_variant_reads_back_what_was_written(variants: Path, content: Content) -> None:
    """Counts, log-time order and bytes, through the shared reader and the replay's walk."""
    expected = content.expected()
    for log in sorted(variants.glob("*.mcap")):
        summary = read_summary(log)
        assert summary.recovery is None, log.name
        assert summary.statistics.message_count == len(expected), log.name
        assert summary.metadata == content.metadata, log.name
        assert _read(log) == expected, log.name
        replayed = [
            (m.channel.topic, m.log_time, m.sequence, m.data) for m in merged_messages([log])
        ]
        assert replayed == expected, log.name
    # The fast path stays the fast path: a complete summary is read without a scan.
    assert read_summary(variants / variant_name(writer_variants()[0])).indexed


def test_info_index_export_annotate_and_replay_read_every_variant(
    variants: Path, content: Content, tmp_path: Path
) -> None:
    logs = sorted(variants.glob("*.mcap"))
    expected = len(content.messages)
    info = _cli("info", "--json", *logs)
    assert info.exit_code == 0, info.stderr
    assert [r["message_count"] for r in json.loads(info.stdout)] == [expected] * len(logs)
    assert all(sum(t["count"] for t in r["topics"]) == expected for r in json.loads(info.stdout))

    index = _cli("index", "build", variants, "--index", tmp_path / "index", "--json")
    assert index.exit_code == 0, index.stderr
    report = json.loads(index.stdout)
    clips = sum(1 for m in content.messages if m.channel_id == _label_channel(content))
    assert (report["indexed"], report["errors"], report["clips"]) == (
        len(logs),
        [],
        clips * len(logs),
    )

    summary = read_summary(logs[0])
    span = (
        0.0,
        (summary.statistics.message_end_time - summary.statistics.message_start_time) / 1e9,
    )
    windows = tmp_path / "windows.jsonl"
    windows.write_text(
        "".join(
            json.dumps({"log": str(log), "t_start": span[0], "t_end": span[1]}) + "\n"
            for log in logs
        )
    )
    exported = _cli("export", "--windows", windows, "--out", tmp_path / "cuts", "--json")
    assert exported.exit_code == 0, exported.stderr
    assert [e["messages"] for e in json.loads(exported.stdout)] == [expected] * len(logs)

    # Annotation labels every clip anew (the slow part): every fourth variant, and by hand.
    some = sorted({*logs[::4], *variants.glob("by-hand_*.mcap")})
    relabelled = _cli("annotate", *some, "--out", tmp_path / "relabelled", "--json")
    assert relabelled.exit_code == 0, relabelled.stderr
    copied = expected - clips
    assert json.loads(relabelled.stdout)["messages_copied"] == copied * len(some)
    for log in some[:: len(some) // 8]:
        out = tmp_path / "relabelled" / log.name
        assert is_complete_mcap(out) and read_summary(out).statistics.message_count == expected

    played = _cli("replay", *logs, "--rate", "max", "--json")
    assert played.exit_code == 0, played.stderr
    assert json.loads(played.stdout)["messages"] == expected * len(logs)


def test_export_rosbag2_reads_the_variants(
    variants: Path, content: Content, tmp_path: Path
) -> None:
    """Every sixteenth combination and the by-hand logs become bags holding every message."""
    logs = sorted(variants.glob("*.mcap"))
    some = sorted({*logs[::16], *variants.glob("by-hand_*.mcap")})
    exported = _cli("export", "rosbag2", *some, "--out", tmp_path / "bags")
    assert exported.exit_code == 0, exported.stderr
    for log in some:
        metadata = yaml.safe_load((tmp_path / "bags" / log.stem / "metadata.yaml").read_text())
        counted = metadata["rosbag2_bagfile_information"]["message_count"]
        assert counted == len(content.messages), log.name


def _label_channel(content: Content) -> int:
    return next(c.id for c in content.channels if c.topic == "/label/clip")


def test_an_empty_log_is_empty_not_a_failure(tmp_path: Path) -> None:
    for statistics in (True, False):
        log = empty_log(tmp_path / f"empty-{statistics}.mcap", statistics=statistics)
        info = _cli("info", "--json", log)
        assert info.exit_code == 0, info.stderr
        report = json.loads(info.stdout)
        assert (report["message_count"], report["empty"], report["metadata"]) == (
            0,
            True,
            {"note": {"what": "nothing recorded"}},
        )
        played = _cli("replay", log, "--json")
        assert played.exit_code == 0, played.stderr
        assert "nothing to replay" in played.stderr and json.loads(played.stdout)["messages"] == 0


def _cut_expectations(log: Path) -> list[tuple[int, int]]:
    """(cut offset, messages that a reader must recover) for a cut at every top-level record
    boundary and in the middle of every record: the messages of the records wholly before."""
    import io

    from mcap.data_stream import ReadDataStream
    from mcap.records import Chunk
    from mcap.stream_reader import breakup_chunk

    data = log.read_bytes()
    boundaries = record_boundaries(log)
    cuts = []
    complete = 0
    for (at, opcode), (end, _) in itertools.pairwise(boundaries):
        cuts.append((at, complete))
        cuts.append(((at + end) // 2, complete))
        if opcode == 0x05:
            complete += 1
        elif opcode == 0x06:
            chunk = Chunk.read(ReadDataStream(io.BytesIO(data[at + 9 : end])))
            complete += sum(1 for r in breakup_chunk(chunk) if type(r).__name__ == "Message")
    return cuts


@pytest.mark.parametrize("layout", ["unchunked", "chunked"])
def test_a_cut_at_every_record_boundary_keeps_every_complete_record(
    variants: Path, content: Content, tmp_path: Path, layout: str
) -> None:
    options = next(o for o in writer_variants() if o["use_chunking"] == (layout == "chunked"))
    log = variants / variant_name(options)
    data = log.read_bytes()
    header_end = record_boundaries(log)[1][0]
    expected_in_file_order = [(m.log_time, m.data) for m in content.messages]
    cut = tmp_path / "cut.mcap"
    cases = _cut_expectations(log)
    assert len(cases) > (20 if layout == "chunked" else 250)
    for at, count in cases:
        cut.write_bytes(data[:at])
        if at < header_end:  # nothing but the magic, or inside the header: not a log yet
            with pytest.raises(LogError, match=r"cut short|not an MCAP"):
                read_summary(cut)
            continue
        summary = read_summary(cut)
        assert summary.recovery is not None and summary.recovery.cut_at <= at, at
        assert summary.statistics.message_count == count == summary.recovery.messages, at
        got = [(m.log_time, m.data) for _, _, m in iter_raw_messages(summary)]
        assert got == sorted(expected_in_file_order[:count], key=lambda m: m[0]), at


def test_a_crashed_recorder_log_is_recovered(tmp_path: Path, content: Content) -> None:
    """A recorder killed mid-chunk: no summary, no footer, the last chunk cut in half. Every
    command reads up to the last complete chunk with a warning (exit 3); `export recover`
    writes a complete indexed copy, and the original is never touched."""
    crashed = tmp_path / "crashed.mcap"
    with open(crashed, "wb") as stream:
        writer = Writer(stream, chunk_size=8 << 10)
        writer.start(profile="ros2", library="recorder")
        write_content(writer, content)
        writer.finish()
    full = crashed.read_bytes()
    boundaries = record_boundaries(crashed)
    last = max(n for n, (_, opcode) in enumerate(boundaries) if opcode == 0x06)
    last_chunk, chunk_end = boundaries[last][0], boundaries[last + 1][0]
    crashed.write_bytes(full[: (last_chunk + chunk_end) // 2])
    before = hashlib.sha256(crashed.read_bytes()).hexdigest()
    summary = read_summary(crashed)
    assert summary.recovery is not None
    recovered = summary.statistics.message_count
    assert 0 < recovered < len(content.messages)

    info = _cli("info", crashed)
    assert info.exit_code == 3
    assert (
        f"cut short at byte {last_chunk}" in info.stderr
        and f"{recovered} messages recovered" in info.stderr
    )

    fixed = tmp_path / "fixed.mcap"
    result = _cli("export", "recover", crashed, "--out", fixed, "--json")
    assert result.exit_code == 3, result.stderr
    assert json.loads(result.stdout)["messages"] == recovered
    assert is_complete_mcap(fixed)
    fixed_summary = read_summary(fixed)
    assert fixed_summary.indexed and fixed_summary.recovery is None
    assert [(m.log_time, m.data) for _, _, m in iter_raw_messages(fixed)] == [
        (m.log_time, m.data) for _, _, m in iter_raw_messages(summary)
    ]
    assert fixed_summary.metadata == summary.metadata

    relabelled = _cli("annotate", crashed, "--out", tmp_path / "relabelled")
    assert relabelled.exit_code == 3, relabelled.stderr
    assert is_complete_mcap(tmp_path / "relabelled" / crashed.name)
    assert _cli("annotate", crashed, "--out", tmp_path / "strict", "--strict").exit_code == 1
    assert not (tmp_path / "strict" / crashed.name).exists()
    assert hashlib.sha256(crashed.read_bytes()).hexdigest() == before


# --- damaged logs: one located line each, no traceback, nothing written --------------------


def _flip(log: Path, out: Path, at: int, value: int | None = None) -> Path:
    data = bytearray(log.read_bytes())
    data[at] = data[at] ^ 0x01 if value is None else value
    out.write_bytes(bytes(data))
    return out


def _summary_record(log: Path, opcode: int) -> int:
    """Where the first summary record of kind ``opcode`` starts."""
    data = log.read_bytes()
    (position,) = struct.unpack_from("<Q", data, len(data) - 8 - 29 + 9)
    while True:
        kind, length = struct.unpack_from("<BQ", data, position)
        if kind == opcode:
            return position
        position += 9 + length


def _damaged(source: Path, tmp: Path) -> dict[str, tuple[Path, str]]:
    """The reproducers: name -> (damaged copy, what its located error names)."""
    data = source.read_bytes()
    metadata_index = _summary_record(source, 0x0D)
    metadata_at, metadata_length = struct.unpack_from("<QQ", data, metadata_index + 9)
    metadata_value = metadata_at + metadata_length - 2  # inside the record's last value
    chunk_index = _summary_record(source, 0x08)
    statistics = _summary_record(source, 0x0B)
    schema = _summary_record(source, 0x03)
    channel_topic = data.rfind(b"/camera/front/image")  # the summary's channel record
    chunk = struct.unpack_from("<Q", data, chunk_index + 9 + 16)[0]
    return {
        "metadata value": (_flip(source, tmp / "metadata.mcap", metadata_value, 0xFF), "Metadata"),
        # The compression name's length: "" becomes 4 bytes long, "zstd" empty.
        "chunk compression": (
            _flip(source, tmp / "compression.mcap", chunk + 9 + 28, data[chunk + 9 + 28] ^ 4),
            "Chunk",
        ),
        "chunk start offset": (
            _flip(source, tmp / "offset.mcap", chunk_index + 9 + 16),
            "ChunkIndex",
        ),
        "statistics count": (
            _flip(source, tmp / "statistics.mcap", statistics + 9 + 8 + 2 + 4 * 4 + 16 + 4 + 2),
            "Statistics",
        ),
        "schema name": (_flip(source, tmp / "schema.mcap", schema + 9 + 2 + 4 + 3), "Schema"),
        "channel topic": (
            _flip(source, tmp / "topic.mcap", channel_topic + 4, ord("7")),
            "Channel",
        ),
    }


def test_each_damage_is_a_located_error_with_and_without_checksums(
    source: Path, tmp_path: Path
) -> None:
    """The converted log (summary and data CRCs) and a zstd log by the mcap Writer (summary
    and chunk CRCs only): with the checks, a checksum names the damage; without them (or
    where there is no checksum), the cross-checks and parsers do."""
    options = next(o for o in writer_variants() if o["use_chunking"] and o["compression"] == "zstd")
    zstd = write_variant(Content.of(source), tmp_path / "zstd.mcap", options)
    for log in (source, zstd):
        folder = tmp_path / log.stem
        folder.mkdir()
        for name, (damaged, kind) in _damaged(log, folder).items():
            for check in (True, False):
                with pytest.raises(DamagedLogError) as caught:
                    read_summary(damaged, check_crc=check)
                    list(iter_raw_messages(damaged, check_crc=check))
                error = caught.value
                assert str(damaged) in str(error) and f"byte {error.offset}" in str(error)
                if check:
                    assert error.kind in ("Footer", "DataEnd", kind), (name, str(error))
                else:
                    assert kind in str(error) or error.kind == kind, (name, str(error))


def test_damaged_logs_are_skipped_by_every_command_or_stop_it_with_strict(
    source: Path, tmp_path: Path
) -> None:
    (tmp_path / "damaged").mkdir()
    damaged = {name: log for name, (log, _) in _damaged(source, tmp_path / "damaged").items()}
    good = tmp_path / "good" / source.name
    good.parent.mkdir()
    good.write_bytes(source.read_bytes())
    for name, log in damaged.items():
        before = log.read_bytes()
        for args in (
            ("info", good, log),
            ("index", "build", good, log, "--index", tmp_path / f"index-{log.stem}"),
            ("annotate", good, log, "--out", tmp_path / f"annotated-{log.stem}"),
            ("replay", good, log, "--rate", "max"),
        ):
            result = _cli(*args)
            assert result.exit_code == 3, (name, args[0], result.stderr)
            assert f"{log}: damaged at byte" in result.stderr, (name, args[0], result.stderr)
            strict = _cli(*args, "--strict")
            assert strict.exit_code == 1 and "damaged at byte" in strict.stderr, (name, args[0])
        assert not (tmp_path / f"annotated-{log.stem}" / log.name).exists()
        assert log.read_bytes() == before
    # The damage is never written out under a fresh checksum.
    recovered = _cli(
        "export", "recover", damaged["channel topic"], "--out", tmp_path / "fixed.mcap"
    )
    assert recovered.exit_code == 1 and not (tmp_path / "fixed.mcap").exists()
