"""Re-stamping serialized messages instead of serializing them again.

Most of a log's messages differ from frame to frame only in ``header.stamp`` (camera infos, the
ego marker) or in one byte array (images). Every such type begins with ``std_msgs/Header``, so
in little-endian CDR the stamp sits right after the 4-byte encapsulation header: int32 seconds at
offset 4, uint32 nanoseconds at offset 8. Patching those 8 bytes gives exactly the bytes a full
serialization would, for a fraction of the cost on the conversion's hot path.
"""

from __future__ import annotations

import struct

_LITTLE_ENDIAN_CDR = b"\x00\x01\x00\x00"
_STAMP = struct.Struct("<iI")
_LENGTH = struct.Struct("<I")


def restamp(cdr: bytes, t_ns: int) -> bytes:
    """``cdr`` (a message starting with a Header) with its stamp set to ``t_ns``."""
    if cdr[:4] != _LITTLE_ENDIAN_CDR:
        raise ValueError("restamp needs little-endian CDR")
    return b"".join((cdr[:4], _STAMP.pack(t_ns // 1_000_000_000, t_ns % 1_000_000_000), cdr[12:]))


class TrailingBytesTemplate:
    """A message whose last field is a ``uint8[]`` (CompressedImage ``data``): the serialized
    message with that array empty, and the array appended per message."""

    def __init__(self, cdr_with_empty_array: bytes) -> None:
        if cdr_with_empty_array[-4:] != b"\x00\x00\x00\x00":
            raise ValueError("the template's last field must be an empty byte array")
        self._prefix = cdr_with_empty_array[:-4]

    def fill(self, t_ns: int, data: bytes) -> bytes:
        head = restamp(self._prefix, t_ns)
        return b"".join((head, _LENGTH.pack(len(data)), data))
