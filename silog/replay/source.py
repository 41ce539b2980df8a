"""Messages of one or more logs in log-time order, with bounded read-ahead.

Each log is read chunk by chunk; logs are merged with a heap holding one message per log, so
memory is a chunk per log however long the logs are. Ties in log time keep the order of the
files on the command line, then the order within the file.
"""

from __future__ import annotations

import heapq
import mmap
import re
from bisect import bisect_left
from collections.abc import Generator, Iterator
from dataclasses import dataclass
from itertools import chain, islice
from pathlib import Path
from typing import BinaryIO, NamedTuple

from isal.isal_zlib import crc32
from mcap.records import Channel, Message, Schema

from silog.log_reader import LogError, LogSummary, read_summary
from silog.logs.chunks import decompress
from silog.logs.errors import RecordError
from silog.logs.records import RECORD_HEAD, parse_chunk_head
from silog.replay.chunk_records import parse_message_records


@dataclass(frozen=True)
class TopicFilter:
    include: re.Pattern[str] | None = None
    exclude: re.Pattern[str] | None = None
    always: frozenset[str] = frozenset()  # read whatever the patterns say (the live planner's)

    def __call__(self, topic: str) -> bool:
        if topic in self.always:
            return True
        if self.include is not None and not self.include.search(topic):
            return False
        return not (self.exclude is not None and self.exclude.search(topic))


class LogMessage(NamedTuple):
    """A message of one of the logs being read. LogMessages sort in replay order: by log
    time, then by log (its place on the command line), then by place in the log.

    The record's fields are flat rather than in an mcap ``Message``: building that dataclass
    per message cost a fifth of the reading, and sorting the tuples themselves saves a sort
    key per message."""

    log_time: int
    log_index: int
    position: int  # orders the log's messages as they are in the file (chunk, then record)
    schema: Schema | None
    channel: Channel
    data: bytes
    publish_time: int
    sequence: int

    @classmethod
    def from_record(
        cls,
        log_index: int,
        schema: Schema | None,
        channel: Channel,
        message: Message,
        position: int = 0,
    ) -> LogMessage:
        return cls(
            message.log_time,
            log_index,
            position,
            schema,
            channel,
            message.data,
            message.publish_time,
            message.sequence,
        )

    @property
    def message(self) -> Message:
        """The mcap record, for writers and decoders."""
        return Message(self.channel.id, self.log_time, self.data, self.publish_time, self.sequence)


def time_range(paths: list[Path], *, check_crc: bool = True) -> tuple[int, int]:
    """First and last log time over all ``paths``."""
    summaries = [read_summary(p, check_crc=check_crc) for p in paths]
    starts = [s.statistics.message_start_time for s in summaries if s.statistics.message_count]
    ends = [s.statistics.message_end_time for s in summaries if s.statistics.message_count]
    if not starts:
        raise LogError(f"no messages in {', '.join(map(str, paths))}")
    return min(starts), max(ends)


def merged_messages(
    paths: list[Path],
    *,
    start_ns: int | None = None,
    end_ns: int | None = None,
    topics: TopicFilter | None = None,
    check_crc: bool = True,
) -> Iterator[LogMessage]:
    """All messages of ``paths`` with ``start_ns <= log time <= end_ns`` in time order.

    Each file is closed when its messages run out or the iterator is dropped. With
    ``check_crc`` a chunk's messages come out only once its checksum matches (LogError
    otherwise); without it, damage to message bytes goes unnoticed."""
    return chain.from_iterable(
        merged_batches(paths, start_ns=start_ns, end_ns=end_ns, topics=topics, check_crc=check_crc)
    )


MERGED_BATCH = 256  # messages per run when several logs are merged


def merged_batches(
    paths: list[Path],
    *,
    start_ns: int | None = None,
    end_ns: int | None = None,
    topics: TopicFilter | None = None,
    check_crc: bool = True,
) -> Generator[list[LogMessage], None, None]:
    """``merged_messages`` in runs of consecutive messages (about a chunk's worth) that end
    between two log times: a run holds every message at its last time, so a replay, which
    reads the next run before it waits for the run's first message, never reads in the middle
    of an instant's burst of messages. One log's runs end there by construction (before the
    first time of the next chunk to open); merged runs are cut to match."""
    topics = topics or TopicFilter()
    files = [_file_batches(n, p, start_ns, end_ns, topics, check_crc) for n, p in enumerate(paths)]
    if len(files) == 1:
        return files[0]
    merged = heapq.merge(*map(chain.from_iterable, files))  # LogMessages sort in replay order
    return _whole_instants(iter(lambda: list(islice(merged, MERGED_BATCH)), []))


