"""The timing-fidelity report of a replay: per topic, how late each publish was against its
schedule, what was dropped, and how often a put blocked."""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np

BLOCKED_PUT_NS = 1_000_000  # a put that took longer than 1 ms waited for the network


@dataclass
class TopicTiming:
    lags_ns: list[int] = field(default_factory=list)
    drops: int = 0
    blocked: int = 0
    bytes: int = 0


@dataclass
class TimingReport:
    topics: dict[str, TopicTiming] = field(default_factory=lambda: defaultdict(TopicTiming))
    wall_s: float = 0.0
    # Zenoh does not tell a best-effort publisher what it dropped: the receiver counts the gaps
    # in sequence numbers instead (silog record), and the report says null here.
    drops_known: bool = True

    def record(self, topic: str, lag_ns: int, put_ns: int, size: int, dropped: bool) -> None:
        timing = self.topics[topic]
        timing.lags_ns.append(lag_ns)
        timing.bytes += size
        timing.drops += int(dropped)
        timing.blocked += int(put_ns > BLOCKED_PUT_NS)

    def to_json(self) -> dict[str, object]:
        rows = {}
        every: list[int] = []
        for topic, timing in sorted(self.topics.items()):
            every.extend(timing.lags_ns)
            rows[topic] = {
                "messages": len(timing.lags_ns),
                "bytes": timing.bytes,
                **_lag_stats(timing.lags_ns),
                "drops": timing.drops,
                "blocked_puts": timing.blocked,
            }
        messages = sum(len(t.lags_ns) for t in self.topics.values())
        total_bytes = sum(t.bytes for t in self.topics.values())
        return {
            "messages": messages,
            "bytes": total_bytes,
            "wall_s": round(self.wall_s, 3),
            "msgs_per_s": round(messages / self.wall_s, 1) if self.wall_s else 0.0,
            "mb_per_s": round(total_bytes / 1e6 / self.wall_s, 2) if self.wall_s else 0.0,
            **_lag_stats(every),
            "drops": sum(t.drops for t in self.topics.values()) if self.drops_known else None,
            "blocked_puts": sum(t.blocked for t in self.topics.values()),
            "topics": rows,
        }


def _lag_stats(lags_ns: list[int]) -> dict[str, float]:
    if not lags_ns:
        return {"lag_p50_ms": 0.0, "lag_p99_ms": 0.0, "lag_max_ms": 0.0}
    lags = np.asarray(lags_ns, dtype=np.float64) / 1e6
    return {
        "lag_p50_ms": round(float(np.percentile(lags, 50)), 3),
        "lag_p99_ms": round(float(np.percentile(lags, 99)), 3),
        "lag_max_ms": round(float(lags.max()), 3),
    }
