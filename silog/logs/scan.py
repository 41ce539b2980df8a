"""The streamed scan of a log's data section, for files whose summary section is missing or
leaves something out (no statistics, no chunk indexes, channels not repeated, messages outside
chunks) and for files cut short by a crash.

The file is read front to back once, one record at a time: memory is the largest record (a
chunk), however long the log. Messages are not kept, only counted and located (chunks and runs
of records outside chunks), so the ordered walk can read them again.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

from isal.isal_zlib import crc32
from mcap.records import Channel, ChunkIndex, Schema, Statistics

from silog.logs.chunks import chunk_records
from silog.logs.errors import DamagedLogError, LogError, RecordError
from silog.logs.layout import LogSummary, LooseRun, Recovery
from silog.logs.records import (
    ATTACHMENT,
    CHANNEL,
    CHUNK,
    DATA_END,
    HEADER,
    MAGIC,
    MESSAGE,
    MESSAGE_FIELDS,
    METADATA,
    RECORD_HEAD,
    SCHEMA,
    iter_records,
    kind_of,
    parse_channel,
    parse_data_end,
    parse_metadata,
    parse_schema,
)

# Records that only a summary section holds: met in the data section, they mean the writer
# left out the DataEnd record, and the data section is over.
_SUMMARY_ONLY = frozenset({0x02, 0x08, 0x0A, 0x0B, 0x0D, 0x0E})
_STREAM_PIECE = 1 << 20  # bodies that are only checksummed are read in pieces of this size
LOOSE_RUN_BYTES = 4 << 20  # messages outside chunks are read back in blocks of about this


class Catalog:
    """Schemas and channels as records define them; a second definition of an id must repeat
    the first (the specification's rule), anything else is damage."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self._defined_at: dict[tuple[str, int], int] = {}

    def add_schema(self, schema: Schema, at: int) -> None:
        self._add("Schema", schema.id, schema, self.schemas, at)

    def add_channel(self, channel: Channel, at: int) -> None:
        if channel.schema_id and channel.schema_id not in self.schemas:
            raise DamagedLogError(
                self.path,
                at,
                "Channel",
                f"channel {channel.id} ({channel.topic}) names "
                f"schema {channel.schema_id}, which no Schema record before it defines",
            )
        self._add("Channel", channel.id, channel, self.channels, at)

    def _add(self, kind: str, key: int, record: object, known: dict, at: int) -> None:
        existing = known.get(key)
        if existing is None:
            known[key] = record
            self._defined_at[(kind, key)] = at
        elif existing != record:
            first = self._defined_at.get((kind, key))
            where = f"the one at byte {first}" if first is not None else "the summary's"
            raise DamagedLogError(self.path, at, kind, f"{kind.lower()} {key} differs from {where}")


@dataclass
class _Counts:
    messages: int = 0
    per_channel: dict[int, int] = field(default_factory=dict)
    ranges: dict[int, tuple[int, int]] = field(default_factory=dict)

    def add(self, channel_id: int, log_time: int) -> None:
        self.messages += 1
        self.per_channel[channel_id] = self.per_channel.get(channel_id, 0) + 1
        first, last = self.ranges.get(channel_id, (log_time, log_time))
        self.ranges[channel_id] = (min(first, log_time), max(last, log_time))


class _Stream:
    """The file read forward, with the CRC of everything read so far."""

    def __init__(self, stream: BinaryIO, checksum: bool) -> None:
        self._stream = stream
        self.offset = 0
        self.crc = 0
        self._checksum = checksum

    def read(self, length: int) -> bytes:
        data = self._stream.read(length)
        self.offset += len(data)
        if self._checksum:
            self.crc = crc32(data, self.crc)
        return data

    def skip(self, length: int) -> None:
        if not self._checksum:
            self._stream.seek(length, os.SEEK_CUR)
            self.offset += length
            return
        while length > 0:
            length -= len(self.read(min(length, _STREAM_PIECE)))


class _Runs:
    """Messages outside chunks gathered into LooseRuns of consecutive records."""

    def __init__(self) -> None:
        self.runs: list[LooseRun] = []
        self._start = -1
        self._end = 0
        self._times: tuple[int, int] = (0, 0)
        self._channels: set[int] = set()

    def add_message(self, at: int, end: int, channel_id: int, log_time: int) -> None:
        if self._start < 0:
            self._start, self._times = at, (log_time, log_time)
        self._end = end
        self._times = (min(self._times[0], log_time), max(self._times[1], log_time))
        self._channels.add(channel_id)
        if self._end - self._start >= LOOSE_RUN_BYTES:
            self.close()

    def extend(self, end: int) -> None:
        """A schema or channel record between messages: the walk skips it, the run goes on."""
        if self._start >= 0:
            self._end = end

    def close(self) -> None:
        if self._start >= 0:
            start, end = self._times
            length = self._end - self._start
            self.runs.append(LooseRun(self._start, length, start, end, frozenset(self._channels)))
        self._start = -1
        self._channels = set()


def scan_log(path: Path, size: int, *, complete: bool, check_crc: bool) -> LogSummary:
    """The summary of ``path`` from its data section. ``complete``: the file ends with a
    footer, so a record cut off is damage; otherwise it is a crash's cut, and what came before
    is kept (``recovery`` says where it ended)."""
    catalog = Catalog(path)
    counts = _Counts()
    runs = _Runs()
    chunks: list[ChunkIndex] = []
    chunk_channels: dict[int, frozenset[int]] = {}
    chunk_count = attachments = 0
    metadata: dict[str, dict[str, str]] = {}
    metadata_count = 0
    recovery: Recovery | None = None
    with open(path, "rb", buffering=_STREAM_PIECE) as raw:
        stream = _Stream(raw, check_crc)
        if stream.read(len(MAGIC)) != MAGIC:
            raise DamagedLogError(path, 0, "magic", "the file does not start with the MCAP magic")
        while True:
            at = stream.offset
            crc_before = stream.crc
            head = stream.read(RECORD_HEAD.size)
            if len(head) < RECORD_HEAD.size:
                what = "record header" if head else "end of file"
                if complete:
                    raise DamagedLogError(path, at, what, "the data section has no DataEnd record")
                recovery = Recovery(at, what, size, counts.messages)
                break
            opcode, length = RECORD_HEAD.unpack(head)
            if at == len(MAGIC) and opcode != HEADER:
                raise DamagedLogError(path, at, kind_of(opcode), "the first record is no Header")
            body_at = at + RECORD_HEAD.size
            if body_at + length > size:
                if complete:
                    raise DamagedLogError(
                        path,
                        at,
                        kind_of(opcode),
                        f"its length {length} runs {body_at + length - size} bytes past the file",
                    )
                recovery = Recovery(at, kind_of(opcode), size, counts.messages)
                break
            if opcode in _SUMMARY_ONLY:
                break
            kind = kind_of(opcode)
            try:
                if opcode == MESSAGE:
                    fields = stream.read(min(length, MESSAGE_FIELDS.size))
                    stream.skip(length - len(fields))
                    if len(fields) < MESSAGE_FIELDS.size:
                        raise RecordError(f"is {length} bytes, shorter than a message's fields")
                    channel_id, _, log_time, _ = MESSAGE_FIELDS.unpack(fields)
                    _check_channel(catalog, channel_id)
                    counts.add(channel_id, log_time)
                    runs.add_message(at, stream.offset, channel_id, log_time)
                    continue
                if opcode == CHUNK:
                    runs.close()
                    chunk_count += 1
                    found = _scan_chunk(
                        catalog, counts, stream.read(length), at, check_crc, chunk_channels
                    )
                    if found is not None:
                        chunks.append(found)
                    continue
                if opcode == DATA_END:
                    recorded = parse_data_end(stream.read(length))
                    if check_crc and recorded and recorded != crc_before:
                        raise RecordError(
                            f"the data section fails its checksum (computed {crc_before:#010x}, "
                            f"recorded {recorded:#010x})"
                        )
                    break
                if opcode in (SCHEMA, CHANNEL, METADATA, HEADER):
                    body = stream.read(length)
                    if opcode == SCHEMA:
                        catalog.add_schema(parse_schema(body), at)
                        runs.extend(stream.offset)
                    elif opcode == CHANNEL:
                        catalog.add_channel(parse_channel(body), at)
                        runs.extend(stream.offset)
                    elif opcode == METADATA:
                        runs.close()
                        record = parse_metadata(body)
                        metadata[record.name] = dict(record.metadata)
                        metadata_count += 1
                    continue
                # Attachments, message indexes and record kinds newer than this reader.
                runs.close()
                attachments += opcode == ATTACHMENT
                stream.skip(length)
            except RecordError as exc:
                raise DamagedLogError(path, at, kind, str(exc)) from None
    runs.close()
    if recovery is None and not complete:  # cut inside the summary: every message is there
        recovery = Recovery(stream.offset, "summary section", size, counts.messages)
    if recovery is not None and recovery.cut_at <= len(MAGIC):
        raise LogError(f"{path}: cut short at byte {recovery.cut_at}, inside its Header record")
    statistics = Statistics(
        message_count=counts.messages,
        schema_count=len(catalog.schemas),
        channel_count=len(catalog.channels),
        attachment_count=attachments,
        metadata_count=metadata_count,
        chunk_count=chunk_count,
        message_start_time=min((r[0] for r in counts.ranges.values()), default=0),
        message_end_time=max((r[1] for r in counts.ranges.values()), default=0),
        channel_message_counts=dict(counts.per_channel),
    )
    return LogSummary(
        path=path,
        size=size,
        statistics=statistics,
        channels=catalog.channels,
        schemas=catalog.schemas,
        metadata=metadata,
        chunk_indexes=chunks,
        loose_runs=runs.runs,
        channel_ranges=dict(counts.ranges),
        chunk_channels=chunk_channels,
        attachment_count=attachments,
        recovery=recovery,
        indexed=False,
    )


def _check_channel(catalog: Catalog, channel_id: int) -> None:
    if channel_id not in catalog.channels:
        raise RecordError(f"is on channel {channel_id}, which no Channel record before it defines")


def _scan_chunk(
    catalog: Catalog,
    counts: _Counts,
    body: bytes,
    at: int,
    check_crc: bool,
    chunk_channels: dict[int, frozenset[int]],
) -> ChunkIndex | None:
    """Count and locate a chunk's messages (registering its schemas and channels); a chunk
    index for it, or None when it holds no message."""
    head, records = chunk_records(body, check_crc)
    times: list[int] = []
    channel_ids: set[int] = set()
    try:
        walk = iter_records(records, 0, len(records))
    except RecordError as exc:
        raise RecordError(f"its record at +{exc.at} (uncompressed): {exc}") from None
    for opcode, record_at, length in walk:
        record = memoryview(records)[record_at : record_at + length]
        try:
            if opcode == MESSAGE:
                if length < MESSAGE_FIELDS.size:
                    raise RecordError(f"is {length} bytes, shorter than a message's fields")
                channel_id, _, log_time, _ = MESSAGE_FIELDS.unpack_from(record)
                _check_channel(catalog, channel_id)
                counts.add(channel_id, log_time)
                times.append(log_time)
                channel_ids.add(channel_id)
            elif opcode == SCHEMA:
                catalog.add_schema(parse_schema(record), at)
            elif opcode == CHANNEL:
                catalog.add_channel(parse_channel(record), at)
        except RecordError as exc:
            where = record_at - RECORD_HEAD.size
            reason = f"its {kind_of(opcode)} record at +{where} (uncompressed): {exc}"
            raise RecordError(reason) from None
    if not times:
        return None
    chunk_channels[at] = frozenset(channel_ids)
    return ChunkIndex(
        message_start_time=min(times),
        message_end_time=max(times),
        chunk_start_offset=at,
        chunk_length=RECORD_HEAD.size + len(body),
        message_index_offsets={},
        message_index_length=0,
        compression=head.compression,
        compressed_size=head.records_length,
        uncompressed_size=head.uncompressed_size,
    )
