"""The timing-fidelity report of a replay: per topic, how late each publish was against its
schedule, what was dropped, and how often a put blocked."""

from __future__ import annotations

from array import array
from dataclasses import dataclass, field

import numpy as np

BLOCKED_PUT_NS = 1_000_000  # a put that took longer than 1 ms waited for the network
ROW_FIELDS = 4  # a row: topic index, lag ns, put ns, bytes
COMPACT_ROWS = 8192  # rows kept in a list before they are packed


@dataclass
class TimingReport:
    wall_s: float = 0.0
    # Zenoh does not tell a best-effort publisher what it dropped: the receiver counts the gaps
    # in sequence numbers instead (silog record), and the report says null here.
    drops_known: bool = True
    topics: list[str] = field(default_factory=list)
    # The rows not yet packed, flat: the replay loop extends it by a row's four ints per
    # message, which costs half what appending a tuple does and packs into ``_packed`` (32
    # bytes a message) three times as fast, every COMPACT_ROWS, so long replays stay small.
    rows: list[int] = field(default_factory=list)
    _packed: array[int] = field(default_factory=lambda: array("q"))
    _index: dict[str, int] = field(default_factory=dict)
    _drops: dict[int, int] = field(default_factory=dict)

    def topic_index(self, topic: str) -> int:
        index = self._index.get(topic)
        if index is None:
            index = self._index[topic] = len(self.topics)
            self.topics.append(topic)
        return index

    def add(self, index: int, lag_ns: int, put_ns: int, size: int) -> None:
        """One message of topic ``index``. The replay loop does the same inline (extends
        ``rows``, compacts past ``COMPACT_ROWS``), which saves it a call per message."""
        self.rows.extend((index, lag_ns, put_ns, size))
        if len(self.rows) >= COMPACT_ROWS * ROW_FIELDS:
            self.compact()

    @property
    def messages(self) -> int:
        return (len(self.rows) + len(self._packed)) // ROW_FIELDS

    def compact(self) -> None:
        self._packed.fromlist(self.rows)
        self.rows.clear()

    def drop(self, index: int) -> None:
        self._drops[index] = self._drops.get(index, 0) + 1

    def record(self, topic: str, lag_ns: int, put_ns: int, size: int, dropped: bool) -> None:
        index = self.topic_index(topic)
        self.add(index, lag_ns, put_ns, size)
        if dropped:
            self.drop(index)

    def to_json(self) -> dict[str, object]:
        self.compact()
        table = np.frombuffer(self._packed, dtype=np.int64).reshape(-1, ROW_FIELDS)
        topic_of, lags, puts, sizes = table.T
        lags_ms = lags / 1e6
        rows = {}
        for topic in sorted(self.topics):
            index = self._index[topic]
            mine = topic_of == index
            rows[topic] = {
                "messages": int(mine.sum()),
                "bytes": int(sizes[mine].sum()),
                **_lag_stats(lags_ms[mine]),
                "drops": self._drops.get(index, 0),
                "blocked_puts": int((puts[mine] > BLOCKED_PUT_NS).sum()),
            }
        messages = len(table)
        total_bytes = int(sizes.sum())
        return {
            "messages": messages,
            "bytes": total_bytes,
            "wall_s": round(self.wall_s, 3),
            "msgs_per_s": round(messages / self.wall_s, 1) if self.wall_s else 0.0,
            "mb_per_s": round(total_bytes / 1e6 / self.wall_s, 2) if self.wall_s else 0.0,
            **_lag_stats(lags_ms),
            "drops": sum(self._drops.values()) if self.drops_known else None,
            "blocked_puts": int((puts > BLOCKED_PUT_NS).sum()),
            "topics": rows,
        }


def _lag_stats(lags_ms: np.ndarray) -> dict[str, float]:
    if not len(lags_ms):
        return {"lag_p50_ms": 0.0, "lag_p99_ms": 0.0, "lag_max_ms": 0.0}
    return {
        "lag_p50_ms": round(float(np.percentile(lags_ms, 50)), 3),
        "lag_p99_ms": round(float(np.percentile(lags_ms, 99)), 3),
        "lag_max_ms": round(float(lags_ms.max()), 3),
    }
