"""Replay benchmark: `silog replay --publish zenoh` to a subscriber in another process, side by
side with a bare Zenoh put loop of the same payloads in the same run, and its schedule error.

    .venv/bin/python bench/replay.py [--small-frames 999] [--real-frames 200] [--repeats 3]
                                       [--shared-cores] [--whole-frames 100] [--whole-only]
                                       [--json FILE]

First, whole processes: `silog replay --rate max --publish zenoh` against bench/plain_replay.py
(the mcap library's reader and a reliable, BLOCK put per message, what a user would run
instead), each from start to exit, on the small-message log and on one real-size sequence
(--whole-frames, not repeated), with the ratio (target >= 0.9); --json writes these rows;
--whole-only stops there. Then the rest.

Prints, for a log of many small messages with default-size synthetic images and for one with
real-size images (~2 MB a frame, like WOD-E2E), each repeated back to back (--small-copies,
--real-copies) so that a run lasts long enough to measure, the throughput (msgs/s, MB/s) a
subscriber process receives from `silog replay --rate max`, from the in-process `replay()` +
`ZenohSink`, from a bare loop of `put`s (BLOCK, reliable) of exactly the same payloads in the
same order to the same keys, from the same loop with the replay's attachments, and from a loop
that only reads the log and puts (the floor of any replay that reads while it publishes); then
the lag (actual publish - scheduled) of a 30 s replay at rate 1.0, to a subscriber, with
`--publish none`, and for a bare loop putting the same preloaded messages on the same schedule
(the floor). Zenoh's shared memory is off, as silog's default, except in two runs that show
what `--shared-memory` buys: the bare loop and `silog replay` with it on at both ends.
Everything runs on loopback (tcp/127.0.0.1, no scouting). The max-rate runs keep
the publishing side on core 0 and the subscriber on the other cores (--shared-cores: anywhere).
Targets (issue): replay >= 0.8x the bare put loop; lag p99 < 2 ms at rate 1.0.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import os
import shutil
import statistics
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import zenoh  # noqa: E402
from _cache import cached_folder  # noqa: E402

from silog.converters.wod.convert import ConvertOptions, convert_wod  # noqa: E402
from silog.log_reader import read_summary  # noqa: E402
from silog.logformat.log_writer import LogWriter  # noqa: E402
from silog.replay.chunk_records import NATIVE  # noqa: E402
from silog.replay.clock import SPIN_NS, UNPACED, ReplayClock  # noqa: E402
from silog.replay.player import ReplayOptions, realtime_interpreter, replay  # noqa: E402
from silog.replay.source import merged_messages, time_range  # noqa: E402
from silog.replay.timing import TimingReport  # noqa: E402
from silog.replay.zenoh_config import (  # noqa: E402
    ZenohSettings,
    free_loopback_port,
    open_session,
)
from silog.replay.zenoh_sink import (  # noqa: E402
    ZenohSink,
    attachment,
    attachment_template,
    topic_key,
    wait_matching,
)
from silog.synth import SynthConfig, generate_wod_split  # noqa: E402

PREFIX = "silog/bench"
SENSOR_NOISE = 12.0  # makes synthetic JPEGs as large as real WOD-E2E frames (see bench/convert)
RATE_TARGET = 0.8
LAG_P99_TARGET_MS = 2.0
WHOLE_TARGET = 0.9  # silog replay's whole process against the plain script's (issue 20)

# The subscriber process: counts the messages and payload bytes under a key expression and
# prints JSON once it has the expected count (or after `idle` seconds without a message), with
# the CPU time the process (Zenoh's threads included) spent from the first message on.
_SUBSCRIBER = (
    "import json, sys, threading, time\n"
    "sys.path.insert(0, sys.argv[1])\n"
    "from silog.replay.zenoh_config import ZenohSettings, open_session\n"
    "endpoint, key, expected, idle = sys.argv[2], sys.argv[3], int(sys.argv[4]), "
    "float(sys.argv[5])\n"
    "shared_memory = sys.argv[6] == 'shm'\n"
    "s = {'n': 0, 'bytes': 0, 'first': None, 'last': None}\n"
    "lock, done = threading.Lock(), threading.Event()\n"
    "def on_sample(sample):\n"
    "    now = time.monotonic()\n"
    "    with lock:\n"
    "        if s['first'] is None:\n"
    "            s['first'], s['cpu_first'] = now, time.process_time()\n"
    "        s['n'] += 1\n"
    "        s['bytes'] += len(sample.payload)\n"
    "        s['last'] = now\n"
    "        if s['n'] >= expected:\n"
    "            done.set()\n"
    "session = open_session(ZenohSettings(listen=[endpoint], shared_memory=shared_memory))\n"
    "subscriber = session.declare_subscriber(key, on_sample)\n"
    "print('ready', flush=True)\n"
    "started = time.monotonic()\n"
    "while not done.wait(0.05):\n"
    "    last = s['last']\n"
    "    if last is None and time.monotonic() - started > 120:\n"
    "        break\n"
    "    if last is not None and time.monotonic() - last > idle:\n"
    "        break\n"
    "with lock:\n"
    "    result = dict(s)\n"
    "result['cpu_s'] = time.process_time() - (result.pop('cpu_first', None) or 0.0)\n"
    "subscriber.undeclare()\n"
    "session.close()\n"
    "print(json.dumps(result), flush=True)\n"
)


class Subscriber:
    """The receiving process; listens on a fresh loopback port that publishers connect to.
    Runs on the cores in ``cores`` (all of them unless cores_apart says otherwise)."""

    cores: set[int] | None = None

    # Silence long enough that a run the machine stalls for a few seconds is not cut short
    # and its unread messages counted as lost.
    def __init__(self, expected: int, idle_s: float = 10.0, shared_memory: bool = False) -> None:
        self.endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
        cores = self.cores
        self.process = subprocess.Popen(
            [
                sys.executable,
                "-c",
                _SUBSCRIBER,
                str(ROOT),
                self.endpoint,
                f"{PREFIX}/**",
                str(expected),
                str(idle_s),
                "shm" if shared_memory else "tcp",
            ],
            stdout=subprocess.PIPE,
            text=True,
            preexec_fn=None if cores is None else lambda: os.sched_setaffinity(0, cores),
        )
        assert self.process.stdout is not None
        if self.process.stdout.readline().strip() != "ready":
            raise SystemExit("the subscriber process did not start")

    def result(self) -> dict:
        out, _ = self.process.communicate(timeout=180)
        if self.process.returncode != 0:
            raise SystemExit(f"the subscriber process failed ({self.process.returncode})")
        got = json.loads(out.strip().splitlines()[-1])
        span = (got["last"] - got["first"]) if got["n"] > 1 else 0.0
        got["span_s"] = span
        # From the first message's arrival to the last's: n - 1 intervals.
        got["msgs_per_s"] = (got["n"] - 1) / span if span else 0.0
        got["mb_per_s"] = got["bytes"] * (got["n"] - 1) / got["n"] / 1e6 / span if span else 0.0
        return got


@contextlib.contextmanager
def cores_apart(apart: bool) -> Iterator[str]:
    """With ``apart`` (and two cores or more), the publishing side (this process and the
    replays it starts) on core 0 and subscribers on the others, so that neither takes time
    from the other's core: on two cores, sharing them made the ratios swing by a third from one
    run to the next. Yields how the cores are used, for the table."""
    everything = os.sched_getaffinity(0)
    if not apart or len(everything) < 2:
        yield shared_cores()
        return
    publisher = {min(everything)}
    os.sched_setaffinity(0, publisher)
    Subscriber.cores = everything - publisher
    try:
        yield (
            f"publisher and its Zenoh threads on core {min(everything)}, the subscriber on "
            f"{', '.join(map(str, sorted(everything - publisher)))}"
        )
    finally:
        os.sched_setaffinity(0, everything)
        Subscriber.cores = None


def shared_cores() -> str:
    """How the cores are used when nothing is pinned, for the tables."""
    cores = len(os.sched_getaffinity(0))
    return f"{cores} cores, shared by publisher, subscriber and Zenoh's threads"


# ------------------------------------------------------------------------------------ data
def make_log(work: Path, name: str, frames: int, size: tuple[int, int], noise: float) -> Path:
    def build(folder: Path) -> None:
        generate_wod_split(
            SynthConfig(
                out_dir=folder / "shards",
                split="val",
                sequences=1,
                seed=7,
                shards=1,
                image_size=size,
                frames_per_sequence=frames,
                sensor_noise=noise,
            )
        )
        convert_wod(
            sorted((folder / "shards").glob("*.tfrecord-*")), ConvertOptions(out_dir=folder)
        )
        shutil.rmtree(folder / "shards")

    folder = cached_folder(work / f"{name}_{frames}f_{size[0]}x{size[1]}_noise{noise:g}", build)
    (log,) = folder.glob("*.mcap")
    return log


def repeated_log(log: Path, copies: int) -> Path:
    """``log`` played ``copies`` times back to back as one log (the synthetic sequences stop
    at 999 frames, and a run of a tenth of a second measures the machine's noise more than the
    replay): each copy's times are shifted past the one before, sequences go on counting."""

    def build(folder: Path) -> None:
        first, last = time_range([log])
        shift = last - first + 100_000_000  # one frame period after the last message
        summary = read_summary(log)
        counts = summary.statistics.channel_message_counts
        with LogWriter(folder / log.name) as out:
            for copy in range(copies):
                for item in merged_messages([log]):
                    message = item.message
                    shifted = dataclasses.replace(
                        message,
                        log_time=message.log_time + copy * shift,
                        publish_time=message.publish_time + copy * shift,
                        sequence=message.sequence + copy * counts[item.channel.id],
                    )
                    out.copy_message(item.schema, item.channel, shifted)

    folder = cached_folder(log.parent.with_name(f"{log.parent.name}_x{copies}"), build)
    (repeated,) = folder.glob("*.mcap")
    return repeated


