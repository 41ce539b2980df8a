"""The replay loop and its clock in one process: controls, ranges, loops and corrupt input.

The cross-process behaviour (Zenoh, recorder, control queryable) is in test_replay.py; these
drive `replay()` with a sink that keeps what it is given, so every message can be checked.
"""

import itertools
import math
import re
import shutil
import struct
import threading
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from silog.converters.wod.convert import ConvertOptions, convert_wod, log_path
from silog.log_reader import LogError
from silog.replay.clock import UNPACED, ReplayClock, check_rate, parse_rate, rate_label
from silog.replay.player import ReplayOptions, ReplayRangeError, Send, replay
from silog.replay.source import LogMessage, TopicFilter, merged_messages
from silog.windows import Window
from tests.replay_helpers import rewrite_in_chunks, uncompressed_records
from tests.wod_builders import sequence_frames, write_shards

SEQ = "f" * 32


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("loop")
    convert_wod(
        write_shards(tmp / "in", sequence_frames(SEQ, 21), shards=1),
        ConvertOptions(out_dir=tmp / "logs"),
    )
    return log_path(tmp / "logs", SEQ)  # 2.0 s


class Keeper:
    """A sink that keeps every message's log time, and may act on the clock as messages pass."""

    drops_known = True

    def __init__(self, on_message=None) -> None:
        self.times: list[int] = []
        self.on_message = on_message

    def sender(self, item: LogMessage) -> Send:
        return self.publish

    def publish(self, item: LogMessage) -> bool:
        self.times.append(item.log_time)
        if self.on_message is not None:
            self.on_message(len(self.times), item)
        return True


def first_time(log: Path) -> int:
    return next(iter(merged_messages([log]))).log_time


def test_seek_back_to_the_very_start_is_honoured(log: Path) -> None:
    clock = ReplayClock(1000.0)
    start = first_time(log)
    seeks = {50: start + 1_500_000_000, 80: start}  # the second seek is to t = 0

    def act(count: int, _item: LogMessage) -> None:
        if count in seeks:
            clock.seek(seeks.pop(count))

    sink = Keeper(act)
    replay([log], sink, clock, ReplayOptions(rate=1000.0))
    # After message 80 the replay starts over at the first message, not at 1.5 s.
    assert sink.times[80] == start
    assert sink.times[50] == start + 1_500_000_000
    assert len(sink.times) > 80 + 400


def test_stop_ends_a_paused_replay_promptly(log: Path) -> None:
    clock = ReplayClock(1.0, paused=True)
    sink = Keeper()
    timer = threading.Timer(0.3, clock.stop)
    timer.start()
    started = time.monotonic()
    report = replay([log], sink, clock, ReplayOptions())
    assert time.monotonic() - started < 1.5
    assert sink.times == [] and report.messages == 0
    assert clock.stopped


def test_stop_ends_a_replay_waiting_for_a_far_off_message(log: Path) -> None:
    clock = ReplayClock(0.001)  # the second message is ~100 s away
    sink = Keeper()
    threading.Timer(0.3, clock.stop).start()
    started = time.monotonic()
    replay([log], sink, clock, ReplayOptions(rate=0.001))
    assert time.monotonic() - started < 1.5
    assert 0 < len(sink.times) < 100


def test_steps_while_playing_do_not_pile_up(log: Path) -> None:
    clock = ReplayClock(1000.0)
    released: list[int] = []

    def act(count: int, _item: LogMessage) -> None:
        if count == 10:
            for _ in range(50):
                clock.step()  # playing: nothing to release
            clock.pause()
            threading.Timer(0.4, clock.stop).start()
        elif count > 10:
            released.append(count)

    replay([log], Keeper(act), clock, ReplayOptions(rate=1000.0))
    assert released == []


@pytest.mark.parametrize("rate", [0.0, -1.0, 1e-300, 1001.0, -math.inf, math.nan])
def test_rates_outside_the_bounds_are_refused(rate: float) -> None:
    with pytest.raises(ValueError, match="rate must be in"):
        check_rate(rate)
    with pytest.raises(ValueError, match="rate must be in"):
        ReplayClock(1.0).set_rate(rate)
    with pytest.raises(ValueError, match="rate must be in"):
        parse_rate(str(rate))
    assert check_rate(0.001) == 0.001 and check_rate(1000.0) == 1000.0


@pytest.mark.parametrize("spelled", ["inf", "Infinity", "fast", "", True, None, [2]])
def test_max_is_the_only_spelling_of_unpaced(spelled: object) -> None:
    with pytest.raises(ValueError, match="or max"):
        parse_rate(spelled)
    assert parse_rate("max") == UNPACED and rate_label(UNPACED) == "max"
    assert parse_rate("2.5") == 2.5 and parse_rate(4) == 4.0 and rate_label(4.0) == 4.0


