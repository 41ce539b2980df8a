"""A Chunk record's records: decompressed, checked against the chunk's CRC, walked."""

from __future__ import annotations

from isal.isal_zlib import crc32

from silog.logs.errors import RecordError
from silog.logs.records import ChunkHead, parse_chunk_head


def chunk_records(body: bytes | memoryview, check_crc: bool) -> tuple[ChunkHead, bytes]:
    """The head of a Chunk record and its records, uncompressed. RecordError when the chunk
    does not decompress to its recorded size or (with ``check_crc``) fails its checksum."""
    head = parse_chunk_head(body)
    data = body[head.records_at : head.records_at + head.records_length]
    if head.compression:
        try:
            records = decompress(head.compression, data, head.uncompressed_size)
        except Exception as exc:  # zstandard.ZstdError, lz4's RuntimeError
            reason = f"its records do not decompress ({head.compression}: {exc})"
            raise RecordError(reason) from None
    else:
        records = bytes(data)
    if len(records) != head.uncompressed_size:
        raise RecordError(
            f"its records are {len(records)} bytes uncompressed, "
            f"not the {head.uncompressed_size} it records"
        )
    # A writer may leave the checksum out (0). ISA-L's CRC-32 is several times zlib's speed.
    if check_crc and head.uncompressed_crc and crc32(records) != head.uncompressed_crc:
        raise RecordError(
            f"its records fail their checksum (computed {crc32(records):#010x}, "
            f"recorded {head.uncompressed_crc:#010x})"
        )
    return head, records


def decompress(compression: str, data: bytes | memoryview, size: int) -> bytes:
    """A chunk's records, uncompressed (at most ``size`` bytes of zstd); raises what the codec
    raises on bad data."""
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(bytes(data))
    import zstandard  # parse_chunk_head admits only "", "lz4" and "zstd"

    return zstandard.ZstdDecompressor().decompress(bytes(data), max_output_size=size)
