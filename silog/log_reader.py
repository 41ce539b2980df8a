"""Reading silog logs with the plain mcap reader: summaries, metadata, raw messages."""

from __future__ import annotations

import os
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, ChunkIndex, Message, Schema, Statistics
from mcap.stream_reader import CRCValidationError

MAGIC = b"\x89MCAP0\r\n"


class LogError(Exception):
    """A file that is not a readable MCAP log."""


def is_complete_mcap(path: str | os.PathLike[str]) -> bool:
    """True when ``path`` starts and ends with the MCAP magic (a finished file)."""
    try:
        size = os.path.getsize(path)
        if size < 2 * len(MAGIC):
            return False
        with open(path, "rb") as stream:
            head = stream.read(len(MAGIC))
            stream.seek(size - len(MAGIC))
            return head == MAGIC and stream.read(len(MAGIC)) == MAGIC
    except OSError:
        return False


@dataclass(frozen=True)
class LogSummary:
    path: Path
    size: int
    statistics: Statistics
    channels: dict[int, Channel]
    schemas: dict[int, Schema]
    metadata: dict[str, dict[str, str]]
    chunk_indexes: list[ChunkIndex]

    @property
    def sequence_id(self) -> str | None:
        """The sequence the log holds, as its writer recorded it (None: not recorded)."""
        for record in ("silog", "wod"):
            value = self.metadata.get(record, {}).get("sequence_id")
            if value:
                return value
        return None


def channel_time_ranges(summary: LogSummary) -> dict[int, tuple[int, int]]:
    """First and last log time per channel, from the chunks' message indexes alone (no
    message data is read or decompressed)."""
    ranges: dict[int, tuple[int, int]] = {}
    with open(summary.path, "rb") as stream:
        for chunk in summary.chunk_indexes:
            if not chunk.message_index_offsets:
                continue
            start = min(chunk.message_index_offsets.values())
            stream.seek(start)
            block = stream.read(chunk.message_index_length)
            for channel_id, times in _message_index_times(block):
                if times:
                    first, last = ranges.get(channel_id, (times[0], times[0]))
                    ranges[channel_id] = (min(first, *times), max(last, *times))
    return ranges


_MESSAGE_INDEX_OPCODE = 0x07


def _message_index_times(block: bytes) -> list[tuple[int, list[int]]]:
    """(channel id, log times) of each MessageIndex record in a chunk's index block:
    opcode u8, length u64, channel id u16, records length u32, then (time u64, offset u64)*."""
    found = []
    position = 0
    while position + 9 <= len(block):
        opcode, length = struct.unpack_from("<BQ", block, position)
        body = position + 9
        if opcode == _MESSAGE_INDEX_OPCODE:
            channel_id, size = struct.unpack_from("<HI", block, body)
            pairs = struct.unpack_from(f"<{size // 8}Q", block, body + 6)
            found.append((channel_id, list(pairs[0::2])))
        position = body + length
    return found


def read_summary(path: str | os.PathLike[str]) -> LogSummary:
    path = Path(path)
    if not path.is_file():
        raise LogError(f"{path}: {'is not a file' if path.exists() else 'does not exist'}")
    if not is_complete_mcap(path):
        raise LogError(f"{path}: not a complete MCAP file (missing magic; truncated or not MCAP)")
    try:
        with open(path, "rb") as stream:
            reader = make_reader(stream)
            summary = reader.get_summary()
            if summary is None or summary.statistics is None:
                raise LogError(f"{path}: MCAP file without a summary section")
            metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    except McapError as exc:
        raise LogError(f"{path}: {exc}") from exc
    return LogSummary(
        path=path,
        size=path.stat().st_size,
        statistics=summary.statistics,
        channels=dict(summary.channels),
        schemas=dict(summary.schemas),
        metadata=metadata,
        chunk_indexes=list(summary.chunk_indexes),
    )


def iter_raw_messages(
    path: str | os.PathLike[str], topics: list[str] | None = None
) -> Iterator[tuple[Schema | None, Channel, Message]]:
    """Messages in log-time order with their channel and schema, undecoded. Chunk checksums
    are checked, so a log damaged inside a chunk is an error, not a silently shorter read."""
    with open(path, "rb") as stream:
        reader = make_reader(stream, validate_crcs=True)
        try:
            yield from reader.iter_messages(topics=topics, log_time_order=True)
        except CRCValidationError as exc:
            raise LogError(f"{path}: damaged: {exc}") from exc
        except McapError as exc:
            raise LogError(f"{path}: {exc}") from exc
