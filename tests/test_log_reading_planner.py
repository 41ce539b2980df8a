"""`silog plan`, `silog eval` and `silog diff` read every valid MCAP and recover logs cut short,
as info, index, export, annotate and replay do (tests/test_log_reading.py).

A subset of the writer matrix (no statistics, no summary, unchunked, no message or chunk
indexes, padded records and unknown opcodes by hand), each a re-encoding of one real converted
log, is planned with an untrained tiny checkpoint (these tests check reading, not planning),
then evaluated and diffed; a crashed recorder's log goes through plan, eval and diff with a
warning and exit 3, or stops them with --strict.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
from pathlib import Path

import pytest
from click.testing import CliRunner, Result
from mcap.writer import Writer

from silog.cli import main
from silog.log_reader import is_complete_mcap, read_summary
from silog.logformat import topics
from tests.hostile_builders import tiny_checkpoint
from tests.mcap_variants import (
    Content,
    record_boundaries,
    variant_name,
    write_by_hand,
    write_content,
    write_variant,
)
from tests.replay_helpers import make_log

RUN = "tiny"


def _variant(
    chunked: bool, stats: bool, offsets: bool, index: str, rch: bool, rsc: bool, comp: str
) -> dict[str, object]:
    return {
        "use_chunking": chunked,
        "use_statistics": stats,
        "use_summary_offsets": offsets,
        "index_types": index,
        "repeat_channels": rch,
        "repeat_schemas": rsc,
        "compression": comp,
    }


# Ten writer combinations chosen to cover each optional part left out (plus the two by-hand
# logs): planning is slower than the other commands, so not all 320.
SUBSET = [
    _variant(True, True, True, "all", True, True, "zstd"),  # the fast path
    _variant(True, False, True, "all", True, True, "zstd"),  # no statistics
    _variant(True, False, False, "none", False, False, "none"),  # no summary to speak of
    _variant(False, True, True, "all", True, True, "none"),  # unchunked
    _variant(False, False, False, "none", False, False, "none"),  # unchunked, no summary
    _variant(True, True, True, "chunk", True, True, "lz4"),  # no message indexes
    _variant(True, True, True, "metadata+attachment", False, True, "none"),  # no chunk index
    _variant(True, False, True, "chunk", False, False, "lz4"),
    _variant(False, True, False, "metadata+attachment", True, False, "none"),
    _variant(True, True, False, "chunk+message", False, True, "zstd"),
]


def _cli(*args: object) -> Result:
    # catch_exceptions=False: a traceback fails the test instead of passing as exit 1.
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


def _plan(logs: list[Path], out: Path, checkpoint: Path, cache: Path, *extra: object) -> Result:
    return _cli(
        "plan",
        *logs,
        "--checkpoint",
        checkpoint,
        "--run",
        RUN,
        "--out",
        out,
        "--cache-dir",
        cache,
        "--device",
        "cpu",
        "--json",
        *extra,
    )


def _eval(logs: list[Path], index: Path, *extra: object) -> Result:
    return _cli("eval", *logs, "--run", RUN, "--index", index, "--no-store", "--json", *extra)


def _count(log: Path, topic: str) -> int:
    summary = read_summary(log)
    counts = summary.statistics.channel_message_counts
    return sum(counts.get(i, 0) for i, c in summary.channels.items() if c.topic == topic)


@pytest.fixture(scope="module")
def content(tmp_path_factory: pytest.TempPathFactory) -> Content:
    return Content.of(make_log(tmp_path_factory.mktemp("source"), 6))


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An untrained tiny planner saved by the real writer. Untrained, it never decodes <eos>,
    so its texts are kept short: reading is what is tested, and 192 tokens a clip is most of
    the run time."""
    directory = tmp_path_factory.mktemp("checkpoint") / "ckpt"
    return tiny_checkpoint(directory, max_text_tokens=8, denoise_steps=1)


@pytest.fixture(scope="module")
def variants(tmp_path_factory: pytest.TempPathFactory, content: Content) -> list[Path]:
    folder = tmp_path_factory.mktemp("variants")
    logs = [write_variant(content, folder / variant_name(v), v) for v in SUBSET]
    for chunked in (True, False):
        name = f"by-hand_{'chunked' if chunked else 'unchunked'}.mcap"
        logs.append(write_by_hand(content, folder / name, chunked=chunked))
    return logs


def _crashed(content: Content, path: Path) -> tuple[Path, int]:
    """A recorder killed mid-chunk: no summary, no footer, the last chunk cut in half; and
    where its last (incomplete) chunk starts. A recorder writes in time order, so the cut
    loses the last frames, not every label."""
    recorded = dataclasses.replace(
        content, messages=sorted(content.messages, key=lambda m: m.log_time)
    )
    with open(path, "wb") as stream:
        writer = Writer(stream, chunk_size=8 << 10)
        writer.start(profile="ros2", library="recorder")
        write_content(writer, recorded)
        writer.finish()
    return _cut_in_last_chunk(path)


