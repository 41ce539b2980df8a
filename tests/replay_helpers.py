"""What the replay tests share: the CLI as a subprocess, a converted log, recorder and replay
command lines, a log's messages read back, the control queryable, and waiting for a condition."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import zenoh
from mcap.reader import make_reader

from converters.wod.convert import ConvertOptions, convert_wod, log_path
from silog.replay.zenoh_config import free_loopback_port
from tests.wod_builders import sequence_frames, write_shards

SILOG = [sys.executable, "-m", "silog"]
SEQ = "e" * 32


def make_log(tmp: Path, frames: int) -> Path:
    convert_wod(
        write_shards(tmp / "in", sequence_frames(SEQ, frames), shards=2),
        ConvertOptions(out_dir=tmp / "logs"),
    )
    return log_path(tmp / "logs", SEQ)


def start_recorder(prefix: str, out: Path, port: int, *extra: str) -> subprocess.Popen:
    """`silog record` listening on ``port``, given time to come up before the replay connects."""
    recorder = subprocess.Popen(
        [
            *SILOG,
            "record",
            f"{prefix}/**",
            "--out",
            str(out),
            "--listen",
            f"tcp/127.0.0.1:{port}",
            *extra,
        ],
        stderr=subprocess.PIPE,
        text=True,
    )
    time.sleep(0.5)
    return recorder


def replay_into_recorder(
    log: Path, prefix: str, out: Path, *replay_args: str, recorder_args: tuple[str, ...] = ()
) -> subprocess.CompletedProcess:
    """`silog replay` of ``log`` into `silog record` writing ``out`` in another process (which
    stops after 2 s of silence); both must succeed."""
    port = free_loopback_port()
    recorder = start_recorder(prefix, out, port, "--idle", "2", *recorder_args)
    played = subprocess.run(
        replay_command(log, prefix, port, *replay_args),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert played.returncode == 0, played.stderr
    assert recorder.wait(timeout=60) == 0, recorder.stderr.read()
    return played


def serving_replay_command(log: Path, prefix: str, port: int, *extra: str) -> list[str]:
    """`silog replay` listening on ``port`` for controllers and late subscribers."""
    return _publishing(log, prefix, "--listen", f"tcp/127.0.0.1:{port}", *extra)


def replay_command(log: Path, prefix: str, port: int, *extra: str) -> list[str]:
    """`silog replay` connecting to a recorder on ``port`` and waiting for it."""
    connect = ("--connect", f"tcp/127.0.0.1:{port}", "--wait-subscribers", "10")
    return _publishing(log, prefix, *connect, *extra)


def _publishing(log: Path, prefix: str, *args: str) -> list[str]:
    return [*SILOG, "replay", str(log), "--publish", "zenoh", "--key-prefix", prefix, *args]


def messages(path: Path) -> list[tuple[str, int, int, bytes]]:
    with open(path, "rb") as stream:
        return [
            (c.topic, m.log_time, m.sequence, m.data)
            for _, c, m in make_reader(stream).iter_messages(log_time_order=True)
        ]


def control(
    session: zenoh.Session, command: object, prefix: str = "silog/ctl"
) -> tuple[bool, dict]:
    payload = command if isinstance(command, bytes) else json.dumps(command).encode()
    for reply in session.get(f"{prefix}/@control", payload=payload, timeout=5.0):
        if reply.ok is not None:
            return True, json.loads(reply.ok.payload.to_bytes())
        return False, json.loads(reply.err.payload.to_bytes())
    raise AssertionError("no reply from the control queryable")


def wait_for(check: Callable[[], bool], what: str, timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not check():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.05)
