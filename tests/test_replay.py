"""Replay over Zenoh between OS processes on loopback: exactness, timing, control, late joiners."""

import dataclasses
import io
import itertools
import json
import os
import pty
import re
import signal
import subprocess
import sys
import termios
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from PIL import Image

from silog.converters.wod.convert import ConvertOptions, convert_wod, log_path
from silog.converters.wod.frame import CameraImage
from silog.replay.clock import ReplayClock
from silog.replay.player import ReplayOptions, Send, replay
from silog.replay.source import LogMessage
from silog.replay.zenoh_config import (
    ZenohConfigError,
    ZenohSettings,
    build_config,
    free_loopback_port,
    open_session,
)
from silog.schema_decoder import SchemaDecoder
from tests.replay_helpers import (
    SEQ,
    SILOG,
    control,
    make_log,
    messages,
    replay_command,
    replay_into_recorder,
    serving_replay_command,
    start_recorder,
    wait_for,
)
from tests.wod_builders import sequence_frames, write_shards


@pytest.fixture(scope="module")
def big_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_log(tmp_path_factory.mktemp("big"), 460)  # > 10,000 messages


@pytest.fixture(scope="module")
def short_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_log(tmp_path_factory.mktemp("short"), 21)  # 2.0 s


def test_replay_to_a_recorder_process_reproduces_every_message(
    tmp_path: Path, big_log: Path
) -> None:
    recorded = tmp_path / "rec.mcap"
    played = replay_into_recorder(big_log, "silog/exact", recorded, "--rate", "1000", "--json")
    original, copy = messages(big_log), messages(recorded)
    assert len(original) >= 10_000
    assert json.loads(played.stdout)["messages"] == len(original)
    by_topic = lambda rows: {t: [r for r in rows if r[0] == t] for t in {r[0] for r in rows}}  # noqa: E731
    assert by_topic(copy) == by_topic(original)  # every message, in order, bytes and times
    images = [r for r in copy if r[0].endswith("/image")]
    assert len(images) == 460 * 8 and all(r[3][:4] == b"\x00\x01\x00\x00" for r in images)
    with open(recorded, "rb") as stream:  # schemas came across from @schemas
        schemas = {s.name for s in make_reader(stream).get_summary().schemas.values()}
    assert "silog_msgs/msg/EgoState" in schemas


class Collect:
    drops_known = True

    def __init__(self) -> None:
        self.times: list[int] = []

    def sender(self, item: LogMessage) -> Send:
        return self.publish

    def publish(self, item: LogMessage) -> bool:
        self.times.append(item.log_time)
        return True


@pytest.mark.parametrize("rate", [1.0, 2.0])
def test_replay_keeps_the_real_clock(short_log: Path, rate: float) -> None:
    sink = Collect()
    started = time.monotonic()
    report = replay([short_log], sink, ReplayClock(rate), ReplayOptions(rate=rate))
    elapsed = time.monotonic() - started
    span = (sink.times[-1] - sink.times[0]) / 1e9
    assert span == pytest.approx(2.0)
    assert elapsed >= span / rate  # never early, as rosbag2's timing tests check
    assert elapsed < span / rate + 1.0
    assert sink.times == sorted(sink.times)
    assert report.to_json()["lag_p99_ms"] < 50


