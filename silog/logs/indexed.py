"""The fast path: a log's summary section, checked against its CRC and, where that is cheap,
against the records it describes (each chunk's head, each metadata record, the message
indexes' counts), so a damaged summary is an error before any output is written.

Only the summary, the chunk heads, the message indexes and the metadata records are read; the
data CRC, where the writer recorded one, costs one sequential pass over the data section.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from isal.isal_zlib import crc32
from mcap.records import Channel, ChunkIndex, Footer, MetadataIndex, Schema, Statistics

from silog.logs.errors import DamagedLogError, RecordError
from silog.logs.layout import LogSummary
from silog.logs.records import (
    ATTACHMENT_INDEX,
    CHANNEL,
    CHUNK,
    CHUNK_INDEX,
    DATA_END,
    DATA_END_RECORD_SIZE,
    FOOTER,
    FOOTER_RECORD_SIZE,
    MAGIC,
    METADATA,
    METADATA_INDEX,
    RECORD_HEAD,
    SCHEMA,
    STATISTICS,
    iter_records,
    kind_of,
    parse_channel,
    parse_chunk_head,
    parse_chunk_index,
    parse_data_end,
    parse_footer,
    parse_message_index,
    parse_metadata,
    parse_metadata_index,
    parse_schema,
    parse_statistics,
)

_CHUNK_HEAD_BYTES = 8 * 3 + 4 + 4 + 64 + 8  # a chunk's fields before its records, at most
_CRC_PIECE = 8 << 20


@dataclass
class SummarySection:
    """The records of a summary section, with where each lies (for located errors)."""

    footer: Footer
    footer_at: int
    statistics: Statistics | None = None
    statistics_at: int = 0
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    channels_at: dict[int, int] = field(default_factory=dict)
    chunk_indexes: list[tuple[int, ChunkIndex]] = field(default_factory=list)
    metadata_indexes: list[tuple[int, MetadataIndex]] = field(default_factory=list)
    attachment_indexes: int = 0

    @property
    def data_end(self) -> int:
        """Where the data section ends (the summary starts, or the footer without one)."""
        return self.footer.summary_start or self.footer_at

    def covers(self) -> bool:
        """True when the summary alone locates every message and metadata record: it has
        statistics, an index for every chunk, every channel and schema, every metadata
        record, and the messages are all in chunks."""
        stats = self.statistics
        if stats is None:
            return False
        if len(self.chunk_indexes) != stats.chunk_count:
            return False
        if stats.message_count and not stats.chunk_count:
            return False  # messages outside chunks: only a scan finds them
        if len(self.channels) < stats.channel_count or len(self.schemas) < stats.schema_count:
            return False
        if any(c.schema_id and c.schema_id not in self.schemas for c in self.channels.values()):
            return False
        indexed = {i for _, chunk in self.chunk_indexes for i in chunk.message_index_offsets}
        if not indexed <= self.channels.keys():
            return False
        if any(i not in self.channels for i in stats.channel_message_counts):
            return False
        return len(self.metadata_indexes) == stats.metadata_count


def read_footer(fd: int, path: Path, size: int) -> tuple[Footer, int] | None:
    """The footer and where it starts, or None when the file does not end with one (cut
    short)."""
    at = size - len(MAGIC) - FOOTER_RECORD_SIZE
    if at < len(MAGIC):
        return None
    tail = os.pread(fd, FOOTER_RECORD_SIZE + len(MAGIC), at)
    if tail[-len(MAGIC) :] != MAGIC:
        return None
    opcode, length = RECORD_HEAD.unpack_from(tail)
    if opcode != FOOTER or length != FOOTER_RECORD_SIZE - RECORD_HEAD.size:
        raise DamagedLogError(
            path,
            at,
            "Footer",
            f"the file ends with the MCAP magic but no footer before it "
            f"({kind_of(opcode)}, {length} bytes)",
        )
    footer = parse_footer(tail[RECORD_HEAD.size : FOOTER_RECORD_SIZE])
    summary_start, offsets_start = footer.summary_start, footer.summary_offset_start
    if summary_start and not len(MAGIC) <= summary_start <= at:
        raise DamagedLogError(
            path, at, "Footer", f"its summary start {summary_start} lies outside the file"
        )
    if offsets_start and not (summary_start or len(MAGIC)) <= offsets_start <= at:
        raise DamagedLogError(
            path, at, "Footer", f"its summary offset start {offsets_start} lies outside the summary"
        )
    return footer, at


def read_summary_section(
    fd: int, path: Path, footer: Footer, footer_at: int, check_crc: bool
) -> SummarySection:
    section = SummarySection(footer, footer_at)
    if not footer.summary_start:
        return section
    start = footer.summary_start
    data = os.pread(fd, footer_at + RECORD_HEAD.size + 16 - start, start)
    if check_crc and footer.summary_crc and crc32(data) != footer.summary_crc:
        raise DamagedLogError(
            path,
            footer_at,
            "Footer",
            f"the summary section fails its checksum (computed "
            f"{crc32(data):#010x}, recorded {footer.summary_crc:#010x})",
        )
    try:
        records = iter_records(data, 0, footer_at - start)
    except RecordError as exc:
        raise DamagedLogError(path, start + (exc.at or 0), "summary section", str(exc)) from None
    for opcode, body_at, length in records:
        at = start + body_at - RECORD_HEAD.size
        body = memoryview(data)[body_at : body_at + length]
        try:
            _add_summary_record(section, opcode, body, at)
        except RecordError as exc:
            raise DamagedLogError(path, at, kind_of(opcode), str(exc)) from None
    return section


def _add_summary_record(section: SummarySection, opcode: int, body: memoryview, at: int) -> None:
    if opcode == SCHEMA:
        schema = parse_schema(body)
        section.schemas[schema.id] = schema
    elif opcode == CHANNEL:
        channel = parse_channel(body)
        section.channels[channel.id] = channel
        section.channels_at[channel.id] = at
    elif opcode == STATISTICS:
        section.statistics, section.statistics_at = parse_statistics(body), at
    elif opcode == CHUNK_INDEX:
        section.chunk_indexes.append((at, parse_chunk_index(body)))
    elif opcode == METADATA_INDEX:
        section.metadata_indexes.append((at, parse_metadata_index(body)))
    elif opcode == ATTACHMENT_INDEX:
        section.attachment_indexes += 1
    # Summary offsets only speed up what this reads whole; newer record kinds are skipped.


def indexed_summary(
    fd: int, path: Path, size: int, section: SummarySection, check_crc: bool
) -> LogSummary:
    """The log's summary from a summary section that ``covers()`` it, cross-checked."""
    assert section.statistics is not None
    stats = section.statistics
    data_end = section.data_end
    for at, index in section.chunk_indexes:
        _check_chunk(fd, path, at, index, data_end)
    if check_crc:
        check_data_crc(fd, path, data_end)
    counted, ranges, chunk_channels = _message_index_counts(fd, path, section)
    if counted is not None:
        _check_statistics(path, section, counted)
    if stats.message_count != sum(stats.channel_message_counts.values()) and (
        stats.channel_message_counts
    ):
        raise DamagedLogError(
            path,
            section.statistics_at,
            "Statistics",
            f"its message count "
            f"{stats.message_count} is not the sum of its channels' counts "
            f"({sum(stats.channel_message_counts.values())})",
        )
    metadata = _read_metadata(fd, path, section, data_end)
    return LogSummary(
        path=path,
        size=size,
        statistics=stats,
        channels=dict(section.channels),
        schemas=dict(section.schemas),
        metadata=metadata,
        chunk_indexes=[index for _, index in section.chunk_indexes],
        channel_ranges=ranges,
        chunk_channels=chunk_channels,
        attachment_count=stats.attachment_count,
    )


