"""The replay loop: messages in log-time order, published on the clock's schedule."""

from __future__ import annotations

import contextlib
import gc
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

from mcap.records import Channel

from silog.log_reader import read_summary
from silog.replay.clock import ReplayClock
from silog.replay.source import LogMessage, TopicFilter, merged_batches, time_range
from silog.replay.timing import COMPACT_ROWS, ROW_FIELDS, TimingReport
from silog.windows import Window, merge_overlapping

Send = Callable[[LogMessage], bool]  # publishes one message; False when it was dropped


def send_nothing(item: LogMessage) -> bool:
    """The sender of messages that go nowhere (a topic a sink does not publish): none is
    lost."""
    return True


class Sink(Protocol):
    drops_known: bool  # False when the transport cannot tell the sender what it dropped

    def sender(self, item: LogMessage) -> Send:
        """The function that publishes messages like ``item``, of its channel and schema, and
        returns False for one it dropped (best-effort mode). The replay asks once per channel
        of each read of a log, and calls the function for every message."""
        ...


@dataclass(frozen=True)
class ReplayOptions:
    rate: float = 1.0
    loop: bool = False
    start_s: float | None = None  # offsets from the first message
    end_s: float | None = None
    topics: TopicFilter = field(default_factory=TopicFilter)
    windows: list[Window] | None = None
    check_crc: bool = True  # each chunk's checksum before its messages go out


@dataclass(frozen=True)
class Segment:
    paths: list[Path]
    start_ns: int
    end_ns: int


class ReplayRangeError(ValueError):
    """--start/--end outside the logs, or given together with windows."""


def plan_segments(paths: list[Path], options: ReplayOptions) -> list[Segment]:
    """What to play: the logs between start and end, or each window on its own log.

    Raises LogError for a window's log that is missing or not MCAP, ReplayRangeError for a
    range that holds nothing."""
    if options.windows:
        if options.start_s is not None or options.end_s is not None:
            raise ReplayRangeError(
                "--start/--end do not apply to --windows: each window has its own"
            )
        windows = merge_overlapping(options.windows)
        for log in dict.fromkeys(w.log for w in windows):
            read_summary(log, check_crc=options.check_crc)
        return [Segment([Path(w.log)], w.start_ns, w.end_ns) for w in windows]
    first, last = time_range(paths, check_crc=options.check_crc)
    start = first + round((options.start_s or 0.0) * 1e9)
    end = last if options.end_s is None else first + round(options.end_s * 1e9)
    length_s = (last - first) / 1e9
    if start > last:
        raise ReplayRangeError(
            f"--start {options.start_s:g} s is past the end of the logs ({length_s:g} s long)"
        )
    if end < start:
        raise ReplayRangeError(
            f"--end {options.end_s:g} s is before --start {options.start_s or 0:g} s"
        )
    return [Segment(paths, start, min(end, last))]


Progress = Callable[[int, int, int, float], None]  # (log time, segment start, end, lag ms)


# The GIL switch interval while a replay runs. Python's 5 ms default lets any other thread
# (the progress bar's refresh, Zenoh's query callbacks) keep the loop from waking on time for
# up to 5 ms; at 0.2 ms the loop gets the interpreter back well inside the lag target.
SWITCH_INTERVAL_S = 0.0002
YOUNG_GC_THRESHOLD = 50_000
PROGRESS_NS = 10_000_000  # on_progress at most every 10 ms, not per message (a few % at max rate)


def replay(
    paths: list[Path],
    sink: Sink,
    clock: ReplayClock,
    options: ReplayOptions,
    *,
    on_progress: Progress | None = None,
    segments: list[Segment] | None = None,
) -> TimingReport:
    """Play ``paths`` (or ``segments``, when the caller planned them already with
    plan_segments) onto ``sink`` on ``clock``'s schedule, until the end or ``clock.stop()``
    (which a signal handler may call: the next message is not sent)."""
    report = TimingReport(drops_known=sink.drops_known)
    started = time.monotonic()
    if segments is None:
        segments = plan_segments(paths, options)
    try:
        with realtime_interpreter():
            while True:
                before = report.messages
                for segment in segments:
                    if not _play(segment, sink, clock, options, report, on_progress):
                        return report
                # A pass that sent nothing (the topic filter matches nothing) would loop idle.
                if not options.loop or report.messages == before or clock.stopped:
                    return report
    finally:
        report.wall_s = time.monotonic() - started