def sendings(log: Path, end_s: float | None = None) -> list[tuple[str, bytes, bytes, int]]:
    """(key, payload, attachment, log time) of every message the replay sends, in order."""
    first, last = time_range([log])
    end = last if end_s is None else first + round(end_s * 1e9)
    return [
        (topic_key(PREFIX, item.channel.topic), item.data, attachment(item), item.log_time)
        for item in merged_messages([log], start_ns=first, end_ns=end)
    ]


# ----------------------------------------------------------------------------- the runs
def reliable_publishers(session: zenoh.Session, keys: list[str]) -> dict[str, zenoh.Publisher]:
    """One publisher per key as the replay declares them (BLOCK, reliable), matched."""
    publishers = {
        key: session.declare_publisher(
            key,
            congestion_control=zenoh.CongestionControl.BLOCK,
            reliability=zenoh.Reliability.RELIABLE,
        )
        for key in dict.fromkeys(keys)
    }
    if not wait_matching(list(publishers.values()), 10.0):
        raise SystemExit("no subscriber matched the bare publishers")
    return publishers


@contextlib.contextmanager
def to_subscriber(
    expected: int, shared_memory: bool = False
) -> Iterator[tuple[zenoh.Session, dict]]:
    """A session connected to a fresh subscriber process that waits for ``expected``
    messages, and the run's row: the subscriber's figures go in once the block has sent them
    all, then the session closes. Both ends use Zenoh's shared memory with ``shared_memory``."""
    subscriber = Subscriber(expected, shared_memory=shared_memory)
    session = open_session(
        ZenohSettings(connect=[subscriber.endpoint], shared_memory=shared_memory)
    )
    got: dict = {}
    try:
        yield session, got
        got.update(subscriber.result())
    finally:
        session.close()