def test_an_unpaced_replay_does_not_wait(log: Path) -> None:
    clock = ReplayClock(UNPACED)
    clock.wait_until(0)
    asked = time.monotonic_ns()
    due = clock.wait_until(3600 * 10**9)  # an hour of log time later: due when asked for
    assert asked <= due <= time.monotonic_ns()
    report = replay([log], Keeper(), ReplayClock(UNPACED), ReplayOptions(rate=UNPACED))
    assert report.messages > 100


def test_an_unpaced_lag_is_the_replays_own_delay_not_the_time_since_the_start(log: Path) -> None:
    timing = replay([log], Keeper(), ReplayClock(UNPACED), ReplayOptions(rate=UNPACED))
    # Each instant is due when the replay reaches it, so a message's lag is the loop's own delay
    # (microseconds). A lag counted from the start would have a median of about half the run.
    assert timing.to_json()["lag_p50_ms"] * 20 < timing.wall_s * 1000


def test_a_pause_within_an_instant_holds_the_rest_of_that_instant(log: Path) -> None:
    start = first_time(log)
    at_start = sum(1 for m in merged_messages([log]) if m.log_time == start)
    assert at_start >= 3  # the first instant: a frame's messages share one log time
    clock = ReplayClock(1.0)

    def act(count: int, _item: LogMessage) -> None:
        if count == 1:
            clock.pause()
            threading.Timer(0.2, clock.step).start()
            threading.Timer(0.5, clock.stop).start()

    sink = Keeper(act)
    replay([log], sink, clock, ReplayOptions())
    # The first message, then the one step released: the instant's others stayed held.
    assert sink.times == [start, start]


def test_time_between_puts_is_lag_not_put_time(log: Path) -> None:
    start = first_time(log)
    assert sum(1 for m in merged_messages([log]) if m.log_time == start) >= 4
    stalls = [0.02] * 3  # the first three progress updates each take 20 ms

    def slow_progress(*_: object) -> None:
        if stalls:
            time.sleep(stalls.pop())

    clock = ReplayClock(UNPACED)
    timing = replay(
        [log], Keeper(), clock, ReplayOptions(rate=UNPACED), on_progress=slow_progress
    ).to_json()
    # Each stall delays the next message of the first instant: its lag, not its put, which
    # the sink did at once (a put over 1 ms would count as blocked).
    assert timing["lag_max_ms"] >= 20
    assert timing["blocked_puts"] <= 1


def test_a_seek_within_an_instant_starts_over_at_once(log: Path) -> None:
    start = first_time(log)
    clock = ReplayClock(1000.0)
    later = start + 1_000_000_000

    def act(count: int, _item: LogMessage) -> None:
        if count == 1:
            clock.seek(later)

    sink = Keeper(act)
    replay([log], sink, clock, ReplayOptions(rate=1000.0))
    assert sink.times[0] == start and sink.times[1] >= later


def test_ranges_that_hold_nothing_are_refused(log: Path) -> None:
    clock = ReplayClock(1000.0)
    with pytest.raises(ReplayRangeError, match="past the end"):
        replay([log], Keeper(), clock, ReplayOptions(rate=1000.0, start_s=10.0))
    with pytest.raises(ReplayRangeError, match="before --start"):
        replay([log], Keeper(), clock, ReplayOptions(rate=1000.0, start_s=1.0, end_s=0.5))
    window = Window(log=str(log), t_start=first_time(log) / 1e9, t_end=first_time(log) / 1e9 + 1)
    with pytest.raises(ReplayRangeError, match="windows"):
        replay([log], Keeper(), clock, ReplayOptions(windows=[window], start_s=0.5))
    missing = Window(log=str(log.with_name("gone.mcap")), t_start=0.0, t_end=1.0)
    with pytest.raises(LogError, match=r"gone\.mcap"):
        replay([log], Keeper(), clock, ReplayOptions(windows=[missing]))


def test_a_loop_over_nothing_ends_instead_of_spinning(log: Path) -> None:
    nothing = TopicFilter(include=re.compile("^/no/such/topic$"))
    started = time.monotonic()
    report = replay(
        [log], Keeper(), ReplayClock(1000.0), ReplayOptions(rate=1000.0, loop=True, topics=nothing)
    )
    assert report.messages == 0
    assert time.monotonic() - started < 2.0