@contextlib.contextmanager
def realtime_interpreter() -> Iterator[None]:
    """Interpreter settings for the replay loop, restored afterwards: a short GIL switch
    interval; everything allocated so far frozen out of the garbage collector, whose full
    collections of a CLI's heap (rich, numpy, zenoh, click) take 10-15 ms, mid-frame as likely
    as not; and young collections every YOUNG_GC_THRESHOLD allocations instead of 700. The
    replay's own objects are acyclic and freed by reference counting, so at the default a
    collection every few hundred messages only re-traverses the chunk being played (about a
    tenth of the loop's time at max rate); collections still run, so cycles made elsewhere
    (a planner, the progress bar) are still reclaimed."""
    switch_interval = sys.getswitchinterval()
    thresholds = gc.get_threshold()
    already_frozen = gc.get_freeze_count()
    sys.setswitchinterval(min(switch_interval, SWITCH_INTERVAL_S))
    gc.freeze()
    gc.set_threshold(max(thresholds[0], YOUNG_GC_THRESHOLD), *thresholds[1:])
    try:
        yield
    finally:
        gc.set_threshold(*thresholds)
        if not already_frozen:  # someone else's frozen objects are theirs to release
            gc.unfreeze()
        sys.setswitchinterval(switch_interval)


def _play(
    segment: Segment,
    sink: Sink,
    clock: ReplayClock,
    options: ReplayOptions,
    report: TimingReport,
    on_progress: Progress | None,
) -> bool:
    """Play one segment; False when stopped."""
    start = segment.start_ns
    clock.resume_schedule()
    while True:
        batches = merged_batches(
            segment.paths,
            start_ns=start,
            end_ns=segment.end_ns,
            topics=options.topics,
            check_crc=options.check_crc,
        )
        outcome = _publish_all(batches, sink, clock, report, on_progress, segment)
        if outcome is not _INTERRUPTED:
            return outcome
        target = clock.take_seek()
        if clock.stopped or target is None:
            return False
        start = min(max(segment.start_ns, target), segment.end_ns)  # start over from there


_INTERRUPTED = None  # what _publish_all returns when the clock stops it or a seek arrives


def _publish_all(
    batches: Iterable[list[LogMessage]],
    sink: Sink,
    clock: ReplayClock,
    report: TimingReport,
    on_progress: Progress | None,
    segment: Segment,
) -> bool | None:
    """Publish the messages of ``batches`` on the clock's schedule: True when they ran out,
    ``_INTERRUPTED`` when the clock was stopped or a seek asks to start elsewhere."""
    # This loop runs once per message and at max rate competes with put() itself: everything
    # per topic is looked up once, the bookkeeping is four ints added to a list, and the
    # messages of one log time (a frame's cameras, its poses) are one instant: the clock is
    # asked once for the first of them, and again only if a control came meanwhile.
    wait_until = clock.wait_until
    now = time.monotonic_ns
    rows = report.rows
    add_row = rows.extend
    # By channel object (a dataclass, not hashable), held in the entry so that its id stays
    # its own: each read of a log has its own, and logs may disagree on a topic's schema.
    senders: dict[int, tuple[int, Send, Channel]] = {}
    next_progress = 0
    instant: int | None = None  # the log time last waited for, on the clock's ``schedule``
    schedule = None
    for batch in batches:
        for item in batch:
            log_time = item.log_time
            if log_time != instant or schedule is None or clock.playing is not schedule:
                due = wait_until(log_time)
                if due is None:
                    return _INTERRUPTED
                instant, schedule = log_time, clock.playing
            route = senders.get(id(item.channel))
            if route is None:
                channel = item.channel
                route = senders[id(channel)] = (
                    report.topic_index(channel.topic),
                    sink.sender(item),
                    channel,
                )
            index, send, _ = route
            # Read afresh: what ran since the last put (a batch read, a progress update) is
            # lag, not put time, which would count it as a blocked put.
            before = now()
            delivered = send(item)
            after = now()
            add_row((index, before - due, after - before, len(item.data)))
            if not delivered:
                report.drop(index)
            if after >= next_progress and on_progress is not None:
                next_progress = after + PROGRESS_NS
                lag_ms = (before - due) / 1e6
                on_progress(log_time, segment.start_ns, segment.end_ns, lag_ms)
        if len(rows) >= COMPACT_ROWS * ROW_FIELDS:
            report.compact()
    return True