@contextlib.contextmanager
def publisher_time(got: dict) -> Iterator[None]:
    """The block's wall and CPU time (this process, Zenoh's threads included) into ``got``,
    run with the replay's interpreter settings."""
    with realtime_interpreter():
        started, cpu = time.monotonic(), time.process_time()
        yield
        got["publisher_s"] = time.monotonic() - started
        got["publisher_cpu_s"] = time.process_time() - cpu


def bare_loop(
    items: list[tuple[str, bytes, bytes, int]], *, attached: bool, shared_memory: bool = False
) -> dict:
    """Declared publishers, then nothing but put() of the stored bytes (and, when
    ``attached``, the replay's attachments: the same samples the replay sends)."""
    with to_subscriber(len(items), shared_memory) as (session, got):
        publishers = reliable_publishers(session, [key for key, _, _, _ in items])
        with publisher_time(got):
            if attached:
                for key, data, meta, _ in items:
                    publishers[key].put(data, attachment=meta)
            else:
                for key, data, _, _ in items:
                    publishers[key].put(data)
    return got


def read_put_loop(log: Path, keys: list[str]) -> dict:
    """The floor of any replay that reads the log while it publishes: merged_messages and a
    put with the attachment per message, nothing else (no clock, no bookkeeping, no
    checksums)."""
    routes: dict[int, tuple] = {}
    with to_subscriber(len(keys)) as (session, got):  # a key per message, in order
        publishers = reliable_publishers(session, keys)
        with publisher_time(got):
            for item in merged_messages([log], check_crc=False):
                route = routes.get(item.channel.id)
                if route is None:
                    route = routes[item.channel.id] = (
                        publishers[topic_key(PREFIX, item.channel.topic)].put,
                        attachment_template(item.schema),
                    )
                route[0](item.data, attachment=route[1] % (item.log_time, item.sequence))
    return got