def test_a_loop_plays_the_log_again(log: Path) -> None:
    clock = ReplayClock(1000.0)
    total = sum(1 for _ in merged_messages([log]))

    def act(count: int, _item: LogMessage) -> None:
        if count == 2 * total + 5:
            clock.stop()

    sink = Keeper(act)
    replay([log], sink, clock, ReplayOptions(rate=1000.0, loop=True))
    assert sink.times[:total] == sink.times[total : 2 * total]


def test_the_sink_is_asked_for_a_sender_once_per_channel_of_each_read(log: Path) -> None:
    class Counting(Keeper):
        def __init__(self) -> None:
            super().__init__()
            self.asked: list[str] = []

        def sender(self, item: LogMessage) -> Send:
            self.asked.append(item.channel.topic)
            return self.publish

    topics = {m.channel.topic for m in merged_messages([log])}
    sink = Counting()
    replay([log, log], sink, ReplayClock(UNPACED), ReplayOptions(rate=UNPACED))
    assert len(sink.times) == 2 * sum(1 for _ in merged_messages([log]))
    # Two logs (one file, twice), read once each: each has its own channels.
    assert sorted(sink.asked) == sorted([*topics, *topics])


def test_a_corrupt_record_length_is_an_error_not_a_short_replay(tmp_path: Path, log: Path) -> None:
    broken = tmp_path / "broken.mcap"
    shutil.copy(log, broken)
    data = bytearray(broken.read_bytes())
    with open(log, "rb") as stream:
        summary = make_reader(stream).get_summary()
    records, _ = uncompressed_records(data, summary.chunk_indexes[0])
    # The first record's length, past its opcode: "longer" than the file.
    struct.pack_into("<Q", data, records + 1, 1 << 40)
    broken.write_bytes(bytes(data))
    with pytest.raises(LogError, match="corrupt"):
        list(merged_messages([broken]))


def test_reader_order_across_many_overlapping_chunks(tmp_path: Path, log: Path) -> None:
    """A log rewritten with 2 KB chunks in file order (the clip labels, written last, overlap
    every other chunk) comes out in the mcap reader's log-time order, ties in file order."""
    small = rewrite_in_chunks(log, tmp_path / "small_chunks.mcap", chunk_size=2048)
    with open(small, "rb") as stream:
        summary = make_reader(stream).get_summary()
        chunks = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
        assert len(chunks) > 50
        # Some chunk starts before an earlier-written one ends: the lazy opening is exercised.
        assert any(b.message_start_time < a.message_end_time for a, b in itertools.pairwise(chunks))
        stream.seek(0)
        theirs = [
            (c.topic, m.log_time, m.sequence, m.data)
            for _, c, m in make_reader(stream).iter_messages(log_time_order=True)
        ]
    ours = [(m.channel.topic, m.log_time, m.sequence, m.data) for m in merged_messages([small])]
    assert ours == theirs
    start = theirs[0][1] + 500_000_000
    end = start + 700_000_000
    window = [m.log_time for m in merged_messages([small], start_ns=start, end_ns=end)]
    assert window == [t for _, t, _, _ in theirs if start <= t <= end]


def damaged_copy(log: Path, out: Path) -> Path:
    """``log`` with one byte flipped inside the largest message: every record still parses."""
    with open(log, "rb") as stream:
        largest = max(
            (m for _, _, m in make_reader(stream).iter_messages()), key=lambda m: len(m.data)
        )
    data = bytearray(log.read_bytes())
    at = data.find(largest.data) + len(largest.data) // 2
    data[at] ^= 0xFF
    out.write_bytes(bytes(data))
    return out


def test_a_flipped_byte_in_a_message_fails_the_chunk_checksum(tmp_path: Path, log: Path) -> None:
    broken = damaged_copy(log, tmp_path / "flipped.mcap")
    with pytest.raises(LogError, match=r"flipped\.mcap.*fails its checksum"):
        list(merged_messages([broken]))
    clock = ReplayClock(1000.0)
    with pytest.raises(LogError, match="checksum"):
        replay([broken], Keeper(), clock, ReplayOptions(rate=1000.0))
    # Skipping the check plays everything, the damaged byte included.
    sink = Keeper()
    replay([broken], sink, ReplayClock(1000.0), ReplayOptions(rate=1000.0, check_crc=False))
    assert len(sink.times) == sum(1 for _ in merged_messages([log]))


def test_the_other_commands_reader_refuses_a_damaged_chunk(tmp_path: Path, log: Path) -> None:
    from silog.log_reader import iter_raw_messages

    assert sum(1 for _ in iter_raw_messages(log)) > 0
    broken = damaged_copy(log, tmp_path / "flipped.mcap")
    with pytest.raises(LogError, match="damaged"):
        list(iter_raw_messages(broken))
