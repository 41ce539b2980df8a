"""MCAP record bodies parsed from bytes, into the mcap library's record classes.

Our own parsers rather than the library's: its readers raise whatever ``struct`` or a UTF-8
decode raises on a damaged field (``struct.error``, ``UnicodeDecodeError``), far from the file
offset. Here every malformed body is a RecordError saying which field is wrong, and a body
longer than its fields (a record padded by a newer writer) is accepted, as the specification
asks.
"""

from __future__ import annotations

import mmap
import struct
from typing import NamedTuple

from mcap.records import (
    Channel,
    ChunkIndex,
    Footer,
    Message,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
)

from silog.logs.errors import RecordError

MAGIC = b"\x89MCAP0\r\n"
RECORD_HEAD = struct.Struct("<BQ")  # opcode, body length

HEADER = 0x01
FOOTER = 0x02
SCHEMA = 0x03
CHANNEL = 0x04
MESSAGE = 0x05
CHUNK = 0x06
MESSAGE_INDEX = 0x07
CHUNK_INDEX = 0x08
ATTACHMENT = 0x09
ATTACHMENT_INDEX = 0x0A
STATISTICS = 0x0B
METADATA = 0x0C
METADATA_INDEX = 0x0D
SUMMARY_OFFSET = 0x0E
DATA_END = 0x0F

KINDS = {
    HEADER: "Header",
    FOOTER: "Footer",
    SCHEMA: "Schema",
    CHANNEL: "Channel",
    MESSAGE: "Message",
    CHUNK: "Chunk",
    MESSAGE_INDEX: "MessageIndex",
    CHUNK_INDEX: "ChunkIndex",
    ATTACHMENT: "Attachment",
    ATTACHMENT_INDEX: "AttachmentIndex",
    STATISTICS: "Statistics",
    METADATA: "Metadata",
    METADATA_INDEX: "MetadataIndex",
    SUMMARY_OFFSET: "SummaryOffset",
    DATA_END: "DataEnd",
}

FOOTER_RECORD_SIZE = RECORD_HEAD.size + 20  # summary start u64, offset start u64, crc u32
DATA_END_RECORD_SIZE = RECORD_HEAD.size + 4
MESSAGE_FIELDS = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
# A chunk's fields before its compression name: message start and end time, uncompressed size
# and crc, the name's length.
CHUNK_FIELDS = struct.Struct("<QQQII")
_COMPRESSIONS = {b"": "", b"lz4": "lz4", b"zstd": "zstd"}


def kind_of(opcode: int) -> str:
    return KINDS.get(opcode, f"0x{opcode:02x}")  # a record kind newer than this reader


class Fields:
    """Reads a record body's fields in order; running out, or text that is not UTF-8, is a
    RecordError naming the field."""

    __slots__ = ("_data", "_position")

    def __init__(self, data: bytes | memoryview | mmap.mmap, position: int = 0) -> None:
        self._data = data
        self._position = position

    @property
    def position(self) -> int:
        return self._position

    def unpack(self, fmt: struct.Struct, field: str) -> tuple[int, ...]:
        """Fixed-size fields at once; ``field`` names them in the error."""
        try:
            values = fmt.unpack_from(self._data, self._position)
        except struct.error:
            raise RecordError(f"ends inside its {field}") from None
        self._position += fmt.size
        return values

    def u16(self, field: str) -> int:
        return self.unpack(_U16, field)[0]

    def u32(self, field: str) -> int:
        return self.unpack(_U32, field)[0]

    def u64(self, field: str) -> int:
        return self.unpack(_U64, field)[0]

    def raw(self, length: int, field: str) -> bytes:
        end = self._position + length
        if end > len(self._data):
            raise RecordError(f"its {field} runs {end - len(self._data)} bytes past the record")
        value = bytes(self._data[self._position : end])
        self._position = end
        return value

    def text(self, field: str) -> str:
        data = self.raw(self.u32(f"{field} length"), field)
        try:
            return data.decode()
        except UnicodeDecodeError as exc:
            raise RecordError(f"its {field} is not UTF-8 (byte {exc.start})") from None

    def prefixed_bytes(self, field: str, wide: bool = False) -> bytes:
        length = self.u64(f"{field} length") if wide else self.u32(f"{field} length")
        return self.raw(length, field)

    def text_map(self, field: str) -> dict[str, str]:
        end = self._map_end(field)
        found: dict[str, str] = {}
        while self._position < end:
            key = self.text(f"{field} key")
            found[key] = self.text(f"{field} value")
        self._check_map_end(end, field)
        return found

    def u16_u64_map(self, field: str) -> dict[int, int]:
        end = self._map_end(field)
        found: dict[int, int] = {}
        while self._position < end:
            key, value = self.unpack(_U16_U64, field)
            found[key] = value
        self._check_map_end(end, field)
        return found

    def _map_end(self, field: str) -> int:
        length = self.u32(f"{field} length")
        end = self._position + length
        if end > len(self._data):
            raise RecordError(f"its {field} runs {end - len(self._data)} bytes past the record")
        return end

    def _check_map_end(self, end: int, field: str) -> None:
        if self._position != end:
            raise RecordError(f"its {field} entries overrun the map's length")


