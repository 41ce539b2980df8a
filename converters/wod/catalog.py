"""First pass over a split: where every frame of every sequence lies.

WOD-E2E shuffles a sequence's frames across all shards of its split, so conversion first records
(sequence, frame index, shard, offset, length) per record, reading only each record's header and
the few bytes that hold its frame name, and then reads one sequence at a time by offset. Memory is
a few dozen bytes per frame, never the frames themselves.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

from converters.wod.codec import FrameDecodeError, decode_frame, peek_frame_name
from converters.wod.frame import split_frame_name
from converters.wod.issues import InputIssue, IssueKind, StrictModeError
from converters.wod.tfrecord import (
    CorruptRecordError,
    RecordHeader,
    TFRecordError,
    iter_headers,
    read_payload,
)

_NAME_PREFIX_BYTES = 512


@dataclass(frozen=True)
class RecordLocation:
    shard: int  # index into SplitCatalog.shards
    offset: int
    length: int
    index: int  # frame index within the sequence

    @property
    def header(self) -> RecordHeader:
        return RecordHeader(self.offset, self.length)


@dataclass
class SplitCatalog:
    shards: list[Path]
    sequences: dict[str, list[RecordLocation]] = field(default_factory=dict)
    issues: list[InputIssue] = field(default_factory=list)
    total_bytes: int = 0

    def frame_count(self) -> int:
        return sum(len(records) for records in self.sequences.values())

    def sequence_bytes(self, sequence_id: str) -> int:
        return sum(r.length for r in self.sequences[sequence_id])


IssueSink = Callable[[InputIssue], None]


def find_shards(sources: Iterable[str | os.PathLike[str]]) -> list[Path]:
    """Shard files named by ``sources``: files as given, directories by ``*.tfrecord*``."""
    shards: list[Path] = []
    for source in sources:
        path = Path(source)
        if path.is_dir():
            shards.extend(sorted(p for p in path.glob("*.tfrecord*") if p.is_file()))
        elif path.is_file():
            shards.append(path)
        else:
            raise FileNotFoundError(f"no such shard or directory: {path}")
    return list(dict.fromkeys(shards))


def catalog_split(
    shards: list[Path],
    *,
    strict: bool = False,
    on_shard_done: Callable[[Path, int], None] | None = None,
) -> SplitCatalog:
    """Scan ``shards`` and group their records by sequence, ordered by frame index.

    Bad framing and records that are not E2EDFrames become issues (or raise
    :class:`StrictModeError` under ``strict``); duplicates keep the first occurrence in shard
    order, and gaps in the indices are reported.
    """
    catalog = SplitCatalog(shards=list(shards))

    def report(issue: InputIssue) -> None:
        if strict:
            raise StrictModeError(issue)
        catalog.issues.append(issue)

    seen: dict[tuple[str, int], RecordLocation] = {}
    for shard_number, shard in enumerate(shards):
        records = 0
        try:
            for header, stream in iter_headers(shard):
                records += 1
                name = _frame_name_of(shard, header, stream, report)
                if name is None:
                    continue
                sequence_id, index = split_frame_name(name)
                location = RecordLocation(shard_number, header.offset, header.length, index)
                first = seen.get((sequence_id, index))
                if first is not None:
                    report(
                        InputIssue(
                            IssueKind.DUPLICATE_FRAME,
                            str(shard),
                            f"frame index {index} already read from "
                            f"{shards[first.shard]} @ offset {first.offset}; this copy is skipped",
                            header.offset,
                            name,
                        )
                    )
                    continue
                seen[(sequence_id, index)] = location
                catalog.sequences.setdefault(sequence_id, []).append(location)
        except TFRecordError as exc:
            kind = (
                IssueKind.CORRUPT_LENGTH
                if isinstance(exc, CorruptRecordError)
                else IssueKind.TRUNCATED
            )
            report(InputIssue(kind, exc.path, exc.reason + "; later records skipped", exc.offset))
        catalog.total_bytes += shard.stat().st_size
        if on_shard_done is not None:
            on_shard_done(shard, records)

    for sequence_id, records in catalog.sequences.items():
        records.sort(key=lambda r: r.index)
        _report_gaps(sequence_id, records, shards, report)
    catalog.sequences = dict(sorted(catalog.sequences.items()))
    return catalog


def _frame_name_of(
    shard: Path,
    header: RecordHeader,
    stream,
    report: IssueSink,
) -> str | None:
    name = peek_frame_name(stream.read(min(header.length, _NAME_PREFIX_BYTES)))
    if name is None:
        # Not in the usual field order, or not an E2EDFrame at all: decode it whole to tell.
        try:
            name = decode_frame(read_payload(stream, shard, header)).name
        except TFRecordError as exc:
            report(InputIssue(IssueKind.CORRUPT_DATA, str(shard), exc.reason, header.offset))
            return None
        except FrameDecodeError as exc:
            report(InputIssue(IssueKind.NOT_A_FRAME, str(shard), str(exc), header.offset))
            return None
    try:
        split_frame_name(name)
    except ValueError as exc:
        report(InputIssue(IssueKind.NOT_A_FRAME, str(shard), str(exc), header.offset, name))
        return None
    return name


def _report_gaps(
    sequence_id: str, records: list[RecordLocation], shards: list[Path], report: IssueSink
) -> None:
    indices = [r.index for r in records]
    missing = sorted(set(range(indices[0], indices[-1] + 1)) - set(indices))
    if missing:
        shown = ", ".join(map(str, missing[:10])) + (" ..." if len(missing) > 10 else "")
        report(
            InputIssue(
                IssueKind.MISSING_FRAMES,
                str(shards[records[0].shard]),
                f"sequence {sequence_id} lacks {len(missing)} frame indices between "
                f"{indices[0]} and {indices[-1]}: {shown}",
                frame=sequence_id,
            )
        )
