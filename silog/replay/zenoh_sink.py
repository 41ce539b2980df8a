"""Publishing a replay on Zenoh.

Keys are ``<prefix>/<topic>`` (``silog/<name>/camera/front/image``); the payload is the stored
CDR bytes unchanged; the attachment is JSON ``{"t": log time ns, "seq": sequence, "schema":
name}``. Three queryables serve late joiners and controllers:

- ``<prefix>/@schemas``: every topic's schema name, encoding and text, and its key;
- ``<prefix>/@latched``: the last message of each static topic (``/tf_static``, camera infos),
  one reply per topic with the same attachment, so a late subscriber still has them;
- ``<prefix>/@control``: JSON commands ``{"cmd": "pause" | "resume" | "step" | "status" |
  "seek", "t": seconds} | {"cmd": "rate", "rate": r}``; replies with the status as JSON.
"""

from __future__ import annotations

import json
import threading
import time
from typing import Any

import zenoh
from mcap.records import Schema

from silog.messages import message_class, schema_text, serialize
from silog.replay.clock import ReplayClock
from silog.replay.source import LogMessage
from silog.ros_builders import stamp

LATCHED_SUFFIXES = ("/tf_static", "/camera_info")
CLOCK_TOPIC = "/clock"
CLOCK_TYPE = "rosgraph_msgs/msg/Clock"


def clock_schema() -> Schema:
    """The schema /clock is declared with (it is not a log topic, so no log carries it)."""
    return Schema(id=0, name=CLOCK_TYPE, encoding="ros2msg", data=schema_text(CLOCK_TYPE).encode())


def clock_cdr(log_time_ns: int) -> bytes:
    return serialize(message_class(CLOCK_TYPE)(clock=stamp(log_time_ns)), CLOCK_TYPE)


def topic_key(prefix: str, topic: str) -> str:
    return f"{prefix}/{topic.strip('/')}"


def attachment(item: LogMessage) -> bytes:
    return attachment_template(item.schema) % (item.log_time, item.message.sequence)


def attachment_template(schema: Schema | None) -> bytes:
    """The attachment JSON ``{"t", "seq", "schema"}`` with the schema name filled in, for
    ``% (log time, sequence)``: json.dumps per message costs about as much as the put. Schema
    names are ROS type names, which need no JSON escaping."""
    name = schema.name.encode().replace(b"%", b"%%") if schema is not None else b""
    return b'{"t": %%d, "seq": %%d, "schema": "%s"}' % name


class _Route:
    """What publishing on one topic needs, looked up once instead of per message."""

    __slots__ = ("latched", "put", "schema", "template")

    def __init__(self, publisher: zenoh.Publisher, topic: str, schema: Schema | None) -> None:
        self.put = publisher.put
        self.schema = schema
        self.template = attachment_template(schema)
        self.latched = topic.endswith(LATCHED_SUFFIXES)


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
    ) -> None:
        self.session = session
        self.prefix = prefix.strip("/")
        self.clock = clock
        self.best_effort = best_effort
        # Zenoh does not report drops to a publisher: best-effort receivers count the gaps.
        self.drops_known = not best_effort
        self.start_ns = start_ns
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._routes: dict[str, _Route] = {}
        self._schemas: dict[str, dict[str, str]] = {}
        self._latched: dict[str, tuple[bytes, bytes]] = {}
        # /clock (rosgraph_msgs/Clock) every clock_period_ns of log time, for ROS-style nodes.
        self.clock_period_ns = clock_period_ns
        self._last_clock: int | None = None
        self._clock_sequence = 0
        self._lock = threading.Lock()
        self._queryables = [
            session.declare_queryable(f"{self.prefix}/@schemas", self._on_schemas),
            session.declare_queryable(f"{self.prefix}/@latched", self._on_latched),
            session.declare_queryable(f"{self.prefix}/@control", self._on_control),
        ]

    def publish(self, item: LogMessage) -> bool:
        topic = item.channel.topic
        route = self._routes.get(topic)
        if route is None or route.schema is not item.schema:
            route = self._route(topic, item)
        message = item.message
        if self.clock_period_ns is not None:
            self._publish_clock(message.log_time)
        data = message.data
        meta = route.template % (message.log_time, message.sequence)
        if route.latched:
            with self._lock:
                self._latched[topic] = (data, meta)
        route.put(data, attachment=meta)
        return True  # with BLOCK nothing is lost; best-effort drops are counted by receivers

    def _route(self, topic: str, item: LogMessage) -> _Route:
        # Each read of a log has its own schema objects (a seek or loop reads it again), and
        # logs may disagree on a topic's schema: the attachment follows the message's own.
        publisher = self._publishers.get(topic)
        if publisher is None:
            publisher = self.declare(topic, item.schema, item.channel.message_encoding)
        route = self._routes[topic] = _Route(publisher, topic, item.schema)
        return route

    def _publish_clock(self, log_time: int) -> None:
        if self._last_clock is not None and log_time - self._last_clock < self.clock_period_ns:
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
            self._schemas[topic] = {
                "key": topic_key(self.prefix, topic),
                "schema": schema.name if schema else "",
                "encoding": schema.encoding if schema else "",
                "text": schema.data.decode() if schema else "",
                "message_encoding": message_encoding,
            }
        return publisher

    def wait_for_subscribers(self, timeout_s: float) -> bool:
        """Block until every declared publisher has a matching subscriber (or the timeout)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if all(p.matching_status.matching for p in self._publishers.values()):
                return True
            time.sleep(0.02)
        return False

    def _on_schemas(self, query: zenoh.Query) -> None:
        with self._lock:
            payload = json.dumps(self._schemas)
        query.reply(query.key_expr, payload.encode())

    def _on_latched(self, query: zenoh.Query) -> None:
        with self._lock:
            latched = dict(self._latched)
        for topic, (data, meta) in latched.items():
            query.reply(topic_key(self.prefix, topic), data, attachment=meta)

    def _on_control(self, query: zenoh.Query) -> None:
        try:
            command = _parse_command(query)
            self._apply(command)
        except ValueError as exc:
            query.reply_err(json.dumps({"error": str(exc)}).encode())
            return
        query.reply(query.key_expr, json.dumps(self.status()).encode())

    def _apply(self, command: dict[str, Any]) -> None:
        name = command.get("cmd")
        if name == "pause":
            self.clock.pause()
        elif name == "resume":
            self.clock.resume()
        elif name == "step":
            self.clock.step()
        elif name == "rate":
            self.clock.set_rate(_number(command, "rate"))
        elif name == "seek":
            self.clock.seek(self.start_ns + round(_number(command, "t") * 1e9))
        elif name != "status":
            raise ValueError(
                f"unknown command {name!r}: use pause, resume, step, rate, seek or status"
            )

    def status(self) -> dict[str, Any]:
        status = self.clock.status()
        return {
            "paused": status.paused,
            "rate": status.rate,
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
        if not isinstance(command, dict):
            raise ValueError('control payload must be a JSON object like {"cmd": "pause"}')
        return command
    parameters = dict(query.parameters)
    if "cmd" not in parameters:
        raise ValueError('no command: send {"cmd": ...} or ?cmd=...')
    return parameters


def _number(command: dict[str, Any], key: str) -> float:
    try:
        return float(command[key])
    except (KeyError, TypeError, ValueError):
        raise ValueError(f"command {command.get('cmd')!r} needs a number {key!r}") from None