_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_U16_U64 = struct.Struct("<HQ")


def parse_schema(body: bytes | memoryview) -> Schema:
    fields = Fields(body)
    schema_id = fields.u16("id")
    name = fields.text("name")
    encoding = fields.text("encoding")
    data = fields.prefixed_bytes("data")
    if schema_id == 0:
        raise RecordError("has id 0, which means 'no schema'")
    return Schema(id=schema_id, name=name, encoding=encoding, data=data)


def parse_channel(body: bytes | memoryview) -> Channel:
    fields = Fields(body)
    channel_id = fields.u16("id")
    schema_id = fields.u16("schema id")
    topic = fields.text("topic")
    encoding = fields.text("message encoding")
    metadata = fields.text_map("metadata")
    return Channel(
        id=channel_id,
        schema_id=schema_id,
        topic=topic,
        message_encoding=encoding,
        metadata=metadata,
    )


def parse_message(body: bytes | memoryview) -> Message:
    try:
        channel_id, sequence, log_time, publish_time = MESSAGE_FIELDS.unpack_from(body)
    except struct.error:
        raise RecordError(f"is {len(body)} bytes, shorter than a message's fields") from None
    return Message(
        channel_id=channel_id,
        sequence=sequence,
        log_time=log_time,
        publish_time=publish_time,
        data=bytes(body[MESSAGE_FIELDS.size :]),
    )


class ChunkHead(NamedTuple):
    """A Chunk record's fields before its records, and where in the body the records lie (a
    tuple: a frozen dataclass costs more to build than the rest of the parse)."""

    message_start_time: int
    message_end_time: int
    uncompressed_size: int
    uncompressed_crc: int
    compression: str
    records_at: int  # offset of the records in the chunk's body
    records_length: int


def parse_chunk_head(
    data: bytes | memoryview | mmap.mmap, body_length: int | None = None, at: int = 0
) -> ChunkHead:
    """The head of the Chunk record whose body starts at ``data[at]``; ``data`` may end before
    the body does when ``body_length`` says how long the whole body is (to check a chunk
    index's claims without reading it). The replay parses every chunk's head as it plays,
    straight from a memory map: the fixed fields are read at once."""
    fields = Fields(data, at)
    start, end, size, crc, name_length = fields.unpack(
        CHUNK_FIELDS, "message times, uncompressed size and crc, or compression length"
    )
    if name_length > 64:
        raise RecordError(f"its compression name is {name_length} bytes long")
    compression_bytes = fields.raw(name_length, "compression")
    compression = _COMPRESSIONS.get(compression_bytes)
    if compression is None:
        try:
            unknown = compression_bytes.decode()
        except UnicodeDecodeError:
            raise RecordError(f"its compression {compression_bytes!r} is not UTF-8") from None
        raise RecordError(f"has an unknown compression {unknown!r}")
    records_length = fields.u64("records length")
    total = len(data) - at if body_length is None else body_length
    records_at = fields.position - at
    if records_at + records_length > total:
        raise RecordError(
            f"its records ({records_length} bytes) run "
            f"{records_at + records_length - total} bytes past the record"
        )
    if start > end:
        raise RecordError(f"its message start time {start} is after its end time {end}")
    return ChunkHead(start, end, size, crc, compression, records_at, records_length)


