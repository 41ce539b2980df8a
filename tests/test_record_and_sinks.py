"""`silog record` and the Zenoh sinks across loops, seeks, malformed control requests and binary
schemas. Real processes and sessions, on loopback only (tcp/127.0.0.1, multicast off)."""

from __future__ import annotations

import json
import signal
import subprocess
import threading
import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh
from mcap.reader import make_reader
from mcap.records import Channel, Message, Schema
from mcap.writer import Writer

from silog.replay import record as record_module
from silog.replay.clock import ReplayClock
from silog.replay.record import StreamState, record, schema_bytes, wait_for_replays
from silog.replay.ros2_sink import Ros2Settings, Ros2Sink
from silog.replay.source import LogMessage
from silog.replay.zenoh_config import ZenohSettings, free_loopback_port, open_session
from silog.replay.zenoh_sink import CLOCK_TOPIC, ZenohSink, clock_cdr, clock_schema
from tests.replay_helpers import (
    SEQ,
    control,
    make_log,
    messages,
    replay_command,
    serving_replay_command,
    start_recorder,
    wait_for,
)

MS = 1_000_000
PROTO = Schema(
    id=1,
    name="demo.Bar",
    encoding="protobuf",
    # A FileDescriptorSet-like blob: not UTF-8 (0xff, 0xfe, 0x80 on their own).
    data=b'\n\x1f\n\tbar.proto\x12\x04demo"\x0c\n\x03Bar\xff\xfe\x80\x00',
)


@pytest.fixture(scope="module")
def small_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_log(tmp_path_factory.mktemp("small"), 6)  # 135 messages over 0.5 s


@pytest.fixture
def linked() -> Iterator[tuple[zenoh.Session, zenoh.Session]]:
    """Two sessions in this process linked over loopback: (the sink's, a peer's)."""
    port = free_loopback_port()
    sink_session = open_session(ZenohSettings(listen=[f"tcp/127.0.0.1:{port}"]))
    peer = open_session(ZenohSettings(connect=[f"tcp/127.0.0.1:{port}"]))
    try:
        yield sink_session, peer
    finally:
        peer.close()
        sink_session.close()


def _kill(process: subprocess.Popen) -> None:
    if process.poll() is None:
        process.kill()
        process.wait(timeout=10)


def _item(topic: str, t_ns: int, sequence: int, schema: Schema | None = None) -> LogMessage:
    channel = Channel(id=1, topic=topic, message_encoding="cdr", metadata={}, schema_id=0)
    message = Message(1, t_ns, b"\x00\x01\x00\x00", t_ns, sequence)
    return LogMessage.from_record(0, schema, channel, message)


def _send(sink: ZenohSink | Ros2Sink, item: LogMessage) -> bool:
    return sink.sender(item)(item)


# ------------------------------------------------------------------- the recorder's bookkeeping


def test_stream_state_keeps_every_loop_and_stays_bounded() -> None:
    state = StreamState()
    topics = [f"/t{i}" for i in range(5)]
    kept = 0
    for _loop in range(200):
        for sequence in range(10):
            for topic in topics:
                kept += state.accept(topic, sequence, 1000 + sequence)
        assert state.size <= len(topics)
    assert kept == 200 * 10 * len(topics)  # every loop's messages, none taken for duplicates
    assert state.missing == 0 and state.restarts == 199 * len(topics)


def test_stream_state_seeks_and_gaps() -> None:
    state = StreamState()
    for sequence in (0, 1, 2, 3, 4, 5):
        assert state.accept("/a", sequence, sequence * MS)
    assert state.accept("/a", 2, 2 * MS)  # a backward seek: played again, kept, no gap
    assert state.missing == 0 and state.restarts == 1
    assert state.accept("/a", 3, 3 * MS)
    assert state.accept("/a", 6, 6 * MS)  # 4 and 5 dropped (or a forward seek)
    assert state.missing == 2


def test_stream_state_takes_a_latched_reply_once() -> None:
    state = StreamState()
    # Reply first, its live copy after: one kept.
    assert state.accept("/tf_static", 0, 7, latched=True)
    assert not state.accept("/tf_static", 0, 7)
    # Live first, the reply after: one kept.
    assert state.accept("/cam/camera_info", 3, 30)
    assert not state.accept("/cam/camera_info", 3, 30, latched=True)
    # A reply from a pass before we joined, then the next pass's copy of it: both kept.
    assert state.accept("/x/camera_info", 5, 50, latched=True)
    assert state.accept("/x/camera_info", 6, 60)
    assert state.accept("/other", 9, 90)
    assert state.accept("/y/camera_info", 0, 10, latched=True)
    assert state.accept("/other", 0, 0)  # a new pass starts: the pending reply is forgotten
    assert state.accept("/y/camera_info", 0, 10)
    assert state.missing == 0
    assert state.size <= 5


