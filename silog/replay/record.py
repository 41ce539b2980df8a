"""``silog record`` and ``silog echo``: the receiving end of a replay.

Both subscribe to KEY_EXPR and find the replays publishing under it by asking ``**/@schemas``
(each replay answers on ``<its prefix>/@schemas``). Topics are named after the key prefix of
the one replay found (``silog/<name>/camera/front/image`` -> ``/camera/front/image``, whatever
KEY_EXPR's wildcards), of several the prefix they share, or ``--prefix``. Each replay's
``@schemas`` gives the topics' schemas and its ``@latched`` the static topics published before
they joined. ``record`` writes what arrives into an MCAP file with the sender's schemas (name,
encoding, data) and message encodings, and each message's bytes, log time and sequence number: a
reliable replay -> record reproduces the log's messages, except their publish times (not sent;
the copy's are the log times). The metadata records of the log replayed (``@metadata``: sequence
id, converter, provenance) are carried into the recording when the replay plays one log.

A loop or a seek plays messages again: a topic's sequence number going back is a restart and
they are recorded again; a jump forward is counted as missing (a best-effort replay's drops,
but a forward seek looks the same). Only an ``@latched`` reply is checked against the live
stream, so the static message that is both is recorded once.
"""

from __future__ import annotations

import base64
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

from silog.logformat.log_writer import LogWriter
from silog.replay.joining import joining_token

LATCHED_GRACE_S = 0.5


@dataclass(frozen=True)
class Received:
    key: str
    topic: str
    log_time: int
    sequence: int
    schema: str
    data: bytes


# prefix -> that replay's @schemas entries (topic -> entry)
Replays = dict[str, dict[str, dict[str, str]]]


def prefix_of(key_expr: str) -> str:
    """``silog/demo/**`` or ``silog/demo/ego/state`` -> ``silog/demo``: the replay's prefix
    under the default ``silog/<name>`` layout, for when no replay says its own."""
    chunks = []
    for chunk in key_expr.split("/")[:2]:
        if any(c in chunk for c in "*$?#"):
            break
        chunks.append(chunk)
    return "/".join(chunks)


def schema_bytes(entry: dict[str, str]) -> bytes:
    """An ``@schemas`` entry's schema data: its ``text``, or its ``data_base64`` when the
    schema is binary (a protobuf FileDescriptorSet, say)."""
    if "data_base64" in entry:
        return base64.b64decode(entry["data_base64"])
    return entry.get("text", "").encode()


def find_replays(session: zenoh.Session, key_expr: str, timeout_s: float = 2.0) -> Replays:
    """The replays in reach that publish under ``key_expr``: each one's prefix and schemas."""
    wanted = zenoh.KeyExpr(key_expr)
    found: Replays = {}
    for reply in session.get("**/@schemas", timeout=timeout_s):
        if reply.ok is None:
            continue
        prefix = str(reply.ok.key_expr).removesuffix("/@schemas")
        # Only a prefix names a replay: not a reply on the query's own wildcard key.
        if "*" in prefix or not wanted.intersects(zenoh.KeyExpr(f"{prefix}/**")):
            continue
        try:
            found[prefix] = json.loads(reply.ok.payload.to_bytes())
        except ValueError:
            continue  # not a silog replay's answer
    return found


def wait_for_replays(session: zenoh.Session, key_expr: str, timeout_s: float) -> Replays:
    """``find_replays``, asking until one answers: a session that has just connected may not
    reach the replay's queryables yet. Empty when no replay answered in time."""
    deadline = time.monotonic() + timeout_s
    while True:
        replays = find_replays(session, key_expr, timeout_s=0.5)
        if replays or time.monotonic() >= deadline:
            return replays
        time.sleep(0.1)


def naming_prefix(key_expr: str, given: str | None, replays: Replays) -> str:
    """The prefix topics are named under: ``given``, else the one replay's, else the chunks
    the replays' prefixes share, else ``prefix_of(key_expr)``."""
    if given:
        return given.strip("/")
    chunks = [prefix.split("/") for prefix in replays]
    shared = []
    for column in zip(*chunks, strict=False):
        if len(set(column)) > 1:
            break
        shared.append(column[0])
    return "/".join(shared) or prefix_of(key_expr)


