"""What the replay tests share: the CLI as a subprocess, a converted log, recorder and replay
command lines, a log's messages read back, the control queryable, and waiting for a condition."""

from __future__ import annotations

import json
import struct
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import zenoh
from mcap.reader import make_reader
from mcap.records import ChunkIndex
from mcap.writer import CompressionType, Writer

from silog.converters.wod.convert import ConvertOptions, convert_wod, log_path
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


def rewrite_in_chunks(
    log: Path, out: Path, chunk_size: int, compression: CompressionType = CompressionType.NONE
) -> Path:
    """``log``'s messages in file order into ``out`` with chunks of ``chunk_size`` bytes: the
    clip labels, which the converter writes last, then overlap many chunks in time."""
    with open(log, "rb") as source, open(out, "wb") as stream:
        writer = Writer(stream, chunk_size=chunk_size, compression=compression)
        writer.start()
        schema_ids: dict[int, int] = {}
        channel_ids: dict[int, int] = {}
        for schema, channel, message in make_reader(source).iter_messages(log_time_order=False):
            if channel.id not in channel_ids:
                if schema.id not in schema_ids:
                    schema_ids[schema.id] = writer.register_schema(
                        schema.name, schema.encoding, schema.data
                    )
                channel_ids[channel.id] = writer.register_channel(
                    channel.topic, channel.message_encoding, schema_ids[schema.id]
                )
            writer.add_message(
                channel_ids[channel.id],
                message.log_time,
                message.data,
                message.publish_time,
                message.sequence,
            )
        writer.finish()
    return out


def uncompressed_records(data: bytes, chunk: ChunkIndex) -> tuple[int, int]:
    """Where the records of an uncompressed ``chunk`` lie in the log's bytes ``data``: past
    the chunk record's opcode and length, its start, end, size and CRC, then its (empty)
    compression name and the records' length."""
    head = chunk.chunk_start_offset + 1 + 8 + 8 + 8 + 8 + 4
    (name_length,) = struct.unpack_from("<I", data, head)
    assert name_length == 0, "a compressed chunk"
    (length,) = struct.unpack_from("<Q", data, head + 4)
    start = head + 4 + 8
    return start, start + length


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
