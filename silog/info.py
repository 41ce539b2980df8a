"""``silog info``: what a log holds."""

from __future__ import annotations

import os
from collections import Counter
from dataclasses import dataclass
from typing import Any

from silog.log_reader import (
    LogSummary,
    channel_time_ranges,
    iter_raw_messages,
    read_summary,
)
from silog.logformat import topics
from silog.logs.decoding import decode_or_raise
from silog.schema_decoder import SchemaDecoder

# Shared by every log of a run: a decoder builds its types once per distinct schema text.
_DECODER = SchemaDecoder()


@dataclass(frozen=True)
class TopicInfo:
    topic: str
    type: str
    count: int
    rate_hz: float


def log_info(log: str | os.PathLike[str] | LogSummary, *, check_crc: bool = True) -> dict[str, Any]:
    summary = log if isinstance(log, LogSummary) else read_summary(log, check_crc=check_crc)
    stats = summary.statistics
    start, end = stats.message_start_time, stats.message_end_time
    duration = (end - start) / 1e9 if stats.message_count else 0.0
    ranges = channel_time_ranges(summary)
    topic_rows: list[TopicInfo] = []
    for channel_id, channel in sorted(summary.channels.items(), key=lambda c: c[1].topic):
        count = stats.channel_message_counts.get(channel_id, 0)
        schema = summary.schemas.get(channel.schema_id)
        # n messages are n - 1 periods apart, over the channel's own time span.
        first, last = ranges.get(channel_id, (0, 0))
        rate = (count - 1) / ((last - first) / 1e9) if count > 1 and last > first else 0.0
        topic_rows.append(TopicInfo(channel.topic, schema.name if schema else "", count, rate))
    return {
        "path": str(summary.path),
        "size_bytes": summary.size,
        "sequence_id": summary.metadata.get("silog", {}).get("sequence_id"),
        "message_count": stats.message_count,
        "start_ns": start,
        "end_ns": end,
        "duration_s": duration,
        "topics": [t.__dict__ for t in topic_rows],
        "metadata": summary.metadata,
        "attachment_count": summary.attachment_count,
        "empty": summary.empty,
        "indexed": summary.indexed,
        "recovery": summary.recovery.__dict__ if summary.recovery else None,
        "labels": label_counts(summary, check_crc=check_crc)
        if any(c.topic == topics.LABEL_CLIP for c in summary.channels.values())
        else None,
    }


def label_counts(
    log: str | os.PathLike[str] | LogSummary, *, check_crc: bool = True
) -> dict[str, dict[str, int]]:
    """Clips per intent, per meta-action and per intent source, from /label/clip."""
    decoder = _DECODER
    counts: dict[str, Counter[str]] = {
        "intent": Counter(),
        "lon_action": Counter(),
        "lat_action": Counter(),
        "intent_source": Counter(),
    }
    overridden = 0
    for schema, _, message in iter_raw_messages(log, [topics.LABEL_CLIP], check_crc=check_crc):
        label = decode_or_raise(decoder, log, topics.LABEL_CLIP, schema, message.data)
        counts["intent"][label.intent or "(none)"] += 1
        counts["lon_action"][label.lon_action or "(none)"] += 1
        counts["lat_action"][label.lat_action or "(none)"] += 1
        counts["intent_source"][label.intent_source or "(none)"] += 1
        overridden += int(label.validator_overrode)
    result = {name: dict(counter.most_common()) for name, counter in counts.items()}
    result["validator"] = {"overridden": overridden}
    return result