def bare_schedule(log: Path, seconds: float) -> dict:
    """The floor for the schedule error: the replay's keys, payloads and attachments loaded
    beforehand, put at rate 1.0 on the same clock rule (sleep, then spin the last 0.3 ms),
    with the lag measured as the replay measures it (a message's includes the puts before it
    at the same log time)."""
    items = sendings(log, seconds)
    report = TimingReport()
    first = items[0][3]
    with to_subscriber(len(items)) as (session, got):
        publishers = reliable_publishers(session, [key for key, _, _, _ in items])
        with realtime_interpreter():
            wall0 = time.monotonic_ns()
            for key, data, meta, log_time in items:
                due = wall0 + (log_time - first)
                remaining = due - time.monotonic_ns()
                if remaining > SPIN_NS:
                    time.sleep((remaining - SPIN_NS) / 1e9)
                while time.monotonic_ns() < due:
                    pass
                before = time.monotonic_ns()
                publishers[key].put(data, attachment=meta)
                # The replay's own statistics, so the rows compare like for like.
                put_ns = time.monotonic_ns() - before
                report.record(key, before - due, put_ns, len(data), dropped=False)
    got["report"] = {**report.to_json(), "topics": {}}  # keys, not topics: no per-topic rows
    return got


def replay_in_process(log: Path, rate: float, expected: int) -> dict:
    """`replay()` + `ZenohSink` in this process, publishers declared and matched first."""
    clock = ReplayClock(rate)
    first, _ = time_range([log])
    summary = read_summary(log)
    with to_subscriber(expected) as (session, got):
        sink = ZenohSink(session, PREFIX, clock, start_ns=first)  # closed with the session
        for channel in summary.channels.values():
            sink.declare(
                channel.topic, summary.schemas.get(channel.schema_id), channel.message_encoding
            )
        sink.wait_for_subscribers(10.0)
        with publisher_time(got):
            timing = replay([log], sink, clock, ReplayOptions(rate=rate))
    got["report"] = timing.to_json()
    return got


def replay_cli(
    log: Path, rate: float | str, expected: int, *extra: str, publish: bool = True
) -> dict:
    """`silog replay` as a user runs it (progress bar and all), to a subscriber process (with
    shared memory when ``extra`` asks for it)."""
    command = [sys.executable, "-m", "silog", "replay", str(log), "--rate", str(rate), "--json"]
    subscriber = None
    if publish:
        subscriber = Subscriber(expected, shared_memory="--shared-memory" in extra)
        command += [
            "--publish",
            "zenoh",
            "--key-prefix",
            PREFIX,
            "--connect",
            subscriber.endpoint,
            "--wait-subscribers",
            "10",
        ]
    else:
        command += ["--publish", "none"]
    started = time.monotonic()
    played = subprocess.run(
        [*command, *extra],
        cwd=ROOT,
        stdin=subprocess.DEVNULL,
        capture_output=True,
        text=True,
        timeout=180,
    )
    process_s = time.monotonic() - started
    if played.returncode != 0:
        raise SystemExit(f"silog replay failed: {played.stderr[-2000:]}")
    report = json.loads(played.stdout)
    got = subscriber.result() if subscriber else {}
    got["publisher_s"] = report["wall_s"]
    got["process_s"] = process_s
    got["report"] = report
    return got