def test_pause_step_seek_rate_and_malformed_control(tmp_path: Path, short_log: Path) -> None:
    port = free_loopback_port()
    player = subprocess.Popen(
        serving_replay_command(short_log, "silog/ctl", port, "--paused", "--json"),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    session = open_session(ZenohSettings(connect=[f"tcp/127.0.0.1:{port}"]))
    try:
        deadline = time.monotonic() + 20
        while True:
            try:
                ok, status = control(session, {"cmd": "status"})
                break
            except AssertionError:
                assert time.monotonic() < deadline, "the replay never answered"
                time.sleep(0.2)
        assert ok and status["paused"] and status["t"] is None
        time.sleep(0.3)
        assert control(session, {"cmd": "status"})[1]["t"] is None  # paused: nothing played
        control(session, {"cmd": "step"})
        time.sleep(0.3)
        assert control(session, {"cmd": "status"})[1]["t"] == 0.0  # one message released
        control(session, {"cmd": "seek", "t": 1.5})
        control(session, {"cmd": "step"})
        time.sleep(0.3)
        assert control(session, {"cmd": "status"})[1]["t"] == 1.5
        assert control(session, {"cmd": "rate", "rate": 4})[1]["rate"] == 4.0
        for bad in (b"not json", {"cmd": "fly"}, {"cmd": "seek"}, {"cmd": "rate", "rate": -1}):
            ok, error = control(session, bad)
            assert not ok and error["error"]
        control(session, {"cmd": "resume"})
        out, err = player.communicate(timeout=30)
    finally:
        session.close()
    assert player.returncode == 0, err
    report = json.loads(out)
    # Seeking to 1.5 s skipped the first 15 frames: fewer messages than the log has.
    assert 0 < report["messages"] < len(messages(short_log))


def _canonical(fd: int) -> bool:
    return bool(termios.tcgetattr(fd)[3] & termios.ICANON)


def test_keyboard_controls_on_a_terminal(short_log: Path) -> None:
    """Space, right arrow and up/down arrow typed on the replay's terminal (a pseudo-terminal
    here), their effect read back through the control queryable."""
    port = free_loopback_port()
    master, terminal = pty.openpty()
    player = subprocess.Popen(
        serving_replay_command(short_log, "silog/kbd", port, "--paused", "--json"),
        stdin=terminal,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    session = open_session(ZenohSettings(connect=[f"tcp/127.0.0.1:{port}"]))

    def status() -> dict:
        try:
            return control(session, {"cmd": "status"}, "silog/kbd")[1]
        except AssertionError:  # not serving yet
            return {}

    try:
        # Keys count once the replay has put the terminal in cbreak mode (what it types before
        # that is flushed); then it is paused with nothing played.
        wait_for(lambda: not _canonical(terminal), "the terminal in cbreak mode")
        wait_for(lambda: status().get("paused") is True, "the control queryable")
        assert status()["t"] is None
        os.write(master, b"\x1b[C")  # right arrow: one message
        wait_for(lambda: status()["t"] == 0.0, "a step")
        assert status()["paused"] is True
        os.write(master, b"\x1b[A\x1b[A")  # up, up: x4
        wait_for(lambda: status()["rate"] == 4.0, "the rate doubled twice")
        os.write(master, b"\x1b")  # down, split across reads as a slow terminal may send it
        time.sleep(0.3)
        os.write(master, b"[B")
        wait_for(lambda: status()["rate"] == 2.0, "the rate halved")
        assert status()["paused"] is True and status()["t"] == 0.0  # still one message out
        os.write(master, b"x ")  # an unbound key is ignored; space resumes
        wait_for(lambda: status().get("paused") is False, "a resume")
        out, err = player.communicate(timeout=30)
    finally:
        session.close()
        if player.poll() is None:
            player.kill()
    assert player.returncode == 0, err
    assert json.loads(out)["messages"] == len(messages(short_log))  # all played, none twice
    assert _canonical(terminal)  # the terminal's settings were given back
    os.close(master)
    os.close(terminal)


def test_space_resumes_a_paused_replay_without_publishing(short_log: Path) -> None:
    master, terminal = pty.openpty()
    player = subprocess.Popen(
        [*SILOG, "replay", str(short_log), "--publish", "none", "--paused", "--json"],
        stdin=terminal,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        wait_for(lambda: not _canonical(terminal), "the terminal in cbreak mode")
        time.sleep(0.5)
        assert player.poll() is None  # paused: it waits for a key
        os.write(master, b"\x1b[C\x1b[A ")  # step, x2, resume
        out, err = player.communicate(timeout=30)
    finally:
        if player.poll() is None:
            player.kill()
    assert player.returncode == 0, err
    report = json.loads(out)
    assert report["messages"] == len(messages(short_log))
    os.close(master)
    os.close(terminal)


def test_a_late_subscriber_still_gets_schemas_and_static_topics(
    tmp_path: Path, short_log: Path
) -> None:
    port = free_loopback_port()
    player = subprocess.Popen(
        serving_replay_command(short_log, "silog/late", port, "--rate", "0.5", "--loop"),
        stderr=subprocess.PIPE,
        text=True,
    )
    time.sleep(2.0)  # /tf_static (sent at t=0) is long gone when the recorder joins
    recorded = tmp_path / "late.mcap"
    subprocess.run(
        [
            *SILOG,
            "record",
            "silog/late/**",
            "--out",
            str(recorded),
            "--connect",
            f"tcp/127.0.0.1:{port}",
            "--count",
            "40",
        ],
        check=True,
        timeout=60,
        capture_output=True,
    )
    player.send_signal(signal.SIGINT)
    assert player.wait(timeout=20) == 0, player.stderr.read()
    decoder = SchemaDecoder()
    with open(recorded, "rb") as stream:
        reader = make_reader(stream)
        decoded = {
            c.topic: decoder.decode(s.name, s.data.decode(), m.data)
            for s, c, m in reader.iter_messages()
        }
    assert "/tf_static" in decoded and len(decoded["/tf_static"].transforms) == 8
    assert "/camera/front/camera_info" in decoded


def test_a_killed_subscriber_does_not_stop_the_publisher(tmp_path: Path, short_log: Path) -> None:
    port = free_loopback_port()
    recorder = start_recorder("silog/kill", tmp_path / "k.mcap", port)
    player = subprocess.Popen(
        replay_command(short_log, "silog/kill", port, "--rate", "2", "--json"),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    time.sleep(0.6)
    os.kill(recorder.pid, signal.SIGKILL)
    recorder.wait()
    out, err = player.communicate(timeout=30)
    assert player.returncode == 0, err
    assert json.loads(out)["messages"] == len(messages(short_log))


def noisy_jpeg(seed: int) -> bytes:
    """A camera frame of noise: about 10 KB, over Zenoh's 3 KB shared-memory threshold."""
    pixels = np.random.default_rng(seed).integers(0, 256, (64, 64, 3), dtype=np.uint8)
    buffer = io.BytesIO()
    Image.fromarray(pixels).save(buffer, "JPEG")
    return buffer.getvalue()


def test_replay_and_record_over_shared_memory_when_asked(tmp_path: Path) -> None:
    """--shared-memory on both ends (off by default): the camera frames go through Zenoh's
    shared memory, and the copy is still exact."""
    frames = [
        dataclasses.replace(
            frame,
            images=[
                CameraImage(i.name, noisy_jpeg(n * 10 + k)) for k, i in enumerate(frame.images)
            ],
        )
        for n, frame in enumerate(sequence_frames(SEQ, 6))
    ]
    convert_wod(
        write_shards(tmp_path / "in", frames, shards=1), ConvertOptions(out_dir=tmp_path / "logs")
    )
    log = log_path(tmp_path / "logs", SEQ)
    original = messages(log)
    assert sum(len(data) > 3072 for *_, data in original) == 6 * 8
    recorded = tmp_path / "shm.mcap"
    shared = ("--shared-memory",)
    replay_into_recorder(log, "silog/shm", recorded, "--rate", "max", *shared, recorder_args=shared)
    assert sorted(messages(recorded)) == sorted(original)


def test_non_loopback_endpoints_are_refused(short_log: Path) -> None:
    wildcard = "tcp/0.0.0.0:7447"  # refused without --allow-network
    with pytest.raises(ZenohConfigError, match="not on loopback"):
        build_config(ZenohSettings(listen=[wildcard]))
    with pytest.raises(ZenohConfigError, match="not on loopback"):
        build_config(ZenohSettings(connect=["tcp/192.168.1.20:7447"]))  # refused
    with pytest.raises(ZenohConfigError, match="only tcp"):
        build_config(ZenohSettings(listen=["udp/127.0.0.1:7447"]))  # refused
    result = subprocess.run(
        [*SILOG, "replay", str(short_log), "--publish", "zenoh", "--listen", wildcard],
        capture_output=True,
        text=True,
    )  # refused
    assert result.returncode == 2 and "not on loopback" in result.stderr
    config = build_config(ZenohSettings(listen=["tcp/127.0.0.1:7447"]))
    assert json.loads(config.get_json("scouting/multicast/enabled")) is False
    # Zenoh's shared memory can lose messages of a reliable publisher: off unless asked for.
    assert json.loads(config.get_json("transport/shared_memory/enabled")) is False
    shared = build_config(ZenohSettings(listen=["tcp/127.0.0.1:7447"], shared_memory=True))
    assert json.loads(shared.get_json("transport/shared_memory/enabled")) is True


def test_zenoh_doctor_self_check() -> None:
    result = subprocess.run(
        [*SILOG, "zenoh", "doctor", "--json"], capture_output=True, text=True, timeout=60
    )
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["self_check"]["ok"] and report["self_check"]["endpoint"].startswith(
        "tcp/127.0.0.1:"
    )
    assert report["effective"]["scouting/multicast/enabled"] is False


def test_clock_topic_in_log_time(tmp_path: Path, short_log: Path) -> None:
    port = free_loopback_port()
    recorded = tmp_path / "clock.mcap"
    recorder = start_recorder("silog/clk", recorded, port, "--idle", "1.5")
    subprocess.run(
        replay_command(short_log, "silog/clk", port, "--rate", "100", "--clock", "20"),
        check=True,
        timeout=60,
        capture_output=True,
    )
    assert recorder.wait(timeout=30) == 0, recorder.stderr.read()
    decoder = SchemaDecoder()
    with open(recorded, "rb") as stream:
        clocks = [
            decoder.decode(s.name, s.data.decode(), m.data).clock
            for s, c, m in make_reader(stream).iter_messages(topics=["/clock"])
        ]
    seconds = [c.sec + c.nanosec / 1e9 for c in clocks]
    assert seconds[0] == 0.0 and seconds[-1] == pytest.approx(2.0)
    # At most 20 Hz of log time, at message times: the log has a frame every 100 ms.
    assert len(seconds) == 21 and seconds == sorted(seconds)


def test_best_effort_replay_and_receiver_side_gap_count(tmp_path: Path, short_log: Path) -> None:
    port = free_loopback_port()
    recorded = tmp_path / "be.mcap"
    recorder = start_recorder("silog/be", recorded, port, "--idle", "1.5")
    played = subprocess.run(
        replay_command(short_log, "silog/be", port, "--rate", "50", "--best-effort", "--json"),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert played.returncode == 0, played.stderr
    assert json.loads(played.stdout)["drops"] is None  # unknowable at the sender
    assert recorder.wait(timeout=30) == 0
    with open(recorded, "rb") as stream:
        reader = make_reader(stream)
        record_meta = next(m for m in reader.iter_metadata() if m.name == "record").metadata
        received = sum(1 for _ in reader.iter_messages())
    assert received + int(record_meta["missing_by_sequence"]) <= len(messages(short_log))
    assert received > 0


def test_echo_decodes_through_the_served_schemas(short_log: Path) -> None:
    port = free_loopback_port()
    player = subprocess.Popen(
        serving_replay_command(short_log, "silog/echo", port, "--rate", "0.5", "--loop"),
        stderr=subprocess.DEVNULL,
    )
    try:
        echoed = subprocess.run(
            [
                *SILOG,
                "echo",
                "silog/echo/ego/state",
                "--connect",
                f"tcp/127.0.0.1:{port}",
                "--decode",
                "--json",
                "--count",
                "2",
            ],
            capture_output=True,
            text=True,
            timeout=60,
        )
    finally:
        player.send_signal(signal.SIGINT)
        player.wait(timeout=20)
    assert echoed.returncode == 0, echoed.stderr
    lines = [json.loads(line) for line in echoed.stdout.splitlines()]
    assert [line["topic"] for line in lines] == ["/ego/state", "/ego/state"]
    assert lines[0]["message"]["frame_name"].startswith(SEQ)  # decoded, not just bytes


@pytest.mark.parametrize("compression", ["none", "lz4", "zstd"])
def test_reader_order_matches_the_mcap_reader(tmp_path: Path, compression: str) -> None:
    from silog.replay.source import TopicFilter, merged_batches, merged_messages

    convert_wod(
        write_shards(tmp_path / "in", sequence_frames(SEQ, 30), shards=2),
        ConvertOptions(out_dir=tmp_path / "logs", compression=compression),
    )
    log = log_path(tmp_path / "logs", SEQ)  # its clip labels sit in a chunk overlapping others
    ours = [
        (m.log_time, m.channel.topic, m.sequence, m.publish_time, m.data)
        for m in merged_messages([log])
    ]
    with open(log, "rb") as stream:
        theirs = [
            (m.log_time, c.topic, m.sequence, m.publish_time, m.data)
            for _, c, m in make_reader(stream).iter_messages(log_time_order=True)
        ]
    assert ours == theirs
    window = [
        m.log_time for m in merged_messages([log], start_ns=1_000_000_000, end_ns=1_500_000_000)
    ]
    assert window and min(window) == 1_000_000_000 and max(window) == 1_500_000_000
    only = {
        m.channel.topic
        for m in merged_messages([log], topics=TopicFilter(include=re.compile("^/ego/")))
    }
    assert only == {"/ego/state", "/ego/future", "/ego/future_path", "/ego/marker"}
    twice = [(m.log_index, m.log_time) for m in merged_messages([log, log])]
    # Time order across files; at equal times the first file's messages come first.
    assert twice == sorted(twice, key=lambda pair: (pair[1], pair[0]))
    assert len(twice) == 2 * len(ours)
    with open(log, "rb") as stream:  # each message still reads back as the mcap record
        records = [m for _, _, m in make_reader(stream).iter_messages(log_time_order=True)]
    assert [m.message for m in merged_messages([log])] == records
    for paths in ([log], [log, log]):
        runs = list(merged_batches(paths))
        if len(paths) > 1:
            assert len(runs) > 1  # merged runs are cut every few hundred messages
        assert [m for run in runs for m in run] == list(merged_messages(paths))
        # A run never ends inside an instant: the replay reads a burst whole before sending it.
        assert all(a[-1].log_time != b[0].log_time for a, b in itertools.pairwise(runs))


def test_replay_restores_the_interpreter_settings_it_tunes(short_log: Path) -> None:
    import gc

    class FailingSink:
        drops_known = True

        def __init__(self) -> None:
            self.seen = 0

        def sender(self, item: LogMessage) -> Send:
            return self.publish

        def publish(self, item: LogMessage) -> bool:
            self.seen += 1
            assert gc.get_threshold()[0] >= 50_000  # young collections are rarer meanwhile
            if self.seen == 100:
                raise RuntimeError("sink failed")
            return True

    before = (gc.get_threshold(), sys.getswitchinterval(), gc.get_freeze_count())
    sink = FailingSink()
    with pytest.raises(RuntimeError, match="sink failed"):
        replay([short_log], sink, ReplayClock(1000.0), ReplayOptions(rate=1000.0))
    assert sink.seen == 100
    assert (gc.get_threshold(), sys.getswitchinterval(), gc.get_freeze_count()) == before
