"""Publishing a replay to Foxglove (or Lichtblick) over the Foxglove WebSocket protocol.

A server of the official foxglove-sdk on 127.0.0.1 advertises every channel with the log's
schema as stored (``ros2msg`` text for silog's logs) and message encoding (``cdr``); each
message is the stored bytes unchanged, stamped with its log time. Static topics (``/tf_static``,
camera infos: the Zenoh sink's latched topics) are sent again to each client that subscribes to
them later, and to that client alone, so a viewer that joins mid-replay still has them.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence

import foxglove
from foxglove.websocket import ChannelView, Client
from mcap.records import Schema

from silog.replay.player import Send
from silog.replay.source import LogMessage
from silog.replay.zenoh_sink import (
    CLOCK_TOPIC,
    LATCHED_SUFFIXES,
    clock_cdr,
    clock_due,
    clock_schema,
    with_clock,
)

DEFAULT_PORT = 8765
HOST = "127.0.0.1"  # loopback only: a replay is nobody else's to watch
# The server drops a client's queued messages when it stops, and cannot say what it still holds:
# at the end, a client still subscribed gets this long to take them (one that leaves, less).
DRAIN_S = 2.0
# Messages queued per client before the server drops the oldest (its default is 1024): a
# frame's cameras at a high --rate come in bursts.
BACKLOG = 4096


class FoxgloveSink:
    # The server drops a slow client's oldest messages without telling the sender.
    drops_known = False

    def __init__(
        self,
        channels: Sequence[tuple[str, Schema | None, str]],
        port: int = DEFAULT_PORT,
        *,
        clock_period_ns: int | None = None,
    ) -> None:
        """Start the server on ``port`` (0: any free one, read back as ``self.port``) with
        ``channels`` (topic, schema, message encoding) advertised from the start."""
        self._context = foxglove.Context()  # not the SDK's global one: only this replay's channels
        self._channels: dict[str, foxglove.Channel] = {}
        # channel id -> (channel, data, log time) of the last message on a latched topic
        self._latched: dict[int, tuple[foxglove.Channel, bytes, int]] = {}
        self._subscribed: dict[int, set[int]] = {}  # channel id -> client ids
        self._lock = threading.Lock()
        self.clock_period_ns = clock_period_ns
        self._last_clock: int | None = None
        # Every channel before the server starts: one added while a client is connecting can
        # be advertised to it and still be refused as unknown when it subscribes (SDK 0.30.3,
        # in one run of three here).
        for topic, schema, encoding in channels:
            self.declare(topic, schema, encoding)
        if clock_period_ns is not None:
            self.declare(CLOCK_TOPIC, clock_schema(), "cdr")
        self._server = foxglove.start_server(
            name="silog replay",
            host=HOST,
            port=port,
            context=self._context,
            server_listener=self,
            message_backlog_size=BACKLOG,
        )
        self.port = self._server.port

    def declare(self, topic: str, schema: Schema | None, message_encoding: str) -> foxglove.Channel:
        existing = self._channels.get(topic)
        if existing is not None:
            return existing
        channel = foxglove.Channel(
            topic,
            schema=None
            if schema is None
            else foxglove.Schema(name=schema.name, encoding=schema.encoding, data=schema.data),
            message_encoding=message_encoding,
            context=self._context,
        )
        with self._lock:
            self._channels[topic] = channel
        return channel

    def sender(self, item: LogMessage) -> Send:
        """The function that sends messages of ``item``'s topic (its first schema is the one
        advertised)."""
        topic = item.channel.topic
        channel = self.declare(topic, item.schema, item.channel.message_encoding)
        log = channel.base.log  # the bytes path itself: Channel.log checks types per message

        def send(item: LogMessage) -> bool:
            log(item.data, item.log_time)
            return True

        def send_latched(item: LogMessage) -> bool:
            # Stored before the send: a client subscribing meanwhile may get it twice, never not.
            with self._lock:
                self._latched[channel.id()] = (channel, item.data, item.log_time)
            log(item.data, item.log_time)
            return True

        chosen = send_latched if topic.endswith(LATCHED_SUFFIXES) else send
        return with_clock(chosen, self.clock_period_ns, self._publish_clock)

    def _publish_clock(self, log_time: int) -> None:
        if not clock_due(self._last_clock, log_time, self.clock_period_ns):
            return
        self._last_clock = log_time
        self._channels[CLOCK_TOPIC].base.log(clock_cdr(log_time), log_time)

    # foxglove.websocket.ServerListener, called on the server's threads.
    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        with self._lock:
            self._subscribed.setdefault(channel.id, set()).add(client.id)
            latched = self._latched.get(channel.id)
        if latched is not None:
            found, data, log_time = latched
            # The server is a sink per client, with the client's id: only this one is sent it
            # again (tests/test_foxglove_sink.py checks that the others get it once).
            found.base.log(data, log_time, client.id)

    def on_unsubscribe(self, client: Client, channel: ChannelView) -> None:
        with self._lock:
            self._subscribed.get(channel.id, set()).discard(client.id)

    def _subscribers(self) -> list[set[int]]:
        with self._lock:
            return [set(self._subscribed.get(c.id(), ())) for c in self._channels.values()]

    def wait_for_subscribers(
        self, timeout_s: float, stop: Callable[[], bool] = lambda: False
    ) -> bool:
        """Block until every declared channel has a subscribing client: False at the timeout or
        when ``stop`` says so."""
        deadline = time.monotonic() + timeout_s
        while not stop():
            if all(self._subscribers()):
                return True
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.02)
        return False

    def close(self) -> None:
        deadline = time.monotonic() + DRAIN_S
        while any(self._subscribers()) and time.monotonic() < deadline:
            time.sleep(0.02)
        self._server.stop()
        for channel in self._channels.values():
            channel.close()
