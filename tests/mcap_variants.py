"""Logs that differ only in which optional parts of MCAP their writer included, with what was
written, so a test can compare every read with it.

``writer_variants`` uses the mcap library's own Writer options; ``write_by_hand`` writes what
that Writer cannot: padded records (a newer writer's longer records, which readers must accept)
and records of unknown kinds (which readers must skip), in the data section, inside chunks and
in the summary.
"""

from __future__ import annotations

import itertools
import struct
import zlib
from dataclasses import dataclass
from pathlib import Path

from mcap.data_stream import RecordBuilder
from mcap.reader import make_reader
from mcap.records import (
    Attachment,
    Channel,
    ChunkIndex,
    DataEnd,
    Header,
    McapRecord,
    Message,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
)
from mcap.writer import CompressionType, IndexType, Writer

MAGIC = b"\x89MCAP0\r\n"
Written = tuple[str, int, int, bytes]  # topic, log time, sequence, data


@dataclass(frozen=True)
class Content:
    """What every variant holds: a real silog log's schemas, channels, messages (in file
    order) and metadata."""

    schemas: list[Schema]
    channels: list[Channel]
    messages: list[Message]
    metadata: dict[str, dict[str, str]]

    @classmethod
    def of(cls, log: Path) -> Content:
        with open(log, "rb") as stream:
            reader = make_reader(stream)
            summary = reader.get_summary()
            assert summary is not None
            metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
            messages = [m for _, _, m in reader.iter_messages(log_time_order=False)]
        return cls(
            sorted(summary.schemas.values(), key=lambda s: s.id),
            sorted(summary.channels.values(), key=lambda c: c.id),
            messages,
            metadata,
        )

    def expected(self) -> list[Written]:
        """The messages as a reader gives them: log-time order, ties in file order."""
        topic = {c.id: c.topic for c in self.channels}
        written = [(topic[m.channel_id], m.log_time, m.sequence, m.data) for m in self.messages]
        return sorted(written, key=lambda w: w[1])


INDEXES = {
    "all": IndexType.ALL,
    "none": IndexType.NONE,
    "chunk": IndexType.CHUNK,
    "chunk+message": IndexType.CHUNK | IndexType.MESSAGE,
    "metadata+attachment": IndexType.METADATA | IndexType.ATTACHMENT,
}
COMPRESSIONS = {
    "none": CompressionType.NONE,
    "lz4": CompressionType.LZ4,
    "zstd": CompressionType.ZSTD,
}


def writer_variants() -> list[dict[str, object]]:
    """Every combination of the Writer's options (compression only where there are chunks)."""
    variants = []
    for chunking, statistics, offsets, index, channels, schemas in itertools.product(
        (True, False), (True, False), (True, False), INDEXES, (True, False), (True, False)
    ):
        for compression in COMPRESSIONS if chunking else ("none",):
            variants.append(
                {
                    "use_chunking": chunking,
                    "use_statistics": statistics,
                    "use_summary_offsets": offsets,
                    "index_types": index,
                    "repeat_channels": channels,
                    "repeat_schemas": schemas,
                    "compression": compression,
                }
            )
    return variants


def variant_name(options: dict[str, object]) -> str:
    flags = [
        "chunked" if options["use_chunking"] else "unchunked",
        "stats" if options["use_statistics"] else "nostats",
        "offsets" if options["use_summary_offsets"] else "nooffsets",
        f"idx-{str(options['index_types']).replace('+', '-')}",
        "rch" if options["repeat_channels"] else "norch",
        "rsc" if options["repeat_schemas"] else "norsc",
        str(options["compression"]),
    ]
    return "_".join(flags) + ".mcap"


def write_variant(
    content: Content, path: Path, options: dict[str, object], chunk_size: int = 16 << 10
) -> Path:
    """``content`` written with the Writer's ``options`` (as writer_variants gives them),
    with one attachment."""
    with open(path, "wb") as stream:
        writer = Writer(
            stream,
            chunk_size=chunk_size,
            compression=COMPRESSIONS[str(options["compression"])],
            index_types=INDEXES[str(options["index_types"])],
            repeat_channels=bool(options["repeat_channels"]),
            repeat_schemas=bool(options["repeat_schemas"]),
            use_chunking=bool(options["use_chunking"]),
            use_statistics=bool(options["use_statistics"]),
            use_summary_offsets=bool(options["use_summary_offsets"]),
        )
        writer.start(profile="ros2", library="variant-test")
        write_content(writer, content)
        writer.add_attachment(1, 2, "note.txt", "text/plain", b"an attachment")
        writer.finish()
    return path


def write_content(writer: Writer, content: Content) -> None:
    """``content``'s schemas, channels, messages and metadata through a started Writer."""
    schema_ids = {s.id: writer.register_schema(s.name, s.encoding, s.data) for s in content.schemas}
    channel_ids = {
        c.id: writer.register_channel(
            c.topic, c.message_encoding, schema_ids.get(c.schema_id, 0), c.metadata
        )
        for c in content.channels
    }
    for m in content.messages:
        writer.add_message(
            channel_ids[m.channel_id], m.log_time, m.data, m.publish_time, m.sequence
        )
    for name, data in content.metadata.items():
        writer.add_metadata(name, data)