def plain_script(log: Path, expected: int) -> dict:
    """bench/plain_replay.py (the mcap reader and a put per message) as its own process, to a
    subscriber process; process_s: its whole run, start-up and session close included."""
    subscriber = Subscriber(expected)
    listen = f"tcp/127.0.0.1:{free_loopback_port()}"
    script = ROOT / "bench" / "plain_replay.py"
    command = [sys.executable, str(script), str(log), subscriber.endpoint, listen, PREFIX]
    started = time.monotonic()
    played = subprocess.run(
        command, stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=180
    )
    process_s = time.monotonic() - started
    if played.returncode != 0:
        raise SystemExit(f"the plain script failed: {played.stderr[-2000:]}")
    got = subscriber.result()
    got["process_s"] = process_s
    return got


def whole_process_rows(cases: list[tuple[str, Path]], repeats: int) -> list[dict]:
    """Per case, `silog replay --rate max --publish zenoh` and the plain script as whole
    processes, alternated ``repeats`` times: the median process times and the ratio of the
    paired runs (the script's time over the replay's: 1.0 is as fast, the target 0.9)."""
    rows = []
    for label, log in cases:
        expected = len(sendings(log))
        print(f"\nwhole process, {label}: {log.name}, {expected} messages", flush=True)
        plain_runs, silog_runs = [], []
        for _ in range(repeats):
            plain_runs.append(plain_script(log, expected))
            silog_runs.append(replay_cli(log, "max", expected))
        for name, group in (("plain", plain_runs), ("silog", silog_runs)):
            for run in group:
                if run["n"] != expected:
                    print(f"  [{name}] subscriber got {run['n']} of {expected} messages!")
        ratio = statistics.median(
            p["process_s"] / r["process_s"] for p, r in zip(plain_runs, silog_runs, strict=True)
        )
        rows.append(
            {
                "case": label,
                "log": log.name,
                "messages": expected,
                "mb": round(sum(run["bytes"] for run in plain_runs[:1]) / 1e6, 1),
                "plain_s": [round(run["process_s"], 3) for run in plain_runs],
                "silog_s": [round(run["process_s"], 3) for run in silog_runs],
                "silog_loop_s": [round(run["publisher_s"], 3) for run in silog_runs],
                "received": {
                    "plain": [run["n"] for run in plain_runs],
                    "silog": [run["n"] for run in silog_runs],
                },
                "ratio": round(ratio, 3),
            }
        )
    return rows


def print_whole_process(rows: list[dict], cores_used: str) -> None:
    print(
        f"\nwhole process, max rate, to a subscriber process (median of paired runs), "
        f"target >= {WHOLE_TARGET}"
    )
    print(f"{'':34}{'msgs':>7}{'MB':>8}{'plain s':>9}{'silog s':>9}{'loop s':>8}{'ratio':>7}")
    for row in rows:
        print(
            f"  {row['case']:32}{row['messages']:7d}{row['mb']:8.1f}"
            f"{statistics.median(row['plain_s']):9.3f}{statistics.median(row['silog_s']):9.3f}"
            f"{statistics.median(row['silog_loop_s']):8.3f}{row['ratio']:7.2f}"
            f"  {met(row['ratio'] >= WHOLE_TARGET)}"
        )
    print(
        "(plain s: bench/plain_replay.py, the mcap reader and a reliable BLOCK put per message;\n"
        " silog s: `silog replay --rate max --publish zenoh`; both from process start to exit,\n"
        " subscriber matched first in both; loop s: the replay's own wall_s; ratio: plain s over\n"
        f" silog s of the same repeat, the median; {cores_used})"
    )


def read_only(log: Path) -> dict:
    """Only the replay's reading (merged_messages, no checksums), no clock, no publish."""
    n = size = 0
    with realtime_interpreter():
        started = time.monotonic()
        for item in merged_messages([log], check_crc=False):
            n += 1
            size += len(item.data)
        seconds = time.monotonic() - started
    return timed_row(n, size, seconds)