def _whole_instants(
    runs: Iterator[list[LogMessage]],
) -> Generator[list[LogMessage], None, None]:
    carried: list[LogMessage] = []
    for run in runs:
        if carried:
            run = carried + run
        last = run[-1].log_time
        cut = len(run) - 1
        while cut > 0 and run[cut - 1].log_time == last:
            cut -= 1
        if cut == 0:  # the whole run is one instant, which may go on in the next
            carried = run
            continue
        carried = run[cut:]
        yield run[:cut]
    if carried:
        yield carried


def _file_batches(
    number: int,
    path: Path,
    start_ns: int | None,
    end_ns: int | None,
    topics: TopicFilter,
    check_crc: bool,
) -> Iterator[list[LogMessage]]:
    summary = read_summary(path, check_crc=check_crc)  # LogError names file and offset
    with open(path, "rb") as stream:
        try:
            yield from _ordered_batches(
                number, stream, summary, start_ns, end_ns, topics, check_crc
            )
        except LogError as exc:
            raise LogError(f"{path}: {exc}") from None


def _ordered_batches(
    number: int,
    stream: BinaryIO,
    summary: LogSummary,
    start_ns: int | None,
    end_ns: int | None,
    topics: TopicFilter,
    check_crc: bool,
) -> Iterator[list[LogMessage]]:
    """One file's messages in log-time order, ties in file order, in runs of consecutive
    messages.

    Blocks (chunks, and runs of records outside chunks in an unchunked log; the summary
    locates both, from the file's indexes or a scan) are opened lazily in order of their first
    message time, so only the blocks that overlap the current time are in memory. Their
    messages are kept in one sorted list (a LogMessage sorts by log time, then place in the
    file): a block's messages are nearly sorted already, so sorting after each load costs
    little, and everything before the next block's start goes out as one run.
    """
    # The filter is decided once per channel, not once per message.
    channels = {
        channel_id: (summary.schemas.get(channel.schema_id), channel)
        for channel_id, channel in summary.channels.items()
        if topics(channel.topic)
    }
    lo = start_ns if start_ns is not None else -1
    hi = end_ns if end_ns is not None else 1 << 63
    blocks = [
        _Block(c.chunk_start_offset, c.chunk_length, c.message_start_time, c.message_end_time, True)
        for c in summary.chunk_indexes
    ] + [
        _Block(r.offset, r.length, r.message_start_time, r.message_end_time, False)
        for r in summary.loose_runs
    ]
    chunks = sorted(
        (b for b in blocks if b.message_end_time >= lo and b.message_start_time <= hi),
        key=lambda b: (b.message_start_time, b.chunk_start_offset),
    )
    if not channels or not chunks:
        return
    with _ChunkBodies(stream) as bodies:
        pending: list[LogMessage] = []
        at = 0  # pending[:at] has gone out
        opened = 0
        while True:
            # Open every chunk that starts at or before the next message, so that its messages
            # at that time take their place among the others.
            while opened < len(chunks) and (
                at == len(pending) or chunks[opened].message_start_time <= pending[at][0]
            ):
                del pending[:at]
                at = 0
                loaded = len(pending)
                in_order = _load_chunk(
                    bodies, number, chunks[opened], lo, hi, channels, pending, check_crc
                )
                follows = loaded in (0, len(pending)) or pending[loaded - 1] <= pending[loaded]
                if not (in_order and follows):
                    pending.sort()
                opened += 1
            if at == len(pending):
                return
            if opened < len(chunks):
                # Up to (not including) the next chunk's first time; (t,) sorts before (t, ...).
                until = bisect_left(pending, (chunks[opened].message_start_time,), at)
            else:
                until = len(pending)
            batch = pending[at:until]
            at = until
            yield batch


