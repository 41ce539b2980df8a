"""`silog replay --publish foxglove` watched by a client of the Foxglove WebSocket protocol of
its own (websockets + the spec's frames, not the SDK that serves them): every channel with its
schema, every message's stored bytes at its log time, and the latched topics for a late joiner."""

from __future__ import annotations

import asyncio
import contextlib
import json
import struct
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest
import websockets
from mcap.reader import make_reader
from mcap.records import Channel, Schema

from silog.logformat.messages import schema_text
from silog.planner.plan_log import plan_topics
from silog.replay.foxglove_sink import FoxgloveSink
from silog.replay.source import LogMessage
from silog.replay.zenoh_config import free_loopback_port
from silog.schema_decoder import SchemaDecoder
from tests.hostile_builders import tiny_checkpoint
from tests.replay_helpers import SILOG, make_log

# The SDK speaks the protocol as foxglove.sdk.v1 (foxglove.websocket.v1 by its newer name).
SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01
LATCHED = ("/tf_static", "/camera_info")


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_log(tmp_path_factory.mktemp("foxglove"), frames=10)


def log_messages(path: Path) -> list[tuple[str, int, bytes]]:
    """(topic, log time, data) of every message, in log-time order."""
    with path.open("rb") as stream:
        return [
            (channel.topic, message.log_time, message.data)
            for _, channel, message in make_reader(stream).iter_messages(log_time_order=True)
        ]


@contextlib.contextmanager
def replaying(log: Path, port: int, *extra: str) -> Iterator[subprocess.Popen[str]]:
    """`silog replay` serving Foxglove on ``port``, playing once a client subscribes to every
    channel; killed on the way out if it is still running."""
    serving = ("--publish", "foxglove", "--foxglove-port", str(port), "--wait-subscribers", "60")
    replay = subprocess.Popen(
        [*SILOG, "replay", str(log), *serving, "--json", *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        yield replay
    finally:
        replay.kill()
        replay.wait()


@dataclass
class Watcher:
    """One client: the channels advertised to it and the messages it got, per topic."""

    channels: dict[int, dict] = field(default_factory=dict)  # channel id -> advertisement
    topics: dict[int, str] = field(default_factory=dict)  # subscription id -> topic
    got: list[tuple[str, int, bytes]] = field(default_factory=list)

    def count(self, topic: str) -> int:
        return sum(t == topic for t, _, _ in self.got)


async def connect(port: int) -> websockets.ClientConnection:
    deadline = time.monotonic() + 60
    while True:
        try:
            return await websockets.connect(
                f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL], proxy=None, max_size=None
            )
        except OSError:  # the replay is still starting
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.1)


async def watch(
    port: int,
    watcher: Watcher,
    wanted: Callable[[str], bool],
    until: Callable[[], bool],
    timeout_s: float = 90,
) -> None:
    """Subscribe to the advertised channels whose topic ``wanted`` says, and take messages
    until ``until()``."""
    async with await connect(port) as ws:
        assert ws.subprotocol == SUBPROTOCOL
        deadline = time.monotonic() + timeout_s
        while not until():
            remaining = deadline - time.monotonic()
            assert remaining > 0, f"timed out with {len(watcher.got)} messages"
            frame = await asyncio.wait_for(ws.recv(), remaining)
            if isinstance(frame, str):
                op = json.loads(frame)
                if op["op"] == "advertise":
                    subscriptions = []
                    for channel in op["channels"]:
                        watcher.channels[channel["id"]] = channel
                        if wanted(channel["topic"]):
                            number = len(watcher.topics) + 1
                            watcher.topics[number] = channel["topic"]
                            subscriptions.append({"id": number, "channelId": channel["id"]})
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": subscriptions}))
                continue
            assert frame[0] == MESSAGE_DATA
            subscription, stamp = struct.unpack_from("<IQ", frame, 1)
            watcher.got.append((watcher.topics[subscription], stamp, frame[13:]))


def by_topic(messages: list[tuple[str, int, bytes]]) -> dict[str, list[tuple[int, bytes]]]:
    found: dict[str, list[tuple[int, bytes]]] = {}
    for topic, stamp, data in messages:
        found.setdefault(topic, []).append((stamp, data))
    return found


def assert_every_channel_as_stored(log: Path, watcher: Watcher) -> None:
    """Every channel of ``log`` advertised with its schema as stored, as CDR."""
    with log.open("rb") as stream:
        summary = make_reader(stream).get_summary()
    advertised = {c["topic"]: c for c in watcher.channels.values()}
    for channel in summary.channels.values():
        schema = summary.schemas[channel.schema_id]
        assert advertised[channel.topic]["encoding"] == "cdr"
        assert advertised[channel.topic]["schemaEncoding"] == "ros2msg"
        assert advertised[channel.topic]["schemaName"] == schema.name
        assert advertised[channel.topic]["schema"] == schema.data.decode()


def assert_every_message_decodes(watcher: Watcher) -> None:
    """Each message deserializes with the schema its channel was advertised with."""
    decoder = SchemaDecoder()
    advertised = {c["topic"]: c for c in watcher.channels.values()}
    for topic, _, data in watcher.got:
        channel = advertised[topic]
        assert decoder.decode(channel["schemaName"], channel["schema"], data) is not None


def finished(replay: subprocess.Popen[str]) -> str:
    """The replay's --json report, once it ended well."""
    out, said = replay.communicate(timeout=120)
    assert replay.returncode == 0, said
    return out


