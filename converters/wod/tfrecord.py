"""TFRecord framing: ``u64 length | u32 masked_crc(length) | data | u32 masked_crc(data)``.

All integers little-endian; CRCs are CRC32C, masked as TensorFlow does. There is no header or
index, so a corrupt length makes the rest of a file unreadable: it is reported, never guessed.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from typing import BinaryIO

import crc32c

HEADER_SIZE = 12  # length + length CRC
FOOTER_SIZE = 4  # data CRC
RECORD_OVERHEAD = HEADER_SIZE + FOOTER_SIZE
_MASK_DELTA = 0xA282EAD8


class TFRecordError(Exception):
    """A record that cannot be read; names the file and byte offset."""

    def __init__(self, path: str | os.PathLike[str], offset: int, reason: str) -> None:
        self.path = os.fspath(path)
        self.offset = offset
        self.reason = reason
        super().__init__(f"{self.path} @ offset {offset}: {reason}")


class CorruptRecordError(TFRecordError):
    """A CRC mismatch."""


class TruncatedRecordError(TFRecordError):
    """The file ends inside a record."""


def masked_crc32c(data: bytes | memoryview) -> int:
    crc = crc32c.crc32c(data)
    return (((crc >> 15) | (crc << 17)) + _MASK_DELTA) & 0xFFFFFFFF


def encode_record(payload: bytes) -> bytes:
    length = struct.pack("<Q", len(payload))
    return b"".join(
        (
            length,
            struct.pack("<I", masked_crc32c(length)),
            payload,
            struct.pack("<I", masked_crc32c(payload)),
        )
    )


@dataclass(frozen=True)
class RecordHeader:
    """Where one record's payload lies in its file."""

    offset: int  # of the record (its length field)
    length: int  # of the payload

    @property
    def data_offset(self) -> int:
        return self.offset + HEADER_SIZE

    @property
    def end(self) -> int:
        return self.offset + RECORD_OVERHEAD + self.length


def read_header(
    stream: BinaryIO, path: str | os.PathLike[str], offset: int, size: int
) -> RecordHeader:
    """Read and check the 12-byte header at ``offset`` of a file of ``size`` bytes."""
    head = stream.read(HEADER_SIZE)
    if len(head) < HEADER_SIZE:
        raise TruncatedRecordError(
            path, offset, f"file ends inside a record header ({len(head)} of 12 bytes)"
        )
    length_bytes = head[:8]
    (stored_crc,) = struct.unpack_from("<I", head, 8)
    if masked_crc32c(length_bytes) != stored_crc:
        raise CorruptRecordError(path, offset, "length CRC mismatch (rest of the file unreadable)")
    header = RecordHeader(offset, struct.unpack("<Q", length_bytes)[0])
    if header.end > size:
        raise TruncatedRecordError(
            path,
            offset,
            f"record of {header.length} bytes runs past the end of the file ({size} bytes)",
        )
    return header


def iter_headers(path: str | os.PathLike[str]) -> Iterator[tuple[RecordHeader, BinaryIO]]:
    """Walk a file record by record, seeking past payloads.

    Yields each header with the open stream positioned at its payload, so a caller may read a
    prefix of it. Raises :class:`TFRecordError` where the framing breaks; records before that
    point have been yielded.
    """
    size = os.path.getsize(path)
    with open(path, "rb") as stream:
        offset = 0
        while offset < size:
            stream.seek(offset)
            header = read_header(stream, path, offset, size)
            yield header, stream
            offset = header.end


def read_payload(stream: BinaryIO, path: str | os.PathLike[str], header: RecordHeader) -> bytes:
    """Read one payload by offset and check its data CRC."""
    stream.seek(header.data_offset)
    blob = stream.read(header.length + FOOTER_SIZE)
    if len(blob) < header.length + FOOTER_SIZE:
        raise TruncatedRecordError(path, header.offset, "file ends inside the record's data")
    payload = blob[: header.length]
    (stored_crc,) = struct.unpack_from("<I", blob, header.length)
    if masked_crc32c(payload) != stored_crc:
        raise CorruptRecordError(path, header.offset, "data CRC mismatch")
    return payload


def iter_payloads(path: str | os.PathLike[str]) -> Iterator[bytes]:
    """Every payload of a file in order, CRC-checked."""
    for header, stream in iter_headers(path):
        yield read_payload(stream, path, header)
