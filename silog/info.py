"""``silog info``: what a log holds."""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

from silog.log_reader import read_summary


@dataclass(frozen=True)
class TopicInfo:
    topic: str
    type: str
    count: int
    rate_hz: float


def log_info(path: str | os.PathLike[str]) -> dict[str, Any]:
    summary = read_summary(path)
    stats = summary.statistics
    start, end = stats.message_start_time, stats.message_end_time
    duration = (end - start) / 1e9 if stats.message_count else 0.0
    topics: list[TopicInfo] = []
    for channel_id, channel in sorted(summary.channels.items(), key=lambda c: c[1].topic):
        count = stats.channel_message_counts.get(channel_id, 0)
        schema = summary.schemas.get(channel.schema_id)
        # n messages spread evenly over the duration are n - 1 periods apart.
        rate = (count - 1) / duration if count > 1 and duration > 0 else 0.0
        topics.append(TopicInfo(channel.topic, schema.name if schema else "", count, rate))
    return {
        "path": str(summary.path),
        "size_bytes": summary.size,
        "sequence_id": summary.metadata.get("silog", {}).get("sequence_id"),
        "message_count": stats.message_count,
        "start_ns": start,
        "end_ns": end,
        "duration_s": duration,
        "topics": [t.__dict__ for t in topics],
        "metadata": summary.metadata,
    }
