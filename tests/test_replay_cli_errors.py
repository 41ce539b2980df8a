"""The replay/record/echo/doctor CLI on bad input and signals: a clear one-line error and a
meaningful exit code, never a traceback or a process left hanging on an open Zenoh session.

Everything runs the real CLI in subprocesses with timeouts, on tcp/127.0.0.1 only; the other
addresses below are inputs that must be refused.
"""

from __future__ import annotations

import json
import shutil
import signal
import struct
import subprocess
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from silog.converters.wod.convert import ConvertOptions, convert_wod, log_path
from silog.replay.zenoh_config import ZenohSettings, free_loopback_port, open_session
from silog.windows import write_windows
from tests.cli_helpers import unwrapped
from tests.replay_helpers import SEQ, SILOG, make_log, messages, serving_replay_command
from tests.wod_builders import sequence_frames, write_shards

TIMEOUT_S = 60  # a CLI that hangs on an open session fails here instead of blocking the suite
EXIT_FAILURE, EXIT_USAGE = 1, 2


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_log(tmp_path_factory.mktemp("log"), 21)  # 2.0 s


def silog(*args: str | Path, timeout: float = TIMEOUT_S) -> subprocess.CompletedProcess:
    return subprocess.run(
        [*SILOG, *map(str, args)], capture_output=True, text=True, timeout=timeout
    )


def loopback() -> str:
    return f"tcp/127.0.0.1:{free_loopback_port()}"


def assert_error(result: subprocess.CompletedProcess, code: int, *phrases: str) -> None:
    """Exit ``code`` with one "error:" message holding ``phrases``, and no traceback."""
    assert result.returncode == code, result.stderr
    assert "Traceback" not in result.stderr, result.stderr
    # rich wraps long lines off a terminal: the message is one line before wrapping.
    text = unwrapped(result.stderr)
    assert text.count("error:") == 1, result.stderr
    message = text[text.index("error:") :]
    for phrase in phrases:
        assert phrase in message, result.stderr