def test_a_foxglove_client_gets_every_message_as_stored(log: Path) -> None:
    expected = log_messages(log)
    port = free_loopback_port()
    early, late = Watcher(), Watcher()

    async def both() -> None:
        first = asyncio.create_task(
            watch(port, early, lambda _: True, lambda: len(early.got) >= len(expected))
        )
        # The late one joins once the only /tf_static has gone out, and subscribes to the
        # latched topics alone.
        while not early.count("/tf_static"):
            await asyncio.sleep(0.02)
            assert not first.done(), first.exception()
        await watch(
            port, late, lambda topic: topic.endswith(LATCHED), lambda: late.count("/tf_static") > 0
        )
        await first

    with replaying(log, port, "--rate", "0.25") as replay:
        asyncio.run(both())
        out = finished(replay)
    print(f"foxglove client: {len(early.got)} messages received / {len(expected)} in the log")
    assert {c["topic"] for c in early.channels.values()} == {t for t, _, _ in expected}
    assert_every_channel_as_stored(log, early)
    # Every message once, its bytes unchanged, at its log time, in the log's order per topic.
    assert len(early.got) == len(expected)
    assert by_topic(early.got) == by_topic(expected)
    assert json.loads(out)["messages"] == len(expected)
    assert_every_message_decodes(early)
    # The late joiner gets the /tf_static sent before it came, the early one no second copy.
    tf_static = [data for topic, _, data in expected if topic == "/tf_static"]
    assert [d for t, _, d in late.got if t == "/tf_static"] == tf_static
    assert early.count("/tf_static") == 1
    assert all(t.endswith(LATCHED) for t, _, _ in late.got)


def test_the_planners_channels_reach_a_foxglove_client(log: Path, tmp_path: Path) -> None:
    checkpoint = tiny_checkpoint(tmp_path / "planner", max_text_tokens=8, denoise_steps=2)
    expected = log_messages(log)
    clip_times = [t for topic, t, _ in expected if topic == "/label/clip"]
    plan_count = len(plan_topics("fox")) * len(clip_times)
    port = free_loopback_port()
    planning = ("--plan", "--checkpoint", str(checkpoint), "--run", "fox", "--device", "cpu")
    watcher = Watcher()
    total = len(expected) + plan_count
    with replaying(log, port, *planning) as replay:
        asyncio.run(watch(port, watcher, lambda _: True, lambda: len(watcher.got) >= total))
        out = finished(replay)
    plans = [m for m in watcher.got if m[0].startswith("/plan/fox/")]
    print(f"foxglove client: {len(plans)} plan messages received / {plan_count} planned")
    assert json.loads(out)["plan"]["clips"] == len(clip_times)
    assert by_topic([m for m in watcher.got if m not in plans]) == by_topic(expected)
    advertised = {c["topic"]: c for c in watcher.channels.values()}
    for topic, typename in plan_topics("fox"):
        assert advertised[topic]["encoding"] == "cdr"
        assert advertised[topic]["schemaEncoding"] == "ros2msg"
        assert advertised[topic]["schemaName"] == typename
        assert advertised[topic]["schema"] == schema_text(typename)
        # One plan per clip, at the clip's log time.
        assert [stamp for t, stamp, _ in plans if t == topic] == clip_times
    assert_every_message_decodes(watcher)


def test_clock_is_advertised_up_front_and_ticks_in_log_time(log: Path) -> None:
    port = free_loopback_port()
    watcher = Watcher()
    only = ("--topics", "^/ego/state$", "--clock", "10", "--rate", "4")
    with replaying(log, port, *only) as replay:
        asyncio.run(watch(port, watcher, lambda _: True, lambda: watcher.count("/ego/state") >= 10))
        finished(replay)
    assert {c["topic"] for c in watcher.channels.values()} == {"/ego/state", "/clock"}
    clock = [(stamp, data) for topic, stamp, data in watcher.got if topic == "/clock"]
    frames = [stamp for topic, stamp, _ in watcher.got if topic == "/ego/state"]
    assert [stamp for stamp, _ in clock] == frames  # 10 Hz of log time: one per frame
    decoder = SchemaDecoder()
    schema = next(c for c in watcher.channels.values() if c["topic"] == "/clock")
    for stamp, data in clock:
        tick = decoder.decode(schema["schemaName"], schema["schema"], data).clock
        assert tick.sec * 10**9 + tick.nanosec == stamp


def test_the_end_of_a_replay_still_reaches_a_subscribed_client() -> None:
    """The server forgets what it has queued when it stops: closing the sink waits for the
    client (here, until it leaves with every message)."""
    count, size = 400, 100_000  # 40 MB: more than the socket buffers take at once
    schema = Schema(id=1, name="std_msgs/msg/UInt8MultiArray", encoding="ros2msg", data=b"")
    channel = Channel(id=1, topic="/big", message_encoding="cdr", metadata={}, schema_id=1)
    sink = FoxgloveSink([("/big", schema, "cdr")], 0)
    watcher = Watcher()
    client = threading.Thread(
        target=asyncio.run,
        args=(watch(sink.port, watcher, lambda _: True, lambda: len(watcher.got) >= count),),
    )
    client.start()
    assert sink.wait_for_subscribers(30)
    first = LogMessage(0, 0, 0, schema, channel, bytes(size), 0, 0)
    send = sink.sender(first)
    for number in range(count):
        send(first._replace(log_time=number, sequence=number))
    sink.close()
    client.join(timeout=60)
    print(f"after close: {len(watcher.got)} messages received / {count} sent")
    assert [stamp for _, stamp, _ in watcher.got] == list(range(count))


def test_the_port_needs_foxglove(log: Path) -> None:
    result = subprocess.run(
        [*SILOG, "replay", str(log), "--foxglove-port", "9"], capture_output=True, text=True
    )
    assert result.returncode == 2 and "--foxglove-port needs --publish foxglove" in result.stderr