def test_a_looping_replay_is_recorded_loop_after_loop(tmp_path: Path, small_log: Path) -> None:
    loops = 3
    original = messages(small_log)
    port = free_loopback_port()
    recorded = tmp_path / "loops.mcap"
    recorder = start_recorder("silog/loops", recorded, port, "--count", str(loops * len(original)))
    player = subprocess.Popen(
        replay_command(small_log, "silog/loops", port, "--loop", "--rate", "2"),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert recorder.wait(timeout=60) == 0, recorder.stderr.read()
        player.send_signal(signal.SIGINT)
        assert player.wait(timeout=20) == 0, player.stderr.read()
    finally:
        _kill(recorder)
        _kill(player)
    copy = messages(recorded)
    assert len(copy) == loops * len(original)
    assert Counter(copy) == Counter({row: loops for row in original})  # each loop, byte-exact
    with open(recorded, "rb") as stream:
        meta = next(m for m in make_reader(stream).iter_metadata() if m.name == "record").metadata
    topics = {row[0] for row in original}
    assert meta["missing_by_sequence"] == "0"
    # Each topic starts over at every loop (messages of the next loop may have come in before
    # the recorder stopped: they count too).
    assert (loops - 1) * len(topics) <= int(meta["restarts_by_sequence"]) <= loops * len(topics)


def test_recording_one_replay_under_a_wildcard_keeps_its_topics_and_metadata(
    tmp_path: Path, small_log: Path
) -> None:
    original = messages(small_log)
    port = free_loopback_port()
    recorded = tmp_path / "one.mcap"
    recorder = start_recorder("silog", recorded, port, "--count", str(len(original)))  # silog/**
    try:
        played = subprocess.run(
            replay_command(small_log, "silog/one", port, "--rate", "max"),
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert played.returncode == 0, played.stderr
        assert recorder.wait(timeout=30) == 0
        said = recorder.stderr.read() if recorder.stderr else ""
    finally:
        _kill(recorder)
    assert f"{len(original)} messages recorded" in said and "missing" not in said, said
    assert Counter(messages(recorded)) == Counter(original)  # topics as the log names them
    with open(recorded, "rb") as stream:
        recorded_meta = {m.name: m.metadata for m in make_reader(stream).iter_metadata()}
    with open(small_log, "rb") as stream:
        source_meta = {m.name: m.metadata for m in make_reader(stream).iter_metadata()}
    assert recorded_meta["silog"]["sequence_id"] == SEQ
    assert {name: recorded_meta[name] for name in source_meta} == source_meta
    record_meta = recorded_meta["record"]
    assert (record_meta["prefix"], record_meta["source_logs"]) == ("silog/one", small_log.name)
    assert record_meta["missing_by_sequence"] == "0"


# ------------------------------------------------------------------------------------ /clock


PASSES = [list(range(0, 600, 100)), list(range(0, 600, 100)), [300, 400, 500]]  # ms: loop, seek
EXPECTED_CLOCK = [0, 200, 400, 0, 200, 400, 300, 500]  # every 200 ms of log time, per pass


def _collect_clock(peer: zenoh.Session, key: str) -> tuple[list[bytes], zenoh.Subscriber]:
    got: list[bytes] = []
    subscriber = peer.declare_subscriber(key, lambda sample: got.append(sample.payload.to_bytes()))
    return got, subscriber


def test_zenoh_sink_clock_goes_on_after_a_loop_and_a_backward_seek(
    linked: tuple[zenoh.Session, zenoh.Session],
) -> None:
    session, peer = linked
    got, subscriber = _collect_clock(peer, "silog/clk2/clock")
    sink = ZenohSink(session, "silog/clk2", ReplayClock(), clock_period_ns=200 * MS)
    sink.declare(CLOCK_TOPIC, clock_schema(), "cdr")
    assert sink.wait_for_subscribers(10)
    for times in PASSES:
        for sequence, t in enumerate(times):
            _send(sink, _item("/ego/state", t * MS, sequence))
    wait_for(lambda: len(got) >= len(EXPECTED_CLOCK), "/clock samples")
    time.sleep(0.2)
    assert got == [clock_cdr(t * MS) for t in EXPECTED_CLOCK]
    subscriber.undeclare()
    sink.close()


def test_ros2_sink_clock_goes_on_after_a_loop_and_a_backward_seek(
    linked: tuple[zenoh.Session, zenoh.Session],
) -> None:
    session, peer = linked
    got, subscriber = _collect_clock(peer, "0/clock/rosgraph_msgs::msg::dds_::Clock_/*")
    sink = Ros2Sink(session, Ros2Settings(), clock_period_ns=200 * MS)
    sink.declare(CLOCK_TOPIC, clock_schema(), "cdr")
    assert sink.wait_for_subscribers(10)
    for times in PASSES:
        for sequence, t in enumerate(times):
            _send(sink, _item("/ego/state", t * MS, sequence))  # no schema: only /clock goes
    wait_for(lambda: len(got) >= len(EXPECTED_CLOCK), "/clock samples")
    time.sleep(0.2)
    assert got == [clock_cdr(t * MS) for t in EXPECTED_CLOCK]
    # A ros2msg schema that is not text is left out, not a crash.
    binary = Schema(id=2, name="demo/msg/Bin", encoding="ros2msg", data=b"\xff\xfe")
    assert sink.declare("/bin", binary, "cdr") is None
    assert "UTF-8" in sink.skipped["/bin"]
    subscriber.undeclare()
    sink.close()


# ------------------------------------------------------------------------ topics per schema


def test_a_topic_with_another_schema_in_another_log_keeps_one_publisher(
    linked: tuple[zenoh.Session, zenoh.Session],
) -> None:
    """Logs may disagree on a topic's schema: one publisher for the topic, and each message's
    attachment names its own schema."""
    session, peer = linked
    named: list[str] = []
    subscriber = peer.declare_subscriber(
        "silog/topics/shared",
        lambda sample: named.append(json.loads(sample.attachment.to_bytes())["schema"]),
    )
    sink = ZenohSink(session, "silog/topics", ReplayClock())

    def schema(name: str, data: bytes = b"float64 x") -> Schema:
        return Schema(id=1, name=name, encoding="ros2msg", data=data)

    # Two reads of one log (equal schemas, other objects), then a log with another schema.
    items = [
        _item("/shared", 0, 0, schema("demo/msg/A")),
        _item("/shared", MS, 1, schema("demo/msg/A")),
        _item("/shared", 2 * MS, 2, schema("demo/msg/B", b"float32 x")),
    ]
    senders = [sink.sender(item) for item in items]
    assert list(sink._publishers) == ["/shared"]
    assert sink.wait_for_subscribers(10)
    for send, item in zip(senders, items, strict=True):
        assert send(item)
    wait_for(lambda: len(named) == 3, "three samples")
    assert named == ["demo/msg/A", "demo/msg/A", "demo/msg/B"]
    subscriber.undeclare()
    sink.close()


# ------------------------------------------------------------------------- binary schemas


def _protobuf_log(path: Path, count: int) -> list[tuple[int, bytes]]:
    rows = [(i * 100 * MS, b"\x08" + bytes([i]) + b"\x12\x02hi") for i in range(count)]
    with open(path, "wb") as stream:
        writer = Writer(stream)
        writer.start(profile="", library="test")
        schema_id = writer.register_schema(PROTO.name, PROTO.encoding, PROTO.data)
        channel_id = writer.register_channel("/demo/bar", "protobuf", schema_id)
        for sequence, (t, data) in enumerate(rows):
            writer.add_message(channel_id, t, data, t, sequence)
        writer.finish()
    return rows


def test_schemas_serves_a_binary_schema_as_base64(
    linked: tuple[zenoh.Session, zenoh.Session],
) -> None:
    session, peer = linked
    sink = ZenohSink(session, "silog/bin", ReplayClock())
    sink.declare("/demo/bar", PROTO, "protobuf")
    sink.declare("/ego/state", clock_schema(), "cdr")
    served = wait_for_replays(peer, "silog/bin/**", 10)["silog/bin"]
    entry = served["/demo/bar"]
    assert "text" not in entry and schema_bytes(entry) == PROTO.data
    assert (entry["schema"], entry["encoding"], entry["message_encoding"]) == (
        "demo.Bar",
        "protobuf",
        "protobuf",
    )
    assert served["/ego/state"]["text"] == clock_schema().data.decode()
    assert schema_bytes(served["/ego/state"]) == clock_schema().data
    sink.close()


def test_replay_to_record_carries_a_binary_schema_and_its_encodings(tmp_path: Path) -> None:
    log = tmp_path / "proto.mcap"
    rows = _protobuf_log(log, 5)
    port = free_loopback_port()
    recorded = tmp_path / "proto-rec.mcap"
    recorder = start_recorder("silog/proto", recorded, port, "--count", str(len(rows)))
    try:
        played = subprocess.run(
            replay_command(log, "silog/proto", port, "--rate", "10"),
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert played.returncode == 0, played.stderr
        assert recorder.wait(timeout=30) == 0, recorder.stderr.read()
    finally:
        _kill(recorder)
    with open(recorded, "rb") as stream:
        reader = make_reader(stream)
        got = [(s, c, m) for s, c, m in reader.iter_messages()]
    assert [(m.log_time, m.data) for _, _, m in got] == rows
    assert [m.sequence for _, _, m in got] == list(range(len(rows)))
    schema, channel, _ = got[0]
    assert (schema.name, schema.encoding, schema.data) == (PROTO.name, PROTO.encoding, PROTO.data)
    assert channel.message_encoding == "protobuf"


def test_a_topic_without_a_schema_entry_asks_once(
    tmp_path: Path,
    linked: tuple[zenoh.Session, zenoh.Session],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Messages on a key the replay's @schemas does not list (another publisher's) are recorded
    with the attachment's schema name, and @schemas is asked once for the topic, not per
    message."""
    session, peer = linked
    asked: list[float] = []
    find = record_module.find_replays

    def counting(session: zenoh.Session, key_expr: str, timeout_s: float = 2.0) -> dict:
        asked.append(timeout_s)
        return find(session, key_expr, timeout_s)

    monkeypatch.setattr(record_module, "find_replays", counting)
    sink = ZenohSink(session, "silog/raw", ReplayClock())
    sink.declare("/ego/state", clock_schema(), "cdr")
    out = tmp_path / "raw.mcap"
    result: list[tuple[int, int]] = []
    recorder = threading.Thread(
        target=lambda: result.append(record(peer, "silog/raw/**", out, max_messages=6)),
        daemon=True,
    )
    recorder.start()
    foreign = session.declare_publisher("silog/raw/foreign")
    wait_for(lambda: foreign.matching_status.matching, "the recorder's subscriber")
    for sequence in range(6):
        meta = json.dumps({"t": sequence * MS, "seq": sequence, "schema": "demo/msg/Foreign"})
        foreign.put(b"\x00\x01\x00\x00", attachment=meta.encode())
    recorder.join(timeout=30)
    assert result == [(6, 0)]
    assert asked.count(2.0) == 1  # wait_for_replays asks with 0.5 s; the topic once
    with open(out, "rb") as stream:
        got = [(s.name, c.topic, m.sequence) for s, c, m in make_reader(stream).iter_messages()]
    assert got == [("demo/msg/Foreign", "/foreign", i) for i in range(6)]
    foreign.undeclare()
    sink.close()


# ------------------------------------------------------------------ malformed control requests


def test_malformed_control_requests_get_errors_and_the_replay_goes_on(small_log: Path) -> None:
    port = free_loopback_port()
    command = serving_replay_command(small_log, "silog/ctl2", port, "--paused", "--json")
    player = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    session = open_session(ZenohSettings(connect=[f"tcp/127.0.0.1:{port}"]))
    try:
        # The replay serves once its schemas answer (so does its control queryable).
        assert wait_for_replays(session, "silog/ctl2/**", 30), "the replay never answered"
        for bad in (
            {"cmd": "seek", "t": "inf"},
            {"cmd": "seek", "t": 1e300},
            {"cmd": "seek", "t": "nan"},
            {"cmd": "seek", "t": True},
            b"[" * 100_000,
            b'{"cmd": ' * 50_000,
            {"cmd": "rate", "rate": 1e-300},
            {"cmd": "rate", "rate": "Infinity"},
            {"cmd": "fly"},
            {"cmd": ["pause"]},
            b"not json",
            b"\xff\xfe",
            [1, 2],
        ):
            ok, error = control(session, bad, "silog/ctl2")
            assert not ok and error["error"], bad
            assert player.poll() is None, f"{bad!r} ended the replay"
        replies = list(session.get("silog/ctl2/@control?cmd=seek;t=inf", timeout=5.0))
        assert replies and replies[0].err is not None
        ok, status = control(session, {"cmd": "status"}, "silog/ctl2")
        assert ok and status == {"paused": True, "rate": 1.0, "t": None}  # nothing applied
        assert control(session, {"cmd": "rate", "rate": "max"}, "silog/ctl2")[1]["rate"] == "max"
        assert control(session, {"cmd": "rate", "rate": 8}, "silog/ctl2")[1]["rate"] == 8.0
        control(session, {"cmd": "resume"}, "silog/ctl2")
        out, err = player.communicate(timeout=30)
    finally:
        session.close()
        _kill(player)
    assert player.returncode == 0, err
    assert json.loads(out)["messages"] == len(messages(small_log))
