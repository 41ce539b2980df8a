"""Publishing a replay on Zenoh.

Keys are ``<prefix>/<topic>`` (``silog/<name>/camera/front/image``); the payload is the stored
CDR bytes unchanged; the attachment is JSON ``{"t": log time ns, "seq": sequence, "schema":
name}``. Four queryables serve late joiners, recorders and controllers:

- ``<prefix>/@schemas``: every topic's key, schema name and encoding, message encoding and
  schema data: ``"text"`` when it is UTF-8 (ros2msg), else ``"data_base64"`` (a protobuf
  FileDescriptorSet, say). The reply is on this key whatever the query's, so that a receiver
  asking ``**/@schemas`` learns each replay's prefix;
- ``<prefix>/@latched``: the last message of each static topic (``/tf_static``, camera infos),
  one reply per topic with the same attachment, so a late subscriber still has them;
- ``<prefix>/@metadata``: ``{"logs": [{"log": file name, "metadata": {record name: {key:
  value}}}]}``, the metadata records of every log replayed (sequence id, converter, provenance),
  for a recorder to carry over;
- ``<prefix>/@control``: JSON commands ``{"cmd": "pause" | "resume" | "step" | "status" |
  "seek", "t": seconds} | {"cmd": "rate", "rate": r | "max"}``; replies with the status as JSON, or
  an error reply ``{"error": why}`` for anything it cannot apply.
"""

from __future__ import annotations

import base64
import contextlib
import json
import math
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

import zenoh
from mcap.records import Schema

from silog.logformat.messages import message_class, schema_text, serialize
from silog.logformat.ros_builders import stamp
from silog.replay.clock import ReplayClock, as_number, parse_rate, rate_label
from silog.replay.player import Send
from silog.replay.source import LogMessage

LATCHED_SUFFIXES = ("/tf_static", "/camera_info")
CLOCK_TOPIC = "/clock"
CLOCK_TYPE = "rosgraph_msgs/msg/Clock"


def clock_schema() -> Schema:
    """The schema /clock is declared with (it is not a log topic, so no log carries it)."""
    return Schema(id=0, name=CLOCK_TYPE, encoding="ros2msg", data=schema_text(CLOCK_TYPE).encode())


def clock_cdr(log_time_ns: int) -> bytes:
    return serialize(message_class(CLOCK_TYPE)(clock=stamp(log_time_ns)), CLOCK_TYPE)


def clock_due(last_clock: int | None, log_time: int, period_ns: int) -> bool:
    """Whether /clock is due at ``log_time``: a period of log time after the last one, or
    before it (a loop or a backward seek starts the log over)."""
    return last_clock is None or not 0 <= log_time - last_clock < period_ns


def with_clock(send: Send, period_ns: int | None, publish_clock: Callable[[int], None]) -> Send:
    """``send``, with ``publish_clock(log time)`` first (it publishes /clock when one is due)
    when the sink was asked for /clock (``period_ns`` set); ``send`` itself otherwise, so the
    others pay nothing per message."""
    if period_ns is None:
        return send

    def send_with_clock(item: LogMessage) -> bool:
        publish_clock(item.log_time)
        return send(item)

    return send_with_clock


def schema_entry(
    prefix: str, topic: str, schema: Schema | None, message_encoding: str
) -> dict[str, str]:
    """A topic's entry in ``@schemas``: the schema data as ``text`` when it is UTF-8, else as
    ``data_base64`` (binary schemas, e.g. a protobuf FileDescriptorSet)."""
    entry = {
        "key": topic_key(prefix, topic),
        "schema": schema.name if schema else "",
        "encoding": schema.encoding if schema else "",
        "message_encoding": message_encoding,
    }
    data = schema.data if schema else b""
    try:
        entry["text"] = data.decode()
    except UnicodeDecodeError:
        entry["data_base64"] = base64.b64encode(data).decode("ascii")
    return entry


def wait_matching(
    publishers: list[zenoh.Publisher], timeout_s: float, stop: Callable[[], bool] = lambda: False
) -> bool:
    """Block until every publisher has a matching subscriber: False at the timeout or when
    ``stop`` says so (a Ctrl-C during the wait)."""
    deadline = time.monotonic() + timeout_s
    while not stop():
        if all(p.matching_status.matching for p in publishers):
            return True
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.02)
    return False