def topics_under(prefix: str, replays: Replays) -> dict[str, dict[str, str]]:
    """The replays' @schemas entries by topic, named under ``prefix``; the first replay's entry
    of a topic two replays share."""
    found: dict[str, dict[str, str]] = {}
    for schemas in replays.values():
        for entry in schemas.values():
            key = entry.get("key", "")
            if key.startswith(prefix + "/"):
                found.setdefault("/" + key[len(prefix) + 1 :], entry)
    return found


class StreamState:
    """What a receiver has taken in, per topic: which messages to keep and how many went
    missing. Its state is a pair of numbers per topic (and per pending @latched reply), however
    long it runs or loops."""

    def __init__(self) -> None:
        self._last: dict[str, tuple[int, int]] = {}  # topic -> (sequence, log time) last kept
        # @latched replies kept before any live message of their topic: the live copy of the
        # same message, if it comes, is dropped once.
        self._latched: dict[str, tuple[int, int]] = {}
        self.missing = 0  # sequence numbers skipped: what a best-effort replay dropped
        self.restarts = 0  # sequence numbers going back: a loop or a seek

    def accept(self, topic: str, sequence: int, log_time: int, *, latched: bool = False) -> bool:
        """Whether to keep this message (False: an @latched reply's copy already kept)."""
        identity = (sequence, log_time)
        if latched:
            if topic in self._last:
                return False  # the live stream has given this topic already: it or newer
            self._last[topic] = self._latched[topic] = identity
            return True
        if self._latched and self._latched.pop(topic, None) == identity:
            return False
        last = self._last.get(topic)
        if last is not None:
            if sequence > last[0] + 1:
                self.missing += sequence - last[0] - 1
            elif sequence <= last[0]:
                self.restarts += 1
                # A new pass: what it sends again is no copy of a reply from the last one.
                self.forget_latched()
        self._last[topic] = identity
        return True

    def forget_latched(self) -> None:
        """Stop waiting for live copies of the @latched replies kept so far."""
        self._latched.clear()

    @property
    def size(self) -> int:
        """Entries held: at most two per topic."""
        return len(self._last) + len(self._latched)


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
        self._queue: queue.Queue[Received] = queue.Queue()
        self.state = StreamState()
        self._lock = threading.Lock()
        # Subscribed before the replays are asked, so nothing sent meanwhile is lost: what
        # arrives before the prefix is known waits here (key, attachment, payload).
        self._prefix: str | None = None
        self._early: list[tuple[str, bytes | None, bytes]] = []
        joining = joining_token(session)
        self._subscriber = session.declare_subscriber(key_expr, self._on_sample)
        self._replays = wait_for_replays(session, key_expr, join_timeout_s)
        with self._lock:
            self._prefix = naming_prefix(key_expr, prefix, self._replays)
            for early in self._early:
                self._take(*early, latched=False)
            self._early.clear()
        self.schemas = topics_under(self.prefix, self._replays)
        # Static topics sent before we joined; a reply that is also live is kept once.
        wanted = zenoh.KeyExpr(key_expr)
        for replay in self.replay_prefixes:
            # Replies come on the topics' own keys, so the query must accept keys besides its own.
            for reply in session.get(
                f"{replay}/@latched", timeout=2.0, accept_replies=zenoh.ReplyKeyExpr.ANY
            ):
                if reply.ok is not None and wanted.intersects(reply.ok.key_expr):
                    self._on_sample(reply.ok, latched=True)
        # A reply's live copy, if it was sent after we subscribed, is at most moments behind
        # it; later the same message again is a loop's or a seek's, to be kept.
        self._forget = threading.Timer(LATCHED_GRACE_S, self._forget_latched)
        self._forget.daemon = True
        self._forget.start()
        self.sources = self.source_logs()  # asked now: the replay may be gone by the end
        joining.undeclare()

    @property
    def prefix(self) -> str:
        """The key prefix topics are named under."""
        assert self._prefix is not None, "known once the receiver is made"
        return self._prefix

    @property
    def replay_prefixes(self) -> list[str]:
        """The replays found, or the naming prefix when none answered (a replay that comes
        later is asked there)."""
        return list(self._replays) or [self.prefix]

    def refresh_schemas(self) -> dict[str, dict[str, str]]:
        """Every topic's @schemas entry, asked again: a topic declared since we joined."""
        self._replays.update(find_replays(self.session, self.key_expr))
        return topics_under(self.prefix, self._replays)

    def source_logs(self) -> list[dict[str, Any]]:
        """What the replays' @metadata say of the logs they play: file name and metadata."""
        logs: list[dict[str, Any]] = []
        for replay in self.replay_prefixes:
            for reply in self.session.get(f"{replay}/@metadata", timeout=2.0):
                if reply.ok is not None:
                    logs.extend(_logs_of(reply.ok.payload.to_bytes()))
        return logs

    def _forget_latched(self) -> None:
        with self._lock:
            self.state.forget_latched()

    @property
    def missing(self) -> int:
        """Sequence numbers skipped: what a best-effort replay dropped (or a forward seek)."""
        return self.state.missing

    def _on_sample(self, sample: zenoh.Sample, latched: bool = False) -> None:
        attachment = sample.attachment.to_bytes() if sample.attachment is not None else None
        key, payload = str(sample.key_expr), sample.payload.to_bytes()
        with self._lock:  # a reply and its live copy stay in order
            if self._prefix is None:  # @latched replies come only once it is known
                self._early.append((key, attachment, payload))
            else:
                self._take(key, attachment, payload, latched=latched)

    def _take(self, key: str, attachment: bytes | None, payload: bytes, *, latched: bool) -> None:
        """Queue a message, unless it is a copy already taken (under the lock)."""
        prefix = self.prefix
        if attachment is None or not key.startswith(prefix + "/"):
            return
        try:
            meta = json.loads(attachment)
            item = Received(
                key,
                "/" + key[len(prefix) + 1 :],
                int(meta["t"]),
                int(meta["seq"]),
                str(meta["schema"]),
                payload,
            )
        except (ValueError, KeyError, TypeError):
            return  # not a silog replay message
        if self.state.accept(item.topic, item.sequence, item.log_time, latched=latched):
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
        self._forget.cancel()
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
    sources = receiver.sources
    names: dict[str, str] = {}  # topic -> schema name of its registered channel
    count = 0
    try:
        with LogWriter(out) as log:
            for item in receiver.messages(idle_s=idle_s, stop=stop):
                name = names.get(item.topic)
                if name is None:
                    entry = _schema_of(item, schemas, receiver)
                    name = names[item.topic] = entry["schema"]
                    log.channel(
                        item.topic,
                        name,
                        schema_bytes(entry),
                        schema_encoding=entry.get("encoding", "ros2msg"),
                        message_encoding=entry.get("message_encoding", "cdr"),
                    )
                log.write_raw(item.topic, name, item.log_time, item.data, sequence=item.sequence)
                count += 1
                if on_message is not None:
                    on_message(item)
                if max_messages is not None and count >= max_messages:
                    break
            if len(sources) == 1:  # one log's recording: its sequence id and provenance
                for name, data in _records(sources[0].get("metadata")).items():
                    log.add_metadata(name, data)
            log.add_metadata(
                "record",
                {
                    "key_expr": key_expr,
                    "prefix": receiver.prefix,
                    "source_logs": ",".join(str(source.get("log", "")) for source in sources),
                    "messages": str(count),
                    "missing_by_sequence": str(receiver.missing),
                    "restarts_by_sequence": str(receiver.state.restarts),
                },
            )
    finally:
        receiver.close()
    return count, receiver.missing