def copy_only(log: Path, messages: int) -> dict:
    """The file's bytes copied out of the page cache in 4 MB reads into one buffer: the copy
    any reader makes, and nothing else (as msgs/s, the log's message count over that time)."""
    buffer = bytearray(4 << 20)
    size = 0
    with open(log, "rb", buffering=0) as stream:
        started = time.monotonic()
        while read := stream.readinto(buffer):
            size += read
        seconds = time.monotonic() - started
    return timed_row(messages, size, seconds)


def timed_row(messages: int, size: int, seconds: float) -> dict:
    """A row timed in this process, in the subscriber's terms."""
    return {
        "n": messages,
        "bytes": size,
        "msgs_per_s": messages / seconds,
        "mb_per_s": size / 1e6 / seconds,
        "publisher_s": seconds,
    }


def median_run(runs: list[dict], key: str) -> dict:
    """The run with the median ``key`` (so its other figures stay consistent)."""
    ordered = sorted(runs, key=lambda r: r[key])
    return ordered[len(ordered) // 2]


def paired_ratio(runs: list[dict], against: list[dict]) -> float:
    """The median over repeats of each run's rate against the ``against`` run of the same
    repeat, measured seconds before it: the machine's speed drifts by a quarter over minutes
    here (other tenants), which a ratio of two medians of runs far apart takes for the
    replay's."""
    return statistics.median(
        run["msgs_per_s"] / base["msgs_per_s"] for run, base in zip(runs, against, strict=True)
    )


def cpu_per_message(run: dict, key: str) -> str:
    """A run's CPU seconds under ``key`` as microseconds a message, or "-" if not measured."""
    seconds = run.get(key)
    return f"{seconds / run['n'] * 1e6:8.2f}" if seconds is not None and run["n"] else f"{'-':>8}"


def met(ok: bool) -> str:
    return "met" if ok else "MISSED"


def throughput_rows(cases: list[tuple[str, Path]], repeats: int) -> list[tuple]:
    """Every max-rate run of each case, ``repeats`` times interleaved: per case and run kind,
    (case, the kind's median run, its paired ratio to the bare loop and to the attached
    loop, kind)."""
    rows = []
    for label, log in cases:
        items = sendings(log)
        keys = [key for key, _, _, _ in items]
        total_bytes = sum(len(d) for _, d, _, _ in items)
        total_mb = total_bytes / 1e6
        print(
            f"\n{label}: {log.name}, {len(items)} messages, {total_mb:.1f} MB, "
            f"{len(set(keys))} keys; records walked in {'C' if NATIVE else 'Python'}",
            flush=True,
        )
        runs: dict[str, list[dict]] = {
            "bare": [],
            "attached": [],
            "read_put": [],
            "cli": [],
            "cli_no_crc": [],
            "inproc": [],
            "bare_shm": [],
            "cli_shm": [],
            "read": [],
            "copy": [],
        }
        for _ in range(repeats):  # interleaved, so drift in the machine hits all alike
            runs["bare"].append(bare_loop(items, attached=False))
            runs["attached"].append(bare_loop(items, attached=True))
            runs["read_put"].append(read_put_loop(log, keys))
            runs["cli"].append(replay_cli(log, "max", len(items)))
            runs["cli_no_crc"].append(replay_cli(log, "max", len(items), "--no-crc-check"))
            runs["inproc"].append(replay_in_process(log, UNPACED, len(items)))
            runs["bare_shm"].append(bare_loop(items, attached=False, shared_memory=True))
            runs["cli_shm"].append(replay_cli(log, "max", len(items), "--shared-memory"))
            runs["read"].append(read_only(log))
            runs["copy"].append(copy_only(log, len(items)))
        for name, group in runs.items():
            for run in group:
                if name != "copy" and (run["n"] != len(items) or run["bytes"] != total_bytes):
                    print(f"  [{name}] subscriber got {run['n']} of {len(items)} messages!")
        for name, group in runs.items():
            if name.endswith("_shm"):  # against the bare loop over shared memory
                ratio = same = paired_ratio(group, runs["bare_shm"])
            else:
                ratio = paired_ratio(group, runs["bare"])
                same = paired_ratio(group, runs["attached"])
            rows.append((label, median_run(group, "msgs_per_s"), ratio, same, name))
        print(
            "  msgs/s per run: "
            + "; ".join(
                f"{n} " + ", ".join(f"{r['msgs_per_s']:.0f}" for r in g) for n, g in runs.items()
            ),
            flush=True,
        )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--small-frames", type=int, default=999, help="default-size images")
    parser.add_argument("--real-frames", type=int, default=200, help="972x1079 images")
    parser.add_argument("--small-copies", type=int, default=5, help="the small log, repeated")
    parser.add_argument("--real-copies", type=int, default=3, help="the real-size log, repeated")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument(
        "--whole-frames", type=int, default=100, help="the whole-process real-size log, 972x1079"
    )
    parser.add_argument(
        "--whole-only",
        action="store_true",
        help="only the whole-process rows: silog replay against the plain script",
    )
    parser.add_argument("--json", type=Path, help="also write the whole-process rows here")
    parser.add_argument("--schedule-s", type=float, default=30.0, help="length of the 1.0 runs")
    parser.add_argument("--work", type=Path, default=ROOT / "bench_out" / "replay")
    parser.add_argument(
        "--shared-cores",
        action="store_true",
        help="max-rate runs: publisher and subscriber on any core (default: cores apart)",
    )
    args = parser.parse_args()

    small = make_log(args.work, "small", args.small_frames, (160, 178), 0.0)
    # One real-size sequence as `silog synth wod --frames N --image-size 972x1079
    # --sensor-noise 12` and `silog convert wod` make it, not repeated: what a user replays.
    whole_real = make_log(args.work, "real", args.whole_frames, (972, 1079), SENSOR_NOISE)
    whole_cases = [
        ("small msgs + 160x178 images", small),
        ("real-size 972x1079 images", whole_real),
    ]
    with cores_apart(not args.shared_cores) as cores_used:
        whole_rows = whole_process_rows(whole_cases, args.repeats)
    print_whole_process(whole_rows, cores_used)
    if args.json:
        args.json.write_text(json.dumps({"whole_process": whole_rows}, indent=2) + "\n")
    if args.whole_only:
        return

    real = make_log(args.work, "real", args.real_frames, (972, 1079), SENSOR_NOISE)
    small = repeated_log(small, args.small_copies)
    real = repeated_log(real, args.real_copies)
    cases = [("small msgs + 160x178 images", small), ("real-size 972x1079 images", real)]

    # -------------------------------------------------------------- max-rate throughput
    with cores_apart(not args.shared_cores) as cores_used:
        rows = throughput_rows(cases, args.repeats)

    # -------------------------------------------------------------- schedule at rate 1.0
    end = ("--end", f"{args.schedule_s:g}")
    lag_rows = []
    for label, log in cases:
        window = len(sendings(log, args.schedule_s))
        lag_rows.append((label, "zenoh", replay_cli(log, 1.0, window, *end)))
        lag_rows.append((label, "none", replay_cli(log, 1.0, 0, *end, publish=False)))
        lag_rows.append((label, "bare", bare_schedule(log, args.schedule_s)))
        for _, publish, run in lag_rows[-3:]:
            if publish != "none" and run["n"] != window:
                print(f"  [{publish}, rate 1.0] subscriber got {run['n']} of {window} messages!")

    # -------------------------------------------------------------------------- the table
    names = {
        "bare": "bare put loop (BLOCK, reliable)",
        "attached": "bare puts + the attachments",
        "read_put": "log read + put, nothing else",
        "cli": "silog replay --rate max",
        "cli_no_crc": "the same, --no-crc-check",
        "inproc": "replay() + ZenohSink, in-process",
        "bare_shm": "bare put loop, shared memory",
        "cli_shm": "silog replay --shared-memory",
        "read": "(log read alone, no publish)",
        "copy": "(the file's bytes copied, alone)",
    }
    print(f"\nmax-rate throughput at the subscriber process (median of {args.repeats} runs)")
    print(
        f"{'':34}{'msgs/s':>9}{'MB/s':>9}{'pub s':>7}{'ratio':>7}{'same':>7}"
        f"{'pub us':>8}{'sub us':>8}  target >= {RATE_TARGET}"
    )
    current = None
    for label, run, ratio, same, name in rows:
        if label != current:
            print(label)
            current = label
        replays = ("cli", "cli_no_crc", "inproc", "cli_shm")
        # Met only against both bare loops: which of the two is faster varies from run to run.
        verdict = met(min(ratio, same) >= RATE_TARGET) if name in replays else ""
        print(
            f"  {names[name]:32}{run['msgs_per_s']:9.0f}{run['mb_per_s']:9.1f}"
            f"{run['publisher_s']:7.2f}{ratio:7.2f}{same:7.2f}"
            f"{cpu_per_message(run, 'publisher_cpu_s')}{cpu_per_message(run, 'cpu_s')}  {verdict}"
        )
    print(
        "(msgs/s and MB/s as the subscriber process received them, first to last message;\n"
        " pub s: the publisher's own time for the whole log, the bare loop's puts only;\n"
        " ratio: against the bare put loop (payloads only) of the same repeat, the median over\n"
        " repeats; same: the same against the bare loop of the same samples, attachments\n"
        " included (the target holds for both); read + put: the floor of any replay that\n"
        " reads its log while it publishes; the read alone and the copy alone are timed in\n"
        " this process, the copy as the log's messages over its time; every loop in this\n"
        " process but the copy runs with the replay's interpreter settings; pub us, sub us:\n"
        " CPU time per message of the publishing and the subscribing process, Zenoh's threads\n"
        " included (pub us not for the CLI, whose process also starts up): where the two add\n"
        " up to every core the machine has over the run, each microsecond the publisher\n"
        " spends per message slows the run; the read alone tracks the machine's own speed,\n"
        " which other tenants' load can halve; Zenoh's shared memory is off, silog's default,\n"
        " but in the two shared-memory rows, which are against the bare loop over shared\n"
        " memory in both columns;\n"
        f" {cores_used})"
    )
    print(
        f"\nschedule error at rate 1.0 over the first {args.schedule_s:g} s "
        f"(actual publish - scheduled), target p99 < {LAG_P99_TARGET_MS:g} ms"
    )
    print(f"{'':36}{'msgs':>7}{'p50 ms':>8}{'p99 ms':>8}{'max ms':>8}{'blocked':>8}")
    current = None
    for label, publish, run in lag_rows:
        if label != current:
            print(label)
            current = label
        report = run["report"]
        what = (
            "bare put loop, same schedule"
            if publish == "bare"
            else f"silog replay --publish {publish}"
        )
        print(
            f"  {what:34}{report['messages']:7d}"
            f"{report['lag_p50_ms']:8.3f}{report['lag_p99_ms']:8.3f}{report['lag_max_ms']:8.3f}"
            f"{report['blocked_puts']:8d}  {met(report['lag_p99_ms'] < LAG_P99_TARGET_MS)}"
        )
        # A frame's messages share one log time and go out back to back, so a message's lag
        # includes the reads and puts of those before it at that instant: the first topic of
        # each instant shows the clock's own error, the latest the whole burst's.
        topics = report["topics"]
        if not topics:
            continue
        lead = min(topics, key=lambda t: (topics[t]["lag_p50_ms"], t))
        tail = max(topics, key=lambda t: (topics[t]["lag_p99_ms"], t))
        for role, topic in (("first:", lead), ("latest:", tail)):
            row = topics[topic]
            print(
                f"    {role + ' ' + topic:32}{row['messages']:7d}{row['lag_p50_ms']:8.3f}"
                f"{row['lag_p99_ms']:8.3f}{row['lag_max_ms']:8.3f}{row['blocked_puts']:8d}"
            )
    print(
        "(first: the first topic at each log time, the clock's own error; latest: the topic\n"
        " with the highest p99, which waits for the reads and puts before it at that time;\n"
        " bare: preloaded payloads put on the same schedule in this process, the floor;\n"
        f" {shared_cores()})"
    )


if __name__ == "__main__":
    main()