def _check_chunk(fd: int, path: Path, at: int, index: ChunkIndex, data_end: int) -> None:
    """The chunk index points at a Chunk record of its length whose head agrees with it."""
    offset, length = index.chunk_start_offset, index.chunk_length
    if not len(MAGIC) <= offset or offset + length > data_end or length < RECORD_HEAD.size:
        raise DamagedLogError(
            path,
            at,
            "ChunkIndex",
            f"its chunk ({length} bytes at byte {offset}) lies outside "
            f"the data section (bytes 8..{data_end})",
        )
    head = os.pread(fd, RECORD_HEAD.size + _CHUNK_HEAD_BYTES, offset)
    opcode, body_length = RECORD_HEAD.unpack_from(head)
    if opcode != CHUNK or RECORD_HEAD.size + body_length != length:
        raise DamagedLogError(
            path,
            at,
            "ChunkIndex",
            f"its chunk start offset {offset} points at a "
            f"{kind_of(opcode)} record of {body_length} bytes, not a Chunk of {length}",
        )
    try:
        chunk = parse_chunk_head(head[RECORD_HEAD.size :], body_length)
    except RecordError as exc:
        raise DamagedLogError(path, offset, "Chunk", str(exc)) from None
    differs = [
        name
        for name, ours, theirs in (
            ("compression", chunk.compression, index.compression),
            ("uncompressed size", chunk.uncompressed_size, index.uncompressed_size),
            ("records length", chunk.records_length, index.compressed_size),
            ("message start time", chunk.message_start_time, index.message_start_time),
            ("message end time", chunk.message_end_time, index.message_end_time),
        )
        if ours != theirs
    ]
    if differs:
        raise DamagedLogError(
            path,
            offset,
            "Chunk",
            f"its {', '.join(differs)} differ from its chunk index's (at byte {at})",
        )


