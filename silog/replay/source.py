"""Messages of one or more logs in log-time order, with bounded read-ahead.

Each log is read by the mcap reader chunk by chunk; logs are merged with a heap holding one
message per log, so memory is a chunk per log however long the logs are. Ties in log time keep
the order of the files on the command line, then the order within the file.
"""

from __future__ import annotations

import heapq
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from mcap.reader import make_reader
from mcap.records import Channel, Message, Schema

from silog.log_reader import LogError, read_summary


@dataclass(frozen=True)
class TopicFilter:
    include: re.Pattern[str] | None = None
    exclude: re.Pattern[str] | None = None

    def __call__(self, topic: str) -> bool:
        if self.include is not None and not self.include.search(topic):
            return False
        return not (self.exclude is not None and self.exclude.search(topic))


@dataclass(frozen=True)
class LogMessage:
    log_index: int
    schema: Schema | None
    channel: Channel
    message: Message

    @property
    def log_time(self) -> int:
        return self.message.log_time


def time_range(paths: list[Path]) -> tuple[int, int]:
    """First and last log time over all ``paths``."""
    summaries = [read_summary(p) for p in paths]
    starts = [s.statistics.message_start_time for s in summaries if s.statistics.message_count]
    ends = [s.statistics.message_end_time for s in summaries if s.statistics.message_count]
    if not starts:
        raise LogError(f"no messages in {', '.join(map(str, paths))}")
    return min(starts), max(ends)


def merged_messages(
    paths: list[Path],
    *,
    start_ns: int | None = None,
    end_ns: int | None = None,
    topics: TopicFilter | None = None,
) -> Iterator[LogMessage]:
    """All messages of ``paths`` with ``start_ns <= log time <= end_ns`` in time order."""
    topics = topics or TopicFilter()
    streams = [open(p, "rb") for p in paths]  # noqa: SIM115 - closed below
    try:
        iterators = []
        for number, stream in enumerate(streams):
            reader = make_reader(stream)
            iterators.append(
                _tagged(
                    number,
                    reader.iter_messages(
                        start_time=start_ns,
                        end_time=None if end_ns is None else end_ns + 1,
                        log_time_order=True,
                    ),
                    topics,
                )
            )
        for _, _, _, item in heapq.merge(*iterators):
            yield item
    finally:
        for stream in streams:
            stream.close()


def _tagged(
    number: int, messages: Iterator[tuple[Schema | None, Channel, Message]], topics: TopicFilter
) -> Iterator[tuple[int, int, int, LogMessage]]:
    for order, (schema, channel, message) in enumerate(messages):
        if topics(channel.topic):
            yield message.log_time, number, order, LogMessage(number, schema, channel, message)