def wait_for_status(session, prefix: str, timeout_s: float = 30.0) -> dict:
    """The replay's control status once its queryable answers (its signal handler is in place
    by then: it is installed before the session opens)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for reply in session.get(f"{prefix}/@control", payload=b'{"cmd": "status"}', timeout=1):
            if reply.ok is not None:
                return json.loads(reply.ok.payload.to_bytes())
        time.sleep(0.1)
    raise AssertionError("the replay never answered on its control queryable")


def interrupted(
    command: list[str], prefix: str, endpoint: str, signum: int = signal.SIGINT
) -> tuple[int, str, str, float]:
    """Start ``command`` (listening on ``endpoint``), signal it once it serves, and return its
    exit code, stdout, stderr and the seconds it took to exit after the signal."""
    player = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    session = open_session(ZenohSettings(connect=[endpoint]))
    try:
        wait_for_status(session, prefix)
        time.sleep(0.3)
        signalled = time.monotonic()
        player.send_signal(signum)
        out, err = player.communicate(timeout=TIMEOUT_S)
        return player.returncode, out, err, time.monotonic() - signalled
    finally:
        session.close()
        if player.poll() is None:
            player.kill()
            player.wait()


# ------------------------------------------------------------------------------- signals
@pytest.mark.parametrize(
    ("extra", "signum"),
    [
        (["--paused"], signal.SIGINT),
        (["--paused"], signal.SIGTERM),
        (["--rate", "0.001"], signal.SIGINT),  # the second message is 100 s away
    ],
    ids=["paused-SIGINT", "paused-SIGTERM", "far-off-message-SIGINT"],
)
def test_a_signal_ends_a_waiting_replay_with_its_report(
    log: Path, extra: list[str], signum: int
) -> None:
    port = free_loopback_port()
    code, out, err, took = interrupted(
        serving_replay_command(log, "silog/sig", port, *extra, "--json"),
        "silog/sig",
        f"tcp/127.0.0.1:{port}",
        signum,
    )
    assert code == 0, err
    assert took < 5.0  # the clock's stop: a waiting replay wakes within 0.1 s
    report = json.loads(out)  # the report, of a replay cut short
    assert report["messages"] < len(messages(log))
    assert (report["messages"] == 0) == ("--paused" in extra)
    assert "warning" not in err  # stopped, not a filter that matched nothing


def test_sigint_ends_the_wait_for_subscribers(log: Path) -> None:
    port = free_loopback_port()
    command = serving_replay_command(log, "silog/sigw", port, "--wait-subscribers", "30")
    code, out, err, took = interrupted([*command, "--json"], "silog/sigw", f"tcp/127.0.0.1:{port}")
    assert code == 0, err
    assert took < 5.0  # not the 30 s of the wait
    assert json.loads(out)["messages"] == 0
    assert "playing anyway" not in err


# --------------------------------------------------------------------------- Zenoh keys
def schemaless_log(path: Path, topics: list[str]) -> Path:
    """A log of one message per topic, on channels without a schema."""
    with open(path, "wb") as stream:
        writer = Writer(stream)
        writer.start()
        for t, topic in enumerate(topics):
            channel = writer.register_channel(topic, "cdr", schema_id=0)
            writer.add_message(channel, log_time=t * 1_000_000, data=b"x", publish_time=0)
        writer.finish()
    return path


@pytest.mark.parametrize(
    ("case", "phrases"),
    [
        ("prefix", ["--key-prefix 'a#b'", "forbidden"]),
        ("wildcard", ["--key-prefix 'a/*'", "wildcards"]),
        ("log name", ["default key prefix 'silog/run$1'", "pass --key-prefix"]),
        ("topic", ["topic '/bad#topic'", "--exclude"]),
    ],
)
def test_a_bad_zenoh_key_is_a_usage_error(
    tmp_path: Path, log: Path, case: str, phrases: list[str]
) -> None:
    args: list[str | Path] = ["--listen", loopback()]
    if case == "prefix":
        args += [log, "--key-prefix", "a#b"]
    elif case == "wildcard":
        args += [log, "--key-prefix", "a/*"]
    elif case == "log name":
        args += [shutil.copy(log, tmp_path / "run$1.mcap")]
    else:
        args += [schemaless_log(tmp_path / "topics.mcap", ["/ok", "/bad#topic"])]
    assert_error(silog("replay", "--publish", "zenoh", *args), EXIT_USAGE, *phrases)


def test_a_bad_topic_can_be_left_out(tmp_path: Path) -> None:
    bad = schemaless_log(tmp_path / "topics.mcap", ["/ok", "/bad#topic"])
    args = ["--publish", "zenoh", "--listen", loopback(), "--exclude", "#", "--json"]
    result = silog("replay", bad, *args)
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout)["messages"] == 1


@pytest.mark.parametrize("command", ["record", "echo"])
def test_a_bad_key_expression_to_subscribe_is_a_usage_error(tmp_path: Path, command: str) -> None:
    extra = ["--out", tmp_path / "r.mcap"] if command == "record" else []
    result = silog(command, "silog/x#/**", "--listen", loopback(), *extra)
    assert_error(result, EXIT_USAGE, "'silog/x#/**'", "not a valid Zenoh key")


def test_record_into_a_missing_folder_is_a_usage_error(tmp_path: Path) -> None:
    out = tmp_path / "missing" / "r.mcap"
    started = time.monotonic()
    result = silog("record", "silog/x/**", "--out", out, "--listen", loopback())
    assert_error(result, EXIT_USAGE, f"there is no folder {out.parent}")
    assert time.monotonic() - started < 15  # refused before subscribing and waiting
    assert not out.parent.exists()


# ------------------------------------------------------------------- ranges, logs, windows
@pytest.mark.parametrize(
    ("args", "phrase"),
    [
        (["--start", "100"], "past the end"),
        (["--start", "1", "--end", "0.5"], "before --start"),
        (["--rate", "nan"], "rate must be in"),
        (["--rate", "inf"], "or max"),
        (["--start", "inf"], "not a finite number"),
    ],
)
def test_a_range_that_cannot_play_is_a_usage_error(log: Path, args: list[str], phrase: str) -> None:
    result = silog("replay", log, "--publish", "zenoh", "--listen", loopback(), *args)
    assert result.returncode == EXIT_USAGE, result.stderr
    assert "Traceback" not in result.stderr and phrase in unwrapped(result.stderr)


def test_rate_max_plays_every_message_unpaced(log: Path) -> None:
    paced = json.loads(silog("replay", log, "--rate", "1000", "--json").stdout)
    result = silog("replay", log, "--rate", "max", "--json")
    assert result.returncode == 0, result.stderr
    unpaced = json.loads(result.stdout)
    assert unpaced["messages"] == paced["messages"] > 0 and unpaced["bytes"] == paced["bytes"]
    assert "xmax" in result.stderr  # the clock played unpaced, not at some finite rate


def test_start_with_windows_is_a_usage_error(tmp_path: Path, log: Path) -> None:
    windows = tmp_path / "w.jsonl"
    write_windows(windows, [{"log": str(log), "t_start": 0, "t_end": 1}])
    result = silog("replay", log, "--windows", windows, "--start", "0.5")
    assert_error(result, EXIT_USAGE, "--start/--end do not apply to --windows")


@pytest.mark.parametrize("target", ["missing", "not MCAP"])
def test_windows_on_other_logs_only_are_a_usage_error(
    tmp_path: Path, log: Path, target: str
) -> None:
    named = tmp_path / ("gone.mcap" if target == "missing" else "notes.txt")
    if target == "not MCAP":
        named.write_text("not a log\n")
    windows = tmp_path / "w.jsonl"
    write_windows(windows, [{"log": str(named), "t_start": 0, "t_end": 1}])
    result = silog(
        "replay", log, "--windows", windows, "--publish", "zenoh", "--listen", loopback()
    )
    assert_error(result, EXIT_USAGE, "none of its 1 windows is on the given logs", named.name)


def test_only_the_windows_on_the_given_logs_play(tmp_path: Path, log: Path) -> None:
    other = tmp_path / "other.mcap"
    shutil.copy(log, other)
    windows = tmp_path / "w.jsonl"
    write_windows(
        windows, [{"log": str(path), "t_start": 0.0, "t_end": 0.5} for path in (log, other, other)]
    )
    alone = silog("replay", log, "--windows", windows, "--rate", "1000", "--json")
    assert alone.returncode == 0, alone.stderr
    assert "playing the 1 of 3 windows" in alone.stderr
    both = silog("replay", log, other, "--windows", windows, "--rate", "1000", "--json")
    assert both.returncode == 0, both.stderr
    # The two windows on `other` are one after merging: twice the messages of `log` alone.
    assert json.loads(both.stdout)["messages"] == 2 * json.loads(alone.stdout)["messages"] > 0


def corrupt_chunk_log(tmp: Path) -> Path:
    """A zstd log whose summary is intact but whose largest chunk does not decompress: only the
    replay itself finds out, with the session open."""
    convert_wod(
        write_shards(tmp / "in", sequence_frames(SEQ, 21), shards=2),
        ConvertOptions(out_dir=tmp / "logs", compression="zstd"),
    )
    path = log_path(tmp / "logs", SEQ)
    with open(path, "rb") as stream:
        chunks = make_reader(stream).get_summary().chunk_indexes
    chunk = max(chunks, key=lambda c: c.chunk_length)
    assert chunk.compression == "zstd"
    # opcode, record length, start, end, uncompressed size, crc, "zstd", records length
    data_at = chunk.chunk_start_offset + 1 + 8 + 8 + 8 + 8 + 4 + (4 + 4) + 8
    data = bytearray(path.read_bytes())
    data[data_at : data_at + 16] = bytes(16)  # the zstd frame's magic and header
    # The data section's CRC is left out (0), as writers may: it would give the damage away
    # before the replay starts. DataEnd's CRC is the last 4 bytes before the summary.
    (summary_start,) = struct.unpack_from("<Q", data, len(data) - 8 - 29 + 9)
    data[summary_start - 4 : summary_start] = bytes(4)
    path.write_bytes(bytes(data))
    return path


@pytest.mark.parametrize("damage", ["truncated", "corrupt chunk"])
def test_a_damaged_log_is_a_clear_error(tmp_path: Path, log: Path, damage: str) -> None:
    if damage == "truncated":
        damaged = tmp_path / "truncated.mcap"
        damaged.write_bytes(log.read_bytes()[: log.stat().st_size // 2])
        phrase = "cut short at byte"  # without --strict: a warning, what was recovered, exit 3
    else:
        damaged = corrupt_chunk_log(tmp_path)
        phrase = "the log is corrupt"
    args = ("--publish", "zenoh", "--listen", loopback(), "--rate", "100", "--strict")
    result = silog("replay", damaged, *args)
    assert_error(result, EXIT_FAILURE, phrase)


def test_a_planner_that_cannot_load_closes_the_session(tmp_path: Path, log: Path) -> None:
    """fail() inside the planning sink, after the session opened: the process still ends."""
    checkpoint = tmp_path / "garbage.pt"
    checkpoint.write_text("not a checkpoint")
    args = ["--publish", "zenoh", "--listen", loopback(), "--device", "cpu"]
    result = silog("replay", log, *args, "--plan", "--checkpoint", checkpoint)
    assert_error(result, EXIT_FAILURE, "not a planner checkpoint")


def test_a_replay_that_plays_nothing_warns(log: Path) -> None:
    result = silog("replay", log, "--topics", "^/no/such/topic$", "--json")
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout)["messages"] == 0
    assert "warning: no message played" in unwrapped(result.stderr)


# ------------------------------------------------------------------------- Zenoh configs
def test_an_empty_config_file_with_listen_on_loopback_replays(tmp_path: Path, log: Path) -> None:
    config = tmp_path / "zenoh.json5"
    config.write_text("{}")
    args = ["--zenoh-config", config, "--listen", loopback(), "--rate", "100", "--json"]
    result = silog("replay", log, "--publish", "zenoh", *args)
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout)["messages"] == len(messages(log))


def test_a_config_file_left_at_zenohs_default_listen_is_refused(tmp_path: Path, log: Path) -> None:
    config = tmp_path / "zenoh.json5"
    config.write_text("{}")
    result = silog("replay", log, "--publish", "zenoh", "--zenoh-config", config)
    assert_error(result, EXIT_USAGE, "does not set listen/endpoints", "--listen tcp/127.0.0.1")


def test_a_config_file_listening_on_every_interface_is_refused(tmp_path: Path, log: Path) -> None:
    config = tmp_path / "zenoh.json5"
    config.write_text('{listen: {endpoints: ["tcp/0.0.0.0:7447"]}}')  # refused
    result = silog("replay", log, "--publish", "zenoh", "--zenoh-config", config)
    assert_error(result, EXIT_USAGE, "tcp/0.0.0.0:7447", "not on loopback")
    doctor = silog("zenoh", "doctor", "--zenoh-config", config)
    assert_error(doctor, EXIT_USAGE, "tcp/0.0.0.0:7447", "not on loopback")
    assert doctor.stdout == ""


def test_a_config_file_zenoh_cannot_read_is_a_usage_error(tmp_path: Path) -> None:
    config = tmp_path / "zenoh.json5"
    config.write_text("{nonsense")
    result = silog("zenoh", "doctor", "--zenoh-config", config)
    assert_error(result, EXIT_USAGE, str(config), "not a Zenoh config")
    assert ".rs:" not in result.stderr  # no Rust source locations


def test_doctor_refuses_a_non_loopback_listen_without_opening_anything() -> None:
    started = time.monotonic()
    result = silog("zenoh", "doctor", "--listen", "tcp/8.8.8.8:7447")  # refused
    assert_error(result, EXIT_USAGE, "tcp/8.8.8.8:7447", "not on loopback")
    assert result.stdout == ""  # no settings, no self-check
    assert time.monotonic() - started < 15


def test_doctor_reports_the_config_it_would_open(tmp_path: Path) -> None:
    listen, connect = loopback(), loopback()
    config = tmp_path / "zenoh.json5"
    config.write_text(json.dumps({"connect": {"endpoints": [connect]}}))
    result = silog("zenoh", "doctor", "--zenoh-config", config, "--listen", listen, "--json")
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    effective = report["effective"]
    assert effective["listen/endpoints"] == [listen]
    assert effective["connect/endpoints"] == [connect]  # the file's, read back
    assert effective["scouting/multicast/enabled"] is False
    assert effective["scouting/gossip/enabled"] is False
    assert effective["mode"] == "peer"
    assert effective["transport/shared_memory/enabled"] is False
    assert report["self_check"]["ok"]


def test_shared_memory_is_opt_in_whatever_a_config_file_says(tmp_path: Path) -> None:
    config = tmp_path / "zenoh.json5"
    config.write_text(
        json.dumps(
            {
                "listen": {"endpoints": [loopback()]},
                "transport": {"shared_memory": {"enabled": True}},
            }
        )
    )
    for extra, enabled in (((), False), (("--shared-memory",), True)):
        result = silog("zenoh", "doctor", "--zenoh-config", config, "--json", *extra)
        assert result.returncode == 0, result.stderr
        report = json.loads(result.stdout)
        assert report["effective"]["transport/shared_memory/enabled"] is enabled
        assert report["self_check"]["ok"]