def _logs_of(payload: bytes) -> list[dict[str, Any]]:
    """The ``logs`` of an @metadata reply; none from one that is not a silog replay's."""
    try:
        answer = json.loads(payload)
    except ValueError:
        return []
    logs = answer.get("logs") if isinstance(answer, dict) else None
    return [entry for entry in logs if isinstance(entry, dict)] if isinstance(logs, list) else []


def _records(metadata: Any) -> dict[str, dict[str, str]]:
    """@metadata's records as MCAP metadata (string keys and values); nothing from a reply
    that is not a mapping of mappings."""
    if not isinstance(metadata, dict):
        return {}
    return {
        str(name): {str(k): str(v) for k, v in data.items()}
        for name, data in metadata.items()
        if isinstance(data, dict)
    }


def _schema_of(
    item: Received, schemas: dict[str, dict[str, str]], receiver: Receiver
) -> dict[str, str]:
    """The ``@schemas`` entry of ``item``'s topic, asked again for a topic declared since we
    joined; for a topic the replay does not list, the attachment's schema name without data
    (cached: asked once per topic, not per message)."""
    entry = schemas.get(item.topic)
    if entry is None:
        schemas.update(receiver.refresh_schemas())
        entry = schemas.setdefault(
            item.topic,
            {
                "schema": item.schema,
                "encoding": "ros2msg" if item.schema else "",
                "message_encoding": "cdr",
                "text": "",
            },
        )
    return entry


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