def parse_chunk_index(body: bytes | memoryview) -> ChunkIndex:
    fields = Fields(body)
    start = fields.u64("message start time")
    end = fields.u64("message end time")
    offset = fields.u64("chunk start offset")
    length = fields.u64("chunk length")
    index_offsets = fields.u16_u64_map("message index offsets")
    index_length = fields.u64("message index length")
    compression = fields.text("compression")
    compressed = fields.u64("compressed size")
    uncompressed = fields.u64("uncompressed size")
    return ChunkIndex(
        message_start_time=start,
        message_end_time=end,
        chunk_start_offset=offset,
        chunk_length=length,
        message_index_offsets=index_offsets,
        message_index_length=index_length,
        compression=compression,
        compressed_size=compressed,
        uncompressed_size=uncompressed,
    )


def parse_statistics(body: bytes | memoryview) -> Statistics:
    fields = Fields(body)
    return Statistics(
        message_count=fields.u64("message count"),
        schema_count=fields.u16("schema count"),
        channel_count=fields.u32("channel count"),
        attachment_count=fields.u32("attachment count"),
        metadata_count=fields.u32("metadata count"),
        chunk_count=fields.u32("chunk count"),
        message_start_time=fields.u64("message start time"),
        message_end_time=fields.u64("message end time"),
        channel_message_counts=fields.u16_u64_map("channel message counts"),
    )


def parse_metadata(body: bytes | memoryview) -> Metadata:
    fields = Fields(body)
    name = fields.text("name")
    return Metadata(name=name, metadata=fields.text_map("metadata"))


def parse_metadata_index(body: bytes | memoryview) -> MetadataIndex:
    fields = Fields(body)
    return MetadataIndex(
        offset=fields.u64("offset"), length=fields.u64("length"), name=fields.text("name")
    )


def parse_footer(body: bytes | memoryview) -> Footer:
    fields = Fields(body)
    return Footer(
        summary_start=fields.u64("summary start"),
        summary_offset_start=fields.u64("summary offset start"),
        summary_crc=fields.u32("summary crc"),
    )


def parse_data_end(body: bytes | memoryview) -> int:
    """The data section's CRC (0: not recorded)."""
    return Fields(body).u32("data section crc")


def parse_message_index(body: bytes | memoryview) -> tuple[int, list[int]]:
    """(channel id, log times) of a MessageIndex record."""
    fields = Fields(body)
    channel_id = fields.u16("channel id")
    length = fields.u32("records length")
    if length % 16:
        raise RecordError(f"its records are {length} bytes, not a multiple of 16")
    entries = fields.raw(length, "records")
    pairs = struct.unpack(f"<{length // 8}Q", entries)
    return channel_id, list(pairs[0::2])


def iter_records(data: bytes | memoryview, start: int, end: int) -> list[tuple[int, int, int]]:
    """(opcode, body offset, body length) of each record in ``data[start:end]``, which must
    hold whole records (a chunk's records, the summary section)."""
    found = []
    position = start
    while position < end:
        if position + RECORD_HEAD.size > end:
            raise RecordError("ends inside a record header", at=position)
        opcode, length = RECORD_HEAD.unpack_from(data, position)
        body = position + RECORD_HEAD.size
        if body + length > end:
            raise RecordError(
                f"a {kind_of(opcode)} record runs {body + length - end} bytes past the end",
                at=position,
            )
        found.append((opcode, body, length))
        position = body + length
    return found
