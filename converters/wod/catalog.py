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
from typing import BinaryIO

from silog.converters.wod.codec import FrameDecodeError, decode_frame, peek_frame_name
from silog.converters.wod.issues import InputIssue, IssueKind, StrictModeError
from silog.converters.wod.tfrecord import (
    CorruptRecordError,
    RecordHeader,
    TFRecordError,
    iter_headers,
    read_payload,
)
from silog.logformat.frames import split_frame_name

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
    empty_shards: list[Path] = field(default_factory=list)  # no record at all
    cut_shards: list[Path] = field(default_factory=list)  # framing broke: the tail is lost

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
    :class:`StrictModeError` under ``strict``). Names are read without the data CRC, so
    wherever a name decides something (two records of one name, gaps) the records involved are
    CRC-checked first: a damaged copy is reported as corrupt and the good one kept; of two good
    copies the first in shard order is kept. Sequences not starting at frame 000 and gaps in
    the indices are reported.
    """
    catalog = SplitCatalog(shards=list(shards))

    def report(issue: InputIssue) -> None:
        if strict:
            raise StrictModeError(issue)
        catalog.issues.append(issue)

    checker = _PayloadChecker(catalog.shards)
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
                    # The name was read without the data CRC: a flipped digit can make a
                    # damaged record claim a good frame's name. Only checked copies decide.
                    keep = _settle_duplicate(checker, sequence_id, first, location, report)
                    if keep is first:
                        continue
                    catalog.sequences[sequence_id].remove(first)
                    if keep is None:
                        del seen[(sequence_id, index)]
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
            catalog.cut_shards.append(shard)
        if records == 0:
            catalog.empty_shards.append(shard)
        catalog.total_bytes += shard.stat().st_size
        if on_shard_done is not None:
            on_shard_done(shard, records)
    checker.close()

    for sequence_id in list(catalog.sequences):
        records = catalog.sequences[sequence_id]
        records.sort(key=lambda r: r.index)
        if _has_gaps(records):
            # A gap may be a damaged name rather than a lost frame: drop records whose data
            # CRC fails (reported as such) before blaming the sequence for missing frames.
            records = _checked_records(catalog, sequence_id, records, report)
            if not records:
                del catalog.sequences[sequence_id]
                continue
            catalog.sequences[sequence_id] = records
        _report_gaps(sequence_id, records, catalog, report)
    catalog.sequences = dict(sorted(catalog.sequences.items()))
    return catalog


class _PayloadChecker:
    """Reads records by location to check their data CRC; keeps one stream per shard open."""

    def __init__(self, shards: list[Path]) -> None:
        self.shards = shards
        self._streams: dict[int, BinaryIO] = {}

    def error(self, location: RecordLocation) -> TFRecordError | None:
        stream = self._streams.get(location.shard)
        if stream is None:
            stream = self._streams[location.shard] = open(self.shards[location.shard], "rb")  # noqa: SIM115
        try:
            read_payload(stream, self.shards[location.shard], location.header)
        except TFRecordError as exc:
            return exc
        return None

    def close(self) -> None:
        for stream in self._streams.values():
            stream.close()
        self._streams.clear()


def _corrupt_issue(exc: TFRecordError, name: str) -> InputIssue:
    return InputIssue(
        IssueKind.CORRUPT_DATA,
        exc.path,
        f"{exc.reason}; the frame name read from it cannot be trusted, the record is skipped",
        exc.offset,
        name,
    )


def _settle_duplicate(
    checker: _PayloadChecker,
    sequence_id: str,
    first: RecordLocation,
    second: RecordLocation,
    report: IssueSink,
) -> RecordLocation | None:
    """Which of two records with one frame name to keep: the one whose data CRC holds (the
    damaged one is reported as corrupt, never the good one as a duplicate); the first when both
    hold (the second is a true duplicate); None when neither does."""
    name = f"{sequence_id}-{first.index:03d}"
    shards = checker.shards
    first_error = checker.error(first)
    if first_error is not None:
        report(_corrupt_issue(first_error, name))
    second_error = checker.error(second)
    if second_error is not None:
        report(_corrupt_issue(second_error, name))
        return None if first_error is not None else first
    if first_error is not None:
        return second
    report(
        InputIssue(
            IssueKind.DUPLICATE_FRAME,
            str(shards[second.shard]),
            f"frame index {second.index} already read from "
            f"{shards[first.shard]} @ offset {first.offset}; this copy is skipped",
            second.offset,
            name,
        )
    )
    return first


def _checked_records(
    catalog: SplitCatalog, sequence_id: str, records: list[RecordLocation], report: IssueSink
) -> list[RecordLocation]:
    checker = _PayloadChecker(catalog.shards)
    try:
        kept = []
        for record in records:
            error = checker.error(record)
            if error is None:
                kept.append(record)
            else:
                report(_corrupt_issue(error, f"{sequence_id}-{record.index:03d}"))
        return kept
    finally:
        checker.close()


def _has_gaps(records: list[RecordLocation]) -> bool:
    return records[0].index != 0 or records[-1].index - records[0].index + 1 != len(records)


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
    sequence_id: str, records: list[RecordLocation], catalog: SplitCatalog, report: IssueSink
) -> None:
    indices = [r.index for r in records]
    # Every WOD-E2E sequence starts at frame 000: a later first frame means frames were lost
    # (a shard cut exactly at a record boundary looks whole, so nothing else would say so).
    missing = sorted(set(range(0, indices[-1] + 1)) - set(indices))
    if not missing:
        return
    shown = ", ".join(map(str, missing[:10])) + (" ..." if len(missing) > 10 else "")
    report(
        InputIssue(
            IssueKind.MISSING_FRAMES,
            _blamed_shards(records, catalog),
            f"sequence {sequence_id} lacks {len(missing)} frame indices between 0 and "
            f"{indices[-1]}: {shown}",
            frame=sequence_id,
        )
    )


def _blamed_shards(records: list[RecordLocation], catalog: SplitCatalog) -> str:
    """Where lost frames were: a shard that was cut short or broken lost its tail; otherwise
    any shard holding the sequence may have been cut at a record boundary, so all are named."""
    if catalog.cut_shards:
        return ", ".join(map(str, catalog.cut_shards))
    holding = sorted({r.shard for r in records})
    return ", ".join(str(catalog.shards[s]) for s in holding)
