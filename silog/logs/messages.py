"""A log's messages in log-time order, from the blocks its summary locates (chunks, and runs
of records outside chunks), with a block at a time in memory where the log is in time order.

Blocks are opened in order of their first message time; everything before the next block's
first time goes out, so overlapping blocks (a log written out of order) are merged correctly
and in-order logs hold one block. Ties in log time keep file order.
"""

from __future__ import annotations

import os
from bisect import bisect_left
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from mcap.records import Channel, Message, Schema

from silog.logs.chunks import chunk_records
from silog.logs.errors import DamagedLogError, RecordError
from silog.logs.layout import LogSummary
from silog.logs.records import (
    CHANNEL,
    CHUNK,
    MESSAGE,
    RECORD_HEAD,
    SCHEMA,
    iter_records,
    kind_of,
    parse_channel,
    parse_message,
    parse_schema,
)

RawMessage = tuple[Schema | None, Channel, Message]


@dataclass(frozen=True)
class _Block:
    offset: int
    length: int
    start: int
    chunked: bool
    channel_ids: frozenset[int] | None  # None: not known without reading it


def _blocks(summary: LogSummary) -> list[_Block]:
    blocks = [
        _Block(
            c.chunk_start_offset,
            c.chunk_length,
            c.message_start_time,
            True,
            summary.chunk_channels.get(c.chunk_start_offset),
        )
        for c in summary.chunk_indexes
    ]
    blocks += [
        _Block(r.offset, r.length, r.message_start_time, False, r.channel_ids)
        for r in summary.loose_runs
    ]
    return sorted(blocks, key=lambda b: (b.start, b.offset))


def iter_messages(
    summary: LogSummary,
    topics: list[str] | None = None,
    *,
    start_ns: int | None = None,
    end_ns: int | None = None,
    check_crc: bool = True,
) -> Iterator[RawMessage]:
    """Messages in log-time order (ties in file order) on ``topics`` (all: None), undecoded.
    Raises DamagedLogError for a block that does not parse or fails its checksum."""
    wanted = {
        channel_id
        for channel_id, channel in summary.channels.items()
        if topics is None or channel.topic in topics
    }
    blocks = [
        b for b in _blocks(summary) if b.channel_ids is None or not b.channel_ids.isdisjoint(wanted)
    ]
    if not wanted or not blocks:
        return
    lo = -1 if start_ns is None else start_ns
    hi = 1 << 64 if end_ns is None else end_ns
    with open(summary.path, "rb") as stream:
        walk = _BlockWalk(summary, stream.fileno(), wanted, lo, hi, check_crc)
        pending: list[tuple[int, int, Message]] = []
        at = opened = 0
        while True:
            while opened < len(blocks) and (
                at == len(pending) or blocks[opened].start <= pending[at][0]
            ):
                del pending[:at]
                at = 0
                loaded = walk.load(blocks[opened])
                if pending and loaded and loaded[0][:2] < pending[-1][:2]:
                    pending.extend(loaded)
                    pending.sort(key=lambda m: m[:2])
                else:
                    pending.extend(loaded)
                opened += 1
            if at == len(pending):
                return
            until = (
                bisect_left(pending, blocks[opened].start, at, key=lambda m: m[0])
                if opened < len(blocks)
                else len(pending)
            )
            for _, _, message in pending[at:until]:
                channel = summary.channels[message.channel_id]
                yield summary.schemas.get(channel.schema_id), channel, message
            at = until


class _BlockWalk:
    """Reads a block's message records, checking the schemas and channels it defines against
    the summary's."""

    def __init__(
        self,
        summary: LogSummary,
        fd: int,
        wanted: set[int],
        lo: int,
        hi: int,
        check_crc: bool,
    ) -> None:
        self._summary = summary
        self._path: Path = summary.path
        self._fd = fd
        self._wanted = wanted
        self._lo, self._hi = lo, hi
        self._check_crc = check_crc

    def load(self, block: _Block) -> list[tuple[int, int, Message]]:
        """(log time, order, message) of the block's selected messages, sorted."""
        data = os.pread(self._fd, block.length, block.offset)
        if len(data) != block.length:
            raise DamagedLogError(self._path, block.offset, "Chunk", "runs past the file's end")
        if block.chunked:
            records, base = self._chunk(data, block.offset), None
        else:
            records, base = data, block.offset
        try:
            walk = iter_records(records, 0, len(records))
        except RecordError as exc:
            raise self._damaged(block, base, exc.at or 0, "records", str(exc)) from None
        found: list[tuple[int, int, Message]] = []
        order = block.offset << 32  # ties in log time keep file order
        in_order = True
        for opcode, body_at, length in walk:
            order += 1
            body = memoryview(records)[body_at : body_at + length]
            try:
                if opcode == MESSAGE:
                    message = parse_message(body)
                    if message.channel_id not in self._summary.channels:
                        raise RecordError(f"is on channel {message.channel_id}, which is undefined")
                    if (
                        message.channel_id in self._wanted
                        and self._lo <= message.log_time <= self._hi
                    ):
                        if found and message.log_time < found[-1][0]:
                            in_order = False
                        found.append((message.log_time, order, message))
                elif opcode in (CHANNEL, SCHEMA):
                    self._check_against_summary(opcode, body)
            except RecordError as exc:
                at = body_at - RECORD_HEAD.size
                raise self._damaged(block, base, at, kind_of(opcode), str(exc)) from None
        if not in_order:
            found.sort(key=lambda m: m[:2])
        return found

    def _chunk(self, data: bytes, offset: int) -> bytes:
        opcode, length = RECORD_HEAD.unpack_from(data)
        if opcode != CHUNK or RECORD_HEAD.size + length != len(data):
            raise DamagedLogError(
                self._path, offset, kind_of(opcode), "the chunk index points at no Chunk here"
            )
        try:
            return chunk_records(memoryview(data)[RECORD_HEAD.size :], self._check_crc)[1]
        except RecordError as exc:
            raise DamagedLogError(self._path, offset, "Chunk", str(exc)) from None

    def _check_against_summary(self, opcode: int, body: memoryview | bytes) -> None:
        """A channel or schema repeated inside a chunk must be the summary's own."""
        if opcode == CHANNEL:
            channel = parse_channel(body)
            defined, what = self._summary.channels.get(channel.id), channel
            name = f"channel {channel.id} ({channel.topic})"
        else:
            schema = parse_schema(body)
            defined, what = self._summary.schemas.get(schema.id), schema
            name = f"schema {schema.id} ({schema.name})"
        if defined != what:
            raise RecordError(f"defines {name} otherwise than the summary does")

    def _damaged(
        self, block: _Block, base: int | None, at: int, kind: str, reason: str
    ) -> DamagedLogError:
        if base is None:  # inside a chunk: offsets are in its uncompressed records
            return DamagedLogError(
                self._path,
                block.offset,
                "Chunk",
                f"its {kind} record at +{at} (uncompressed): {reason}",
            )
        return DamagedLogError(self._path, base + at, kind, reason)