def topic_key(prefix: str, topic: str) -> str:
    return f"{prefix}/{topic.strip('/')}"


def attachment(item: LogMessage) -> bytes:
    return attachment_template(item.schema) % (item.log_time, item.sequence)


def attachment_template(schema: Schema | None) -> bytes:
    """The attachment JSON ``{"t", "seq", "schema"}`` with the schema name filled in, for
    ``% (log time, sequence)``: json.dumps per message costs about as much as the put. Schema
    names are ROS type names, which need no JSON escaping."""
    name = schema.name.encode().replace(b"%", b"%%") if schema is not None else b""
    return b'{"t": %%d, "seq": %%d, "schema": "%s"}' % name


class ZenohSink:
    def __init__(
        self,
        session: zenoh.Session,
        prefix: str,
        clock: ReplayClock,
        *,
        best_effort: bool = False,
        start_ns: int = 0,
        clock_period_ns: int | None = None,
        sources: Sequence[tuple[str, dict[str, dict[str, str]]]] = (),
    ) -> None:
        """``sources``: each replayed log's file name and metadata records, for @metadata."""
        self.session = session
        self.prefix = prefix.strip("/")
        self.clock = clock
        self.best_effort = best_effort
        # Zenoh does not report drops to a publisher: best-effort receivers count the gaps.
        self.drops_known = not best_effort
        self.start_ns = start_ns
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._schemas: dict[str, dict[str, str]] = {}
        self._latched: dict[str, tuple[bytes, bytes]] = {}
        # /clock (rosgraph_msgs/Clock) every clock_period_ns of log time, for ROS-style nodes.
        self.clock_period_ns = clock_period_ns
        self._last_clock: int | None = None
        self._clock_sequence = 0
        self._lock = threading.Lock()
        self._metadata = json.dumps(
            {"logs": [{"log": name, "metadata": metadata} for name, metadata in sources]}
        ).encode()
        self._queryables = [
            session.declare_queryable(f"{self.prefix}/@schemas", self._on_schemas),
            session.declare_queryable(f"{self.prefix}/@latched", self._on_latched),
            session.declare_queryable(f"{self.prefix}/@control", self._on_control),
            session.declare_queryable(f"{self.prefix}/@metadata", self._on_metadata),
        ]

    def sender(self, item: LogMessage) -> Send:
        """The function that publishes messages of ``item``'s topic and schema."""
        topic = item.channel.topic
        publisher = self._publishers.get(topic)
        if publisher is None:
            publisher = self.declare(topic, item.schema, item.channel.message_encoding)
        put = publisher.put
        # Logs may disagree on a topic's schema: each message's attachment names its own.
        template = attachment_template(item.schema)

        def send(item: LogMessage) -> bool:
            put(item.data, attachment=template % (item.log_time, item.sequence))
            return True  # with BLOCK nothing is lost; best-effort drops are counted by receivers

        def send_latched(item: LogMessage) -> bool:
            meta = template % (item.log_time, item.sequence)
            with self._lock:
                self._latched[topic] = (item.data, meta)
            put(item.data, attachment=meta)
            return True

        chosen = send_latched if topic.endswith(LATCHED_SUFFIXES) else send
        return with_clock(chosen, self.clock_period_ns, self._publish_clock)

    def _publish_clock(self, log_time: int) -> None:
        if not clock_due(self._last_clock, log_time, self.clock_period_ns):
            return
        self._last_clock = log_time
        publisher = self._publishers.get(CLOCK_TOPIC)
        if publisher is None:
            publisher = self.declare(CLOCK_TOPIC, clock_schema(), "cdr")
        data = clock_cdr(log_time)
        meta = json.dumps({"t": log_time, "seq": self._clock_sequence, "schema": CLOCK_TYPE})
        self._clock_sequence += 1
        publisher.put(data, attachment=meta.encode())

    def declare(self, topic: str, schema: Schema | None, message_encoding: str) -> zenoh.Publisher:
        existing = self._publishers.get(topic)
        if existing is not None:
            return existing
        control = (
            zenoh.CongestionControl.DROP if self.best_effort else zenoh.CongestionControl.BLOCK
        )
        reliability = (
            zenoh.Reliability.BEST_EFFORT if self.best_effort else zenoh.Reliability.RELIABLE
        )
        publisher = self.session.declare_publisher(
            topic_key(self.prefix, topic), congestion_control=control, reliability=reliability
        )
        with self._lock:
            self._publishers[topic] = publisher
            self._schemas[topic] = schema_entry(self.prefix, topic, schema, message_encoding)
        return publisher

    def wait_for_subscribers(
        self, timeout_s: float, stop: Callable[[], bool] = lambda: False
    ) -> bool:
        """Block until every declared publisher has a matching subscriber (or the timeout)."""
        return wait_matching(list(self._publishers.values()), timeout_s, stop)

    def _on_schemas(self, query: zenoh.Query) -> None:
        with self._lock:
            payload = json.dumps(self._schemas)
        query.reply(f"{self.prefix}/@schemas", payload.encode())

    def _on_metadata(self, query: zenoh.Query) -> None:
        query.reply(f"{self.prefix}/@metadata", self._metadata)

    def _on_latched(self, query: zenoh.Query) -> None:
        with self._lock:
            latched = dict(self._latched)
        for topic, (data, meta) in latched.items():
            query.reply(topic_key(self.prefix, topic), data, attachment=meta)

    def _on_control(self, query: zenoh.Query) -> None:
        # Whatever a request holds (a nesting too deep to parse, a time that overflows), it
        # gets an answer and the replay goes on: nothing may escape into Zenoh's thread.
        try:
            command = _parse_command(query)
            self._apply(command)
            reply = json.dumps(self.status()).encode()
        except Exception as exc:  # every failure is the requester's to read
            message = str(exc) if isinstance(exc, ValueError) else f"bad request: {exc!r}"
            with contextlib.suppress(Exception):
                query.reply_err(json.dumps({"error": message[:500]}).encode())
            return
        with contextlib.suppress(Exception):  # the requester may be gone
            query.reply(query.key_expr, reply)

    def _apply(self, command: dict[str, Any]) -> None:
        name = command.get("cmd")
        if name == "pause":
            self.clock.pause()
        elif name == "resume":
            self.clock.resume()
        elif name == "step":
            self.clock.step()
        elif name == "rate":
            self.clock.set_rate(parse_rate(command.get("rate")))
        elif name == "seek":
            offset_ns = _number(command, "t") * 1e9
            if not math.isfinite(offset_ns):
                raise ValueError(f"seek time {command['t']!r} s is out of range")
            self.clock.seek(self.start_ns + round(offset_ns))
        elif name != "status":
            raise ValueError(
                f"unknown command {name!r}: use pause, resume, step, rate, seek or status"
            )

    def status(self) -> dict[str, Any]:
        status = self.clock.status()
        return {
            "paused": status.paused,
            "rate": rate_label(status.rate),
            "t": None
            if status.log_time_ns is None
            else round((status.log_time_ns - self.start_ns) / 1e9, 6),
        }

    def close(self) -> None:
        for queryable in self._queryables:
            queryable.undeclare()
        for publisher in self._publishers.values():
            publisher.undeclare()


def _parse_command(query: zenoh.Query) -> dict[str, Any]:
    if query.payload is not None:
        text = query.payload.to_bytes().decode("utf-8", errors="replace")
        try:
            command = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ValueError(f"control payload is not JSON: {exc.msg}") from None
        except RecursionError:
            raise ValueError("control payload is nested too deeply") from None
        if not isinstance(command, dict):
            raise ValueError('control payload must be a JSON object like {"cmd": "pause"}')
        return command
    parameters = dict(query.parameters)
    if "cmd" not in parameters:
        raise ValueError('no command: send {"cmd": ...} or ?cmd=...')
    return parameters


def _number(command: dict[str, Any], key: str) -> float:
    """``command[key]`` as a finite float (a number or a numeric string, not a bool)."""
    number = as_number(command.get(key))
    if not math.isfinite(number):
        raise ValueError(f"command {command.get('cmd')!r} needs a finite number {key!r}")
    return number
