"""Messages of one or more logs in log-time order, with bounded read-ahead.

Each log is read by the mcap reader chunk by chunk; logs are merged with a heap holding one
message per log, so memory is a chunk per log however long the logs are. Ties in log time keep
the order of the files on the command line, then the order within the file.
"""

from __future__ import annotations

import heapq
import re
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

from mcap.reader import make_reader
from mcap.records import Channel, ChunkIndex, Message, Schema

from silog.log_reader import LogError, read_summary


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


@dataclass(frozen=True)
class LogMessage:
    log_index: int
    schema: Schema | None
    channel: Channel
    message: Message

    @property
    def log_time(self) -> int:
        return self.message.log_time


def time_range(paths: list[Path]) -> tuple[int, int]:
    """First and last log time over all ``paths``."""
    summaries = [read_summary(p) for p in paths]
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
) -> Iterator[LogMessage]:
    """All messages of ``paths`` with ``start_ns <= log time <= end_ns`` in time order."""
    topics = topics or TopicFilter()
    streams = [open(p, "rb") for p in paths]  # noqa: SIM115 - closed below
    try:
        iterators = [
            _tagged(number, _ordered_messages(stream, start_ns, end_ns), topics)
            for number, stream in enumerate(streams)
        ]
        for _, _, _, item in heapq.merge(*iterators):
            yield item
    finally:
        for stream in streams:
            stream.close()


def _ordered_messages(
    stream: BinaryIO, start_ns: int | None, end_ns: int | None
) -> Iterator[tuple[Schema | None, Channel, Message]]:
    """One file's messages in log-time order, ties in file order.

    Chunks are opened lazily in order of their first message time and their messages merged on
    a heap of plain tuples (compared in C, several times faster than the mcap reader's ordered
    queue), so only the chunks that overlap the current time are in memory. Files without a
    chunk index go through the mcap reader instead.
    """
    reader = make_reader(stream)
    summary = reader.get_summary()
    if summary is None or not summary.chunk_indexes:
        yield from reader.iter_messages(starting_at=start_ns, ending_at=end_ns, log_time_order=True)
        return
    lo = start_ns if start_ns is not None else -1
    hi = end_ns if end_ns is not None else 1 << 63
    chunks = sorted(
        (
            c
            for c in summary.chunk_indexes
            if c.message_end_time >= lo and c.message_start_time <= hi
        ),
        key=lambda c: (c.message_start_time, c.chunk_start_offset),
    )
    pending: list[tuple[int, int, int, Message]] = []
    opened = 0
    while pending or opened < len(chunks):
        while opened < len(chunks) and (
            not pending or chunks[opened].message_start_time <= pending[0][0]
        ):
            _load_chunk(stream, chunks[opened], lo, hi, pending)
            opened += 1
        if not pending:
            continue
        message = heapq.heappop(pending)[3]
        channel = summary.channels[message.channel_id]
        yield summary.schemas.get(channel.schema_id), channel, message


_CHUNK_HEAD = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, compression length
_RECORD_HEAD = struct.Struct("<BQ")
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_MESSAGE_OPCODE = 0x05


def _load_chunk(
    stream: BinaryIO,
    index: ChunkIndex,
    lo: int,
    hi: int,
    pending: list[tuple[int, int, int, Message]],
) -> None:
    """Push a chunk's messages onto ``pending``, parsing the records directly: the mcap
    reader's generic record reader costs more than everything else in a replay."""
    stream.seek(index.chunk_start_offset + _RECORD_HEAD.size)
    body = stream.read(index.chunk_length - _RECORD_HEAD.size)
    _, _, size, _, name_length = _CHUNK_HEAD.unpack_from(body)
    compression = body[_CHUNK_HEAD.size : _CHUNK_HEAD.size + name_length].decode()
    records_at = _CHUNK_HEAD.size + name_length + 8
    records = _decompress(compression, memoryview(body)[records_at:], size)
    position = 0
    order = 0
    end = len(records)
    while position < end:
        opcode, length = _RECORD_HEAD.unpack_from(records, position)
        start = position + _RECORD_HEAD.size
        if opcode == _MESSAGE_OPCODE:
            channel_id, sequence, log_time, publish_time = _MESSAGE_HEAD.unpack_from(records, start)
            if lo <= log_time <= hi:
                data = bytes(records[start + _MESSAGE_HEAD.size : start + length])
                message = Message(
                    channel_id=channel_id,
                    log_time=log_time,
                    data=data,
                    publish_time=publish_time,
                    sequence=sequence,
                )
                heapq.heappush(pending, (log_time, index.chunk_start_offset, order, message))
        order += 1
        position = start + length


def _decompress(compression: str, data: memoryview, size: int) -> memoryview | bytes:
    if compression == "":
        return data
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(data)
    if compression == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    raise LogError(f"unsupported chunk compression {compression!r}")


def _tagged(
    number: int, messages: Iterator[tuple[Schema | None, Channel, Message]], topics: TopicFilter
) -> Iterator[tuple[int, int, int, LogMessage]]:
    for order, (schema, channel, message) in enumerate(messages):
        if topics(channel.topic):
            yield message.log_time, number, order, LogMessage(number, schema, channel, message)