class _Block(NamedTuple):
    """A chunk, or a run of message records outside chunks (``chunked`` False), named as a
    chunk index names its fields."""

    chunk_start_offset: int
    chunk_length: int
    message_start_time: int
    message_end_time: int
    chunked: bool


class _ChunkBodies:
    """A file's chunk records, from a memory map where the file allows one: the message bytes
    are then copied once, straight out of the page cache, instead of read into a chunk buffer
    and copied again (for uncompressed chunks, the common case, that halves the copying)."""

    def __init__(self, stream: BinaryIO) -> None:
        self._stream = stream
        self._map: mmap.mmap | None = None
        try:
            self._map = mmap.mmap(stream.fileno(), 0, access=mmap.ACCESS_READ)
        except (OSError, ValueError):  # not a mappable file: read each chunk instead
            self._map = None

    def __enter__(self) -> _ChunkBodies:
        return self

    def __exit__(self, *_: object) -> None:
        if self._map is not None:
            self._map.close()

    def read(self, offset: int, length: int) -> tuple[mmap.mmap | bytes, int]:
        """A buffer holding the file's bytes ``offset .. offset + length``, and where in the
        buffer they start."""
        if self._map is not None:
            return self._map, offset
        self._stream.seek(offset)
        return self._stream.read(length), 0


def _load_chunk(
    bodies: _ChunkBodies,
    number: int,
    index: _Block,
    lo: int,
    hi: int,
    channels: dict[int, tuple[Schema | None, Channel]],
    pending: list[LogMessage],
    check_crc: bool,
) -> bool:
    """Append a chunk's selected messages to ``pending``, parsing the records directly: the
    mcap reader's generic record reader costs more than everything else in a replay. With
    ``check_crc`` the chunk's checksum must match first (LogError otherwise). True when the
    appended messages are in log-time order (they usually are), so need no sorting."""
    order = index.chunk_start_offset << 32
    if not index.chunked:  # records outside chunks: the file's bytes are the records
        buffer, base = bodies.read(index.chunk_start_offset, index.chunk_length)
        try:
            return parse_message_records(
                buffer,
                base,
                base + index.chunk_length,
                number,
                order,
                lo,
                hi,
                channels,
                pending,
                LogMessage,
            )
        except ValueError as exc:
            raise LogError(f"the records at byte {index.chunk_start_offset} {exc}") from None
    body_at = index.chunk_start_offset + RECORD_HEAD.size
    body_length = index.chunk_length - RECORD_HEAD.size
    buffer, base = bodies.read(body_at, body_length)
    try:
        head = parse_chunk_head(buffer, body_length, base)
    except RecordError as exc:
        raise _corrupt(index, str(exc)) from None
    records_at = base + head.records_at
    records_end = records_at + head.records_length
    size, crc = head.uncompressed_size, head.uncompressed_crc
    if head.compression:
        try:
            records = decompress(head.compression, buffer[records_at:records_end], size)
        except Exception as exc:  # zstandard.ZstdError, lz4's RuntimeError
            raise _corrupt(index, f"does not decompress ({exc})") from None
        if len(records) != size:
            raise _corrupt(index, f"decompresses to {len(records)} bytes, not {size}")
        position, end = 0, len(records)
    else:
        records, position, end = buffer, records_at, records_end
    if check_crc and crc:  # a writer may leave the checksum out (0)
        # ISA-L's CRC-32 runs at ~14 GB/s here, zlib's at ~2: at max rate on camera logs that
        # is the difference between a check that costs nothing and one that halves the pace.
        with memoryview(records) as whole, whole[position:end] as part:
            actual = crc32(part)
        if actual != crc:
            raise _corrupt(index, f"fails its checksum ({actual:#010x}, recorded {crc:#010x})")
    # A record's place in the file: its chunk's offset, then its number in the chunk.
    try:
        return parse_message_records(
            records, position, end, number, order, lo, hi, channels, pending, LogMessage
        )
    except ValueError as exc:
        raise _corrupt(index, str(exc)) from None


def _corrupt(index: _Block, what: str) -> LogError:
    return LogError(f"the chunk at byte {index.chunk_start_offset} {what}: the log is corrupt")
