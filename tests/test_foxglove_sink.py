"""`silog replay --publish foxglove` watched by a client of the Foxglove WebSocket protocol of
its own (websockets + the spec's frames, not the SDK that serves them): every channel with its
schema, every message's stored bytes at its log time, and the latched topics for a late joiner."""

from __future__ import annotations

import asyncio
import json
import struct
import subprocess
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import pytest
import websockets
from mcap.reader import make_reader

from silog.replay.zenoh_config import free_loopback_port
from silog.schema_decoder import SchemaDecoder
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


def start_replay(log: Path, port: int, *extra: str) -> subprocess.Popen[str]:
    """`silog replay` serving Foxglove on ``port``, playing once a client subscribes to all."""
    serving = ("--publish", "foxglove", "--foxglove-port", str(port), "--wait-subscribers", "60")
    return subprocess.Popen(
        [*SILOG, "replay", str(log), *serving, "--json", *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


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


def test_a_foxglove_client_gets_every_message_as_stored(log: Path) -> None:
    expected = log_messages(log)
    port = free_loopback_port()
    replay = start_replay(log, port, "--rate", "0.25")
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

    try:
        asyncio.run(both())
        out, said = replay.communicate(timeout=60)
    finally:
        replay.kill()
    assert replay.returncode == 0, said
    print(f"foxglove client: {len(early.got)} messages received / {len(expected)} in the log")

    # Every channel, advertised with the schema as stored and CDR.
    with log.open("rb") as stream:
        summary = make_reader(stream).get_summary()
    stored = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values()}
    advertised = {c["topic"]: c for c in early.channels.values()}
    assert advertised.keys() == stored.keys()
    for topic, schema in stored.items():
        assert advertised[topic]["encoding"] == "cdr"
        assert advertised[topic]["schemaEncoding"] == "ros2msg"
        assert advertised[topic]["schemaName"] == schema.name
        assert advertised[topic]["schema"] == schema.data.decode()

    # Every message once, its bytes unchanged, at its log time, in the log's order per topic.
    def by_topic(messages: list[tuple[str, int, bytes]]) -> dict[str, list[tuple[int, bytes]]]:
        found: dict[str, list[tuple[int, bytes]]] = {}
        for topic, stamp, data in messages:
            found.setdefault(topic, []).append((stamp, data))
        return found

    assert len(early.got) == len(expected)
    assert by_topic(early.got) == by_topic(expected)
    assert json.loads(out)["messages"] == len(expected)

    decoder = SchemaDecoder()
    for topic, _, data in early.got:
        channel = advertised[topic]
        assert decoder.decode(channel["schemaName"], channel["schema"], data) is not None

    # The late joiner gets the /tf_static sent before it came, the early one no second copy.
    tf_static = [data for topic, _, data in expected if topic == "/tf_static"]
    assert [d for t, _, d in late.got if t == "/tf_static"] == tf_static
    assert early.count("/tf_static") == 1
    assert {t for t, _, _ in late.got} <= {t for t in stored if t.endswith(LATCHED)}


def test_the_port_needs_foxglove(log: Path) -> None:
    result = subprocess.run(
        [*SILOG, "replay", str(log), "--foxglove-port", "9"], capture_output=True, text=True
    )
    assert result.returncode == 2 and "--foxglove-port needs --publish foxglove" in result.stderr
