"""The walk over a chunk's message records: the replay's one per-message loop besides
publishing, so it runs in C (``_chunk_records.c``) where the package was built with a
compiler, and in Python otherwise. The two do the same thing, and the tests run both.

The Python walk reads records as the reader's parser (:mod:`silog.logs.records`) defines them,
a record head and a message's fields unpacked at once: one walk that also stops at the first
damaged record with the C module's message, keeping what it found before."""

from __future__ import annotations

import mmap
import struct
from typing import Any

from silog.logs.records import MESSAGE, MESSAGE_FIELDS, RECORD_HEAD

# A message record's whole head, read at once: opcode, length, then the message's fields.
_MESSAGE_RECORD = struct.Struct(RECORD_HEAD.format + MESSAGE_FIELDS.format.lstrip("<"))
_new_tuple = tuple.__new__  # cls(...) without a NamedTuple's keyword handling, per message


def parse_message_records_in_python(
    records: mmap.mmap | bytes,
    position: int,
    end: int,
    number: int,
    order: int,
    lo: int,
    hi: int,
    channels: dict[int, tuple[Any, Any]],
    pending: list[Any],
    cls: type[tuple[Any, ...]],
) -> bool:
    """Append ``cls(log_time, number, order + k, schema, channel, data, publish_time,
    sequence)`` to ``pending`` for each message record (the k-th record of
    ``records[position:end]``, counting from 1) whose channel id is in ``channels`` (id to
    (schema, channel)) and whose log time is in ``lo..hi``. True when those messages are in
    log-time order, which they are unless the log was written out of order. Raises ValueError
    saying what is wrong with a damaged chunk; what was appended before stays."""
    append = pending.append
    unpack_head = _MESSAGE_RECORD.unpack_from
    record_head = RECORD_HEAD.size
    data_at = _MESSAGE_RECORD.size
    last_time = -1
    in_order = True
    while position < end:
        try:
            # Read as if every record were a message (they nearly all are) and check after.
            opcode, length, channel_id, sequence, log_time, publish_time = unpack_head(
                records, position
            )
        except struct.error:  # a short record at the very end, which is no message
            try:
                opcode, length = RECORD_HEAD.unpack_from(records, position)
            except struct.error:
                raise ValueError("ends inside a record header") from None
        start = position
        position += record_head + length
        if position > end:
            raise ValueError(f"has a record running {position - end} bytes past its end")
        order += 1
        if opcode != MESSAGE:
            continue
        if length < MESSAGE_FIELDS.size:
            raise ValueError(
                f"has a message record of {length} bytes, shorter than a message's fields"
            )
        found = channels.get(channel_id)
        if found is None or not lo <= log_time <= hi:
            continue
        if log_time < last_time:
            in_order = False
        last_time = log_time
        schema, channel = found
        # Slices of an mmap or of bytes are copies: the message owns its bytes.
        data = records[start + data_at : position]
        append(
            _new_tuple(
                cls, (log_time, number, order, schema, channel, data, publish_time, sequence)
            )
        )
    return in_order


try:
    from silog.replay._chunk_records import parse_message_records
except ImportError:  # installed without a compiler
    parse_message_records = parse_message_records_in_python
NATIVE = parse_message_records is not parse_message_records_in_python
