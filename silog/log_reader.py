"""Reading silog logs: summaries, metadata, raw messages, for every file the MCAP
specification allows (see silog.logs for how).

Every command reads logs through here, so every command gets the same answers: a summary-less
or statistics-less log is scanned, a log cut short by a crash is read up to its last complete
record (``LogSummary.recovery`` says what was lost), and a damaged one is a DamagedLogError
naming file, byte offset and record kind.
"""

from __future__ import annotations

import os
from collections.abc import Iterator

from mcap.records import Channel, Message, Schema

from silog.logs.errors import DamagedLogError, LogError
from silog.logs.layout import LogSummary, LooseRun, Recovery
from silog.logs.messages import iter_messages
from silog.logs.reading import load_summary
from silog.logs.records import MAGIC

__all__ = [
    "MAGIC",
    "DamagedLogError",
    "LogError",
    "LogSummary",
    "LooseRun",
    "Recovery",
    "channel_time_ranges",
    "is_complete_mcap",
    "iter_raw_messages",
    "read_summary",
]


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


def read_summary(path: str | os.PathLike[str], *, check_crc: bool = True) -> LogSummary:
    """The log's summary, its checksums checked unless ``check_crc`` is off. Raises LogError
    (DamagedLogError for damage, with file, offset and record kind)."""
    return load_summary(path, check_crc=check_crc)


def iter_raw_messages(
    log: str | os.PathLike[str] | LogSummary,
    topics: list[str] | None = None,
    *,
    check_crc: bool = True,
) -> Iterator[tuple[Schema | None, Channel, Message]]:
    """Messages in log-time order with their channel and schema, undecoded. Chunk checksums
    are checked, so a log damaged inside a chunk is an error, not a silently shorter read.
    ``log`` is a path or a summary already read (which saves reading it again)."""
    summary = log if isinstance(log, LogSummary) else read_summary(log, check_crc=check_crc)
    yield from iter_messages(summary, topics, check_crc=check_crc)


def channel_time_ranges(summary: LogSummary) -> dict[int, tuple[int, int]]:
    """First and last log time per channel: from the message indexes or the scan where they
    give it, else from the messages themselves (a log with chunks but no message indexes)."""
    counted = {c for c, n in summary.statistics.channel_message_counts.items() if n}
    if counted <= summary.channel_ranges.keys():
        return dict(summary.channel_ranges)
    ranges: dict[int, tuple[int, int]] = {}
    for _, channel, message in iter_messages(summary):
        first, last = ranges.get(channel.id, (message.log_time, message.log_time))
        ranges[channel.id] = (min(first, message.log_time), max(last, message.log_time))
    return ranges