# Files whose data CRC matched, by identity and change time: commands read a log's summary
# several times (planning, then reading), and the CRC is the one part that reads the whole file.
_VERIFIED: dict[tuple[int, int, int, int, int], None] = {}


def check_data_crc(fd: int, path: Path, data_end: int) -> None:
    """The data section's CRC, where the DataEnd record right before ``data_end`` has one."""
    stat = os.fstat(fd)
    key = (stat.st_dev, stat.st_ino, stat.st_size, stat.st_mtime_ns, stat.st_ctime_ns)
    if key in _VERIFIED:
        return
    _check_data_crc(fd, path, data_end)
    if len(_VERIFIED) >= 256:
        _VERIFIED.clear()
    _VERIFIED[key] = None


def _check_data_crc(fd: int, path: Path, data_end: int) -> None:
    at = data_end - DATA_END_RECORD_SIZE
    if at < len(MAGIC):
        return
    record = os.pread(fd, DATA_END_RECORD_SIZE, at)
    opcode, length = RECORD_HEAD.unpack_from(record)
    if opcode != DATA_END or length != 4:
        return  # a padded DataEnd: its CRC is checked only by a scan
    recorded = parse_data_end(record[RECORD_HEAD.size :])
    if not recorded:
        return
    crc, position = 0, 0
    while position < at:
        piece = os.pread(fd, min(_CRC_PIECE, at - position), position)
        if not piece:
            break
        crc = crc32(piece, crc)
        position += len(piece)
    if crc != recorded:
        raise DamagedLogError(
            path,
            at,
            "DataEnd",
            f"the data section fails its checksum (computed {crc:#010x}, "
            f"recorded {recorded:#010x})",
        )


