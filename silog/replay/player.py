"""The replay loop: messages in log-time order, published on the clock's schedule."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

from silog.replay.clock import ReplayClock
from silog.replay.source import LogMessage, TopicFilter, merged_messages, time_range
from silog.replay.timing import TimingReport
from silog.windows import Window, merge_overlapping


class Sink(Protocol):
    drops_known: bool  # False when the transport cannot tell the sender what it dropped

    def publish(self, item: LogMessage) -> bool:
        """Send one message; False when it was dropped (best-effort mode)."""
        ...


@dataclass(frozen=True)
class ReplayOptions:
    rate: float = 1.0
    loop: bool = False
    start_s: float | None = None  # offsets from the first message
    end_s: float | None = None
    topics: TopicFilter = field(default_factory=TopicFilter)
    windows: list[Window] | None = None


@dataclass(frozen=True)
class Segment:
    paths: list[Path]
    start_ns: int
    end_ns: int


def plan_segments(paths: list[Path], options: ReplayOptions) -> list[Segment]:
    """What to play: the logs between start and end, or each window on its own log."""
    if options.windows:
        return [
            Segment([Path(w.log)], w.start_ns, w.end_ns) for w in merge_overlapping(options.windows)
        ]
    first, last = time_range(paths)
    start = first + round((options.start_s or 0.0) * 1e9)
    end = last if options.end_s is None else first + round(options.end_s * 1e9)
    return [Segment(paths, start, min(end, last))]


Progress = Callable[[int, int, int, float], None]  # (log time, segment start, end, lag ms)


def replay(
    paths: list[Path],
    sink: Sink,
    clock: ReplayClock,
    options: ReplayOptions,
    *,
    on_progress: Progress | None = None,
    should_stop: Callable[[], bool] = lambda: False,
) -> TimingReport:
    report = TimingReport(drops_known=sink.drops_known)
    started = time.monotonic()
    segments = plan_segments(paths, options)
    while True:
        for segment in segments:
            if not _play(segment, sink, clock, options, report, on_progress, should_stop):
                report.wall_s = time.monotonic() - started
                return report
        if not options.loop:
            break
    report.wall_s = time.monotonic() - started
    return report


def _play(
    segment: Segment,
    sink: Sink,
    clock: ReplayClock,
    options: ReplayOptions,
    report: TimingReport,
    on_progress: Progress | None,
    should_stop: Callable[[], bool],
) -> bool:
    """Play one segment; False when stopped."""
    start = segment.start_ns
    clock.resume_schedule()
    while True:
        restarted = False
        for item in merged_messages(
            segment.paths, start_ns=start, end_ns=segment.end_ns, topics=options.topics
        ):
            if should_stop():
                return False
            due = clock.wait_until(item.log_time)
            if due is None:  # a seek: start over from there
                target = clock.take_seek()
                start = min(max(segment.start_ns, target or start), segment.end_ns)
                restarted = True
                break
            before = time.monotonic_ns()
            delivered = sink.publish(item)
            after = time.monotonic_ns()
            report.record(
                item.channel.topic,
                before - due,
                after - before,
                len(item.message.data),
                not delivered,
            )
            if on_progress is not None:
                on_progress(item.log_time, segment.start_ns, segment.end_ns, (before - due) / 1e6)
        if not restarted:
            return True
