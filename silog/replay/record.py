"""``silog record`` and ``silog echo``: the receiving end of a replay.

Both subscribe to ``<prefix>/**``, learn each topic's schema from ``<prefix>/@schemas`` and ask
``<prefix>/@latched`` for the static topics published before they joined. ``record`` writes what
arrives into an MCAP file with the sender's schemas, bytes, log times and sequence numbers, so
replay -> record reproduces the log's messages exactly.
"""

from __future__ import annotations

import json
import queue
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from silog.log_writer import LogWriter


@dataclass(frozen=True)
class Received:
    key: str
    topic: str
    log_time: int
    sequence: int
    schema: str
    data: bytes


def prefix_of(key_expr: str) -> str:
    """``silog/demo/**`` or ``silog/demo/ego/state`` -> ``silog/demo``: the replay's prefix
    (its @schemas and @latched live there) under the default ``silog/<name>`` layout."""
    chunks = []
    for chunk in key_expr.split("/")[:2]:
        if any(c in chunk for c in "*$?#"):
            break
        chunks.append(chunk)
    return "/".join(chunks)


def fetch_schemas(
    session: zenoh.Session, prefix: str, timeout_s: float = 2.0
) -> dict[str, dict[str, str]]:
    schemas: dict[str, dict[str, str]] = {}
    for reply in session.get(f"{prefix}/@schemas", timeout=timeout_s):
        if reply.ok is not None:
            schemas.update(json.loads(reply.ok.payload.to_bytes()))
    return schemas


def wait_for_schemas(
    session: zenoh.Session, prefix: str, timeout_s: float
) -> dict[str, dict[str, str]]:
    """The replay's schemas, asking until it answers: a session that has just connected
    may not reach the replay's queryables yet. Empty when no replay answered in time."""
    deadline = time.monotonic() + timeout_s
    while True:
        schemas = fetch_schemas(session, prefix, timeout_s=0.5)
        if schemas or time.monotonic() >= deadline:
            return schemas
        time.sleep(0.1)


class Receiver:
    """Subscribes and hands received messages to the caller's thread through a queue."""

    def __init__(
        self,
        session: zenoh.Session,
        key_expr: str,
        join_timeout_s: float = 5.0,
        prefix: str | None = None,
    ) -> None:
        self.session = session
        self.key_expr = key_expr
        self.prefix = (prefix or prefix_of(key_expr)).strip("/")
        self._queue: queue.Queue[Received] = queue.Queue()
        self._seen: set[tuple[str, int, int]] = set()
        self._last_sequence: dict[str, int] = {}
        self.missing = 0  # sequence numbers skipped: what a best-effort replay dropped
        self._lock = threading.Lock()
        self._subscriber = session.declare_subscriber(key_expr, self._on_sample)
        self.schemas = wait_for_schemas(session, self.prefix, join_timeout_s)
        # Static topics sent before we joined; duplicates of live ones are dropped below.
        wanted = zenoh.KeyExpr(key_expr)
        # Replies come on the topics' own keys, so the query must accept keys besides its own.
        for reply in session.get(
            f"{self.prefix}/@latched", timeout=2.0, accept_replies=zenoh.ReplyKeyExpr.ANY
        ):
            if reply.ok is not None and wanted.intersects(reply.ok.key_expr):
                self._on_sample(reply.ok)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        if sample.attachment is None or not key.startswith(self.prefix + "/"):
            return
        try:
            meta = json.loads(sample.attachment.to_bytes())
            item = Received(
                key,
                "/" + key[len(self.prefix) + 1 :],
                int(meta["t"]),
                int(meta["seq"]),
                str(meta["schema"]),
                sample.payload.to_bytes(),
            )
        except (ValueError, KeyError, TypeError):
            return  # not a silog replay message
        with self._lock:
            identity = (item.topic, item.sequence, item.log_time)
            if identity in self._seen:
                return
            self._seen.add(identity)
            last = self._last_sequence.get(item.topic)
            if last is not None and item.sequence > last + 1:
                self.missing += item.sequence - last - 1
            self._last_sequence[item.topic] = max(item.sequence, last if last is not None else -1)
        self._queue.put(item)

    def messages(self, *, idle_s: float | None, stop: Callable[[], bool]) -> Iterator[Received]:
        """Received messages until ``stop()``, or ``idle_s`` without one after the first."""
        last = time.monotonic()
        started = False
        while not stop():
            try:
                item = self._queue.get(timeout=0.05)
            except queue.Empty:
                if started and idle_s is not None and time.monotonic() - last > idle_s:
                    return
                continue
            started, last = True, time.monotonic()
            yield item

    def close(self) -> None:
        self._subscriber.undeclare()


def record(
    session: zenoh.Session,
    key_expr: str,
    out: Path,
    *,
    idle_s: float | None = None,
    max_messages: int | None = None,
    stop: Callable[[], bool] = lambda: False,
    on_message: Callable[[Received], None] | None = None,
    prefix: str | None = None,
) -> tuple[int, int]:
    """Record until stopped; the file appears complete under ``out``. Returns the count of
    messages and of those missing (gaps in a topic's sequence numbers)."""
    receiver = Receiver(session, key_expr, prefix=prefix)
    schemas = dict(receiver.schemas)
    count = 0
    try:
        with LogWriter(out) as log:
            for item in receiver.messages(idle_s=idle_s, stop=stop):
                schema = schemas.get(item.topic)
                if schema is None:
                    schemas.update(fetch_schemas(session, receiver.prefix))
                    schema = schemas.get(item.topic, {"schema": item.schema, "text": ""})
                log.channel(item.topic, schema["schema"], schema["text"].encode())
                log.write_raw(
                    item.topic, schema["schema"], item.log_time, item.data, sequence=item.sequence
                )
                count += 1
                if on_message is not None:
                    on_message(item)
                if max_messages is not None and count >= max_messages:
                    break
            log.add_metadata(
                "record",
                {
                    "key_expr": key_expr,
                    "messages": str(count),
                    "missing_by_sequence": str(receiver.missing),
                },
            )
    finally:
        receiver.close()
    return count, receiver.missing


def describe(item: Received, decoded: Any | None) -> dict[str, Any]:
    """A JSON-able view of a message for ``silog echo``."""
    view: dict[str, Any] = {
        "topic": item.topic,
        "t": item.log_time / 1e9,
        "seq": item.sequence,
        "schema": item.schema,
        "bytes": len(item.data),
    }
    if decoded is not None:
        view["message"] = _plain(decoded)
    return view


def _plain(value: Any) -> Any:
    if hasattr(value, "__dataclass_fields__"):
        return {
            k: _plain(getattr(value, k))
            for k in value.__dataclass_fields__
            if not k.isupper() and k != "__msgtype__"
        }
    if isinstance(value, np.ndarray):
        return value.tolist() if value.size <= 32 else f"<{value.dtype} array of {value.size}>"
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value