def _message_index_counts(
    fd: int, path: Path, section: SummarySection
) -> tuple[dict[int, int] | None, dict[int, tuple[int, int]], dict[int, frozenset[int]]]:
    """Messages per channel, first and last time per channel and the channels of each chunk,
    from the message indexes (small: 16 bytes a message). Counts are None where a chunk has
    no message index (then nothing can be counted without reading the chunks)."""
    counts: dict[int, int] = {}
    ranges: dict[int, tuple[int, int]] = {}
    chunk_channels: dict[int, frozenset[int]] = {}
    complete = True
    for at, index in section.chunk_indexes:
        if not index.message_index_offsets:
            complete = False
            continue
        chunk_channels[index.chunk_start_offset] = frozenset(index.message_index_offsets)
        start = index.chunk_start_offset + index.chunk_length
        block = os.pread(fd, index.message_index_length, start)
        try:
            records = iter_records(block, 0, len(block))
            if len(block) != index.message_index_length:
                raise RecordError("its message indexes run past the file")
            for _opcode, body_at, length in records:
                body = memoryview(block)[body_at : body_at + length]
                channel_id, times = parse_message_index(body)
                where = index.message_index_offsets.get(channel_id)
                if where != start + body_at - RECORD_HEAD.size:
                    raise RecordError(
                        f"the message index of channel {channel_id} lies at byte "
                        f"{start + body_at - RECORD_HEAD.size}, not at {where}"
                    )
                if times:
                    counts[channel_id] = counts.get(channel_id, 0) + len(times)
                    first, last = ranges.get(channel_id, (times[0], times[0]))
                    ranges[channel_id] = (min(first, *times), max(last, *times))
        except RecordError as exc:
            raise DamagedLogError(path, at, "ChunkIndex", f"message indexes: {exc}") from None
    return (counts if complete else None), (ranges if complete else {}), chunk_channels


def _check_statistics(path: Path, section: SummarySection, counted: dict[int, int]) -> None:
    assert section.statistics is not None
    recorded = section.statistics.channel_message_counts
    for channel_id in sorted(counted.keys() | recorded.keys()):
        if counted.get(channel_id, 0) != recorded.get(channel_id, 0):
            channel = section.channels.get(channel_id)
            topic = f" ({channel.topic})" if channel else ""
            raise DamagedLogError(
                path,
                section.statistics_at,
                "Statistics",
                f"it counts "
                f"{recorded.get(channel_id, 0)} messages on channel {channel_id}{topic}, its "
                f"message indexes {counted.get(channel_id, 0)}",
            )
    total = sum(counted.values())
    if section.statistics.message_count != total:
        raise DamagedLogError(
            path,
            section.statistics_at,
            "Statistics",
            f"its message count "
            f"{section.statistics.message_count} differs from the message indexes' {total}",
        )


def _read_metadata(
    fd: int, path: Path, section: SummarySection, data_end: int
) -> dict[str, dict[str, str]]:
    metadata: dict[str, dict[str, str]] = {}
    for at, index in section.metadata_indexes:
        if not len(MAGIC) <= index.offset or index.offset + index.length > data_end:
            raise DamagedLogError(
                path,
                at,
                "MetadataIndex",
                f"its record ({index.length} bytes at byte "
                f"{index.offset}) lies outside the data section",
            )
        record = os.pread(fd, index.length, index.offset)
        opcode, length = RECORD_HEAD.unpack_from(record)
        if opcode != METADATA or RECORD_HEAD.size + length != index.length:
            raise DamagedLogError(
                path,
                at,
                "MetadataIndex",
                f"its offset {index.offset} points at a "
                f"{kind_of(opcode)} record, not a Metadata record of {index.length} bytes",
            )
        try:
            found = parse_metadata(memoryview(record)[RECORD_HEAD.size :])
        except RecordError as exc:
            raise DamagedLogError(path, index.offset, "Metadata", str(exc)) from None
        if found.name != index.name:
            raise DamagedLogError(
                path,
                index.offset,
                "Metadata",
                f"its name {found.name!r} differs from its index's {index.name!r}",
            )
        metadata[found.name] = dict(found.metadata)
    return metadata