def _cut_in_last_chunk(path: Path) -> tuple[Path, int]:
    full = path.read_bytes()
    boundaries = record_boundaries(path)
    last = max(n for n, (_, opcode) in enumerate(boundaries) if opcode == 0x06)
    start, end = boundaries[last][0], boundaries[last + 1][0]
    path.write_bytes(full[: (start + end) // 2])
    return path, start


def test_plan_eval_and_diff_read_every_variant(
    variants: list[Path], content: Content, checkpoint: Path, tmp_path: Path
) -> None:
    clips = sum(1 for m in content.messages if _topic(content, m.channel_id) == topics.LABEL_CLIP)
    planned = _plan(variants, tmp_path / "planned", checkpoint, tmp_path / "cache")
    assert planned.exit_code == 0, planned.stderr
    report = json.loads(planned.stdout)
    assert report["clips"] == clips * len(variants)
    assert report["skipped_logs"] == report["partial_logs"] == []
    outs = [tmp_path / "planned" / log.name for log in variants]
    for out in outs:
        assert is_complete_mcap(out), out.name
        summary = read_summary(out)
        assert _count(out, topics.plan_trajectory_topic(RUN)) == clips, out.name
        # Every source message copied, plus the run's messages.
        plan_messages = sum(
            n
            for i, n in summary.statistics.channel_message_counts.items()
            if topics.plan_run_of_topic(summary.channels[i].topic) == RUN
        )
        assert summary.statistics.message_count - plan_messages == len(content.messages)

    evaluated = _eval(outs, tmp_path / "index")
    assert evaluated.exit_code == 0, evaluated.stderr
    assert json.loads(evaluated.stdout)["clips"] == clips * len(variants)

    # Pair form: two logs of one sequence, one run each, from two different encodings.
    diffed = _cli("diff", outs[2], outs[4], "--json")
    assert diffed.exit_code == 0, diffed.stderr
    assert json.loads(diffed.stdout)["clips"] == clips


def _topic(content: Content, channel_id: int) -> str:
    return next(c.topic for c in content.channels if c.id == channel_id)


def test_a_crashed_recorder_log_through_plan_and_eval(
    content: Content, checkpoint: Path, tmp_path: Path
) -> None:
    """Planned and scored up to its last complete chunk with a warning (exit 3); --strict
    stops before anything is written; the original is never touched."""
    crashed, cut_at = _crashed(content, tmp_path / "crashed.mcap")
    before = hashlib.sha256(crashed.read_bytes()).hexdigest()
    recovered = read_summary(crashed)
    assert recovered.recovery is not None
    warning = f"cut short at byte {cut_at}"
    messages = f"{recovered.statistics.message_count} messages recovered"

    planned = _plan([crashed], tmp_path / "planned", checkpoint, tmp_path / "cache")
    assert planned.exit_code == 3, planned.stderr
    assert warning in planned.stderr and messages in planned.stderr
    report = json.loads(planned.stdout)
    assert report["partial_logs"] and report["clips"] > 0
    out = tmp_path / "planned" / crashed.name
    assert is_complete_mcap(out) and read_summary(out).recovery is None
    assert _count(out, topics.plan_trajectory_topic(RUN)) == report["clips"]

    strict = _plan([crashed], tmp_path / "strict", checkpoint, tmp_path / "cache", "--strict")
    assert strict.exit_code == 1 and warning in strict.stderr
    assert not (tmp_path / "strict" / crashed.name).exists()

    # The planned log, recorded by a recorder that crashes in turn: eval scores what is left.
    cut, planned_cut_at = _crashed(Content.of(out), tmp_path / "planned-crashed.mcap")
    evaluated = _eval([cut], tmp_path / "index")
    assert evaluated.exit_code == 3, evaluated.stderr
    assert f"cut short at byte {planned_cut_at}" in evaluated.stderr
    assert json.loads(evaluated.stdout)["partial_logs"]
    assert _eval([cut], tmp_path / "index", "--strict").exit_code == 1
    diffed = _cli("diff", cut, "--a", RUN, "--b", RUN, "--json")
    assert diffed.exit_code == 3, diffed.stderr
    assert f"cut short at byte {planned_cut_at}" in diffed.stderr
    assert json.loads(diffed.stdout)["partial_logs"]
    assert _cli("diff", cut, "--a", RUN, "--b", RUN, "--strict").exit_code == 1
    assert hashlib.sha256(crashed.read_bytes()).hexdigest() == before


def test_a_damaged_log_is_skipped_by_plan_and_eval_or_stops_them_with_strict(
    variants: list[Path], checkpoint: Path, tmp_path: Path
) -> None:
    """One flipped byte inside a chunk: a located skip line (exit 3), the other log planned
    and scored; --strict stops with nothing written for it."""
    good = variants[0]
    damaged = _flip_in_first_chunk(good, tmp_path / "damaged.mcap")
    planned = _plan([damaged, good], tmp_path / "planned", checkpoint, tmp_path / "cache")
    assert planned.exit_code == 3, planned.stderr
    assert f"skipped {damaged}" in " ".join(planned.stderr.split()) and "byte" in planned.stderr
    assert not (tmp_path / "planned" / damaged.name).exists()
    assert is_complete_mcap(tmp_path / "planned" / good.name)
    strict = _plan([damaged, good], tmp_path / "strict", checkpoint, tmp_path / "c2", "--strict")
    assert strict.exit_code == 1 and not (tmp_path / "strict" / damaged.name).exists()

    planned_good = tmp_path / "planned" / good.name
    planned_damaged = _flip_in_first_chunk(planned_good, tmp_path / "planned-damaged.mcap")
    evaluated = _eval([planned_damaged, planned_good], tmp_path / "index")
    assert evaluated.exit_code == 3, evaluated.stderr
    assert json.loads(evaluated.stdout)["skipped_logs"]
    assert _eval([planned_damaged], tmp_path / "index").exit_code == 1
    strict_eval = _eval([planned_damaged, planned_good], tmp_path / "index", "--strict")
    assert strict_eval.exit_code == 1


def _flip_in_first_chunk(log: Path, out: Path) -> Path:
    """``log`` copied to ``out`` with one byte flipped in the middle of its first chunk."""
    data = bytearray(log.read_bytes())
    boundaries = record_boundaries(log)
    start, end = next(
        (here[0], after[0]) for here, after in itertools.pairwise(boundaries) if here[1] == 0x06
    )
    data[(start + end) // 2] ^= 0xFF
    out.write_bytes(bytes(data))
    return out