def empty_log(path: Path, *, statistics: bool = True) -> Path:
    """A valid log without messages: a schema, a channel, metadata and an attachment."""
    with open(path, "wb") as stream:
        writer = Writer(stream, use_statistics=statistics)
        writer.start(profile="ros2", library="variant-test")
        schema = writer.register_schema("std_msgs/msg/String", "ros2msg", b"string data")
        writer.register_channel("/chatter", "cdr", schema)
        writer.add_metadata("note", {"what": "nothing recorded"})
        writer.add_attachment(1, 2, "note.txt", "text/plain", b"an attachment")
        writer.finish()
    return path


# --- by hand ------------------------------------------------------------------------------

UNKNOWN_OPCODE = 0x7F  # not a record kind of the specification: readers must skip it


def _record(record: McapRecord, padding: int) -> bytes:
    """The record's bytes with ``padding`` zero bytes appended to its body (and counted in
    its length), as a newer writer's longer record would be."""
    builder = RecordBuilder()
    record.write(builder)
    data = bytearray(builder.end())
    (length,) = struct.unpack_from("<Q", data, 1)
    struct.pack_into("<Q", data, 1, length + padding)
    return bytes(data) + bytes(padding)


def _unknown(size: int = 11) -> bytes:
    return struct.pack("<BQ", UNKNOWN_OPCODE, size) + bytes(range(size))


def write_by_hand(content: Content, path: Path, *, chunked: bool, padding: int = 5) -> Path:
    """``content`` with every record but messages (whose data is the rest of the record)
    padded by ``padding`` bytes and unknown records in the
    data section, inside chunks and in the summary; chunk indexes, message indexes,
    statistics, metadata indexes and both CRCs as a complete log has them."""
    out = bytearray(MAGIC)
    out += _record(Header(profile="ros2", library="by-hand"), padding)
    out += _unknown()
    for schema in content.schemas:
        out += _record(schema, padding)
    for channel in content.channels:
        out += _record(channel, padding)
    chunk_indexes: list[ChunkIndex] = []
    groups = [content.messages[i : i + 40] for i in range(0, len(content.messages), 40)]
    for group in groups:
        if not chunked:
            for message in group:
                out += _record(message, 0)  # a message's data is the rest of its record
            out += _unknown()
            continue
        records = bytearray(_unknown())
        positions: dict[int, list[tuple[int, int]]] = {}
        for message in group:
            positions.setdefault(message.channel_id, []).append((message.log_time, len(records)))
            records += _record(message, 0)
        chunk_at = len(out)
        chunk = _chunk_record(bytes(records), group, padding)
        out += chunk
        index_at = len(out)
        offsets = {}
        for channel_id, entries in positions.items():
            offsets[channel_id] = len(out)
            out += _record(MessageIndex(channel_id=channel_id, records=entries), 0)
        chunk_indexes.append(
            ChunkIndex(
                message_start_time=min(m.log_time for m in group),
                message_end_time=max(m.log_time for m in group),
                chunk_start_offset=chunk_at,
                chunk_length=len(chunk),
                message_index_offsets=offsets,
                message_index_length=len(out) - index_at,
                compression="",
                compressed_size=len(records),
                uncompressed_size=len(records),
            )
        )
    metadata_indexes = []
    for name, data in content.metadata.items():
        record = _record(Metadata(name=name, metadata=data), padding)
        metadata_indexes.append(MetadataIndex(offset=len(out), length=len(record), name=name))
        out += record
    out += _record(Attachment(1, 2, "note.txt", "text/plain", b"an attachment"), 0)
    out += _record(DataEnd(data_section_crc=zlib.crc32(out)), padding)
    summary_start = len(out)
    for schema in content.schemas:
        out += _record(schema, padding)
    for channel in content.channels:
        out += _record(channel, padding)
    counts: dict[int, int] = {}
    for message in content.messages:
        counts[message.channel_id] = counts.get(message.channel_id, 0) + 1
    times = [m.log_time for m in content.messages]
    out += _record(
        Statistics(
            message_count=len(content.messages),
            schema_count=len(content.schemas),
            channel_count=len(content.channels),
            attachment_count=1,
            metadata_count=len(content.metadata),
            chunk_count=len(chunk_indexes),
            message_start_time=min(times),
            message_end_time=max(times),
            channel_message_counts=counts,
        ),
        padding,
    )
    for index in chunk_indexes:
        out += _record(index, padding)
    for index in metadata_indexes:
        out += _record(index, padding)
    out += _unknown()
    out += struct.pack("<BQQQ", 0x02, 20, summary_start, 0)
    out += struct.pack("<I", zlib.crc32(out[summary_start:]))
    out += MAGIC
    path.write_bytes(bytes(out))
    return path


def _chunk_record(records: bytes, group: list[Message], padding: int) -> bytes:
    body = struct.pack(
        "<QQQII",
        min(m.log_time for m in group),
        max(m.log_time for m in group),
        len(records),
        zlib.crc32(records),
        0,
    )
    body += struct.pack("<Q", len(records)) + records + bytes(padding)
    return struct.pack("<BQ", 0x06, len(body)) + body


def record_boundaries(path: Path) -> list[tuple[int, int]]:
    """(offset, opcode) of each top-level record, and the file's end as (size, -1)."""
    data = path.read_bytes()
    found = []
    position = len(MAGIC)
    while position + 9 <= len(data) - len(MAGIC):
        opcode, length = struct.unpack_from("<BQ", data, position)
        found.append((position, opcode))
        position += 9 + length
    return [*found, (len(data), -1)]
