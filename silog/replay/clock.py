"""The replay schedule: log time -> monotonic wall time at a rate, with pause, step, seek.

Controls come from other threads (keyboard, the Zenoh control queryable) and the replay loop
waits on a condition variable, so a pause takes effect immediately and a resume re-anchors the
schedule instead of bursting through the messages that fell due while paused.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass

_monotonic_ns = time.monotonic_ns  # a global lookup less per message
SPIN_NS = 300_000  # the last 0.3 ms are spun: sleep() overshoots by more than the 2 ms target


@dataclass(frozen=True)
class ClockStatus:
    paused: bool
    rate: float
    log_time_ns: int | None


MIN_RATE = 0.001
MAX_RATE = 1000.0
UNPACED = math.inf  # rate "max": each message is due as soon as the one before it is out


def _bounded(rate: float) -> bool:
    return math.isfinite(rate) and MIN_RATE <= rate <= MAX_RATE


def check_rate(rate: float) -> float:
    """``rate`` if it is UNPACED or a finite rate in [MIN_RATE, MAX_RATE], else ValueError (a
    rate of 1e-300 would put the next message centuries away; nan breaks the schedule)."""
    if rate != UNPACED and not _bounded(rate):
        raise ValueError(f"rate must be in [{MIN_RATE:g}, {MAX_RATE:g}] or max, got {rate}")
    return rate


def as_number(value: object) -> float:
    """``value`` as a float when it is a number or a numeric string (as JSON requests and the
    CLI give them); nan for anything else, a bool included."""
    if isinstance(value, bool):
        return math.nan
    try:
        return float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError, OverflowError):
        return math.nan


def parse_rate(value: object) -> float:
    """A rate as the CLI and the control queryable take it: a number (or numeric string) in
    [MIN_RATE, MAX_RATE], or ``"max"`` for UNPACED (``inf`` spelled out is refused)."""
    if value == "max":
        return UNPACED
    rate = as_number(value)
    if not _bounded(rate):
        raise ValueError(f"rate must be in [{MIN_RATE:g}, {MAX_RATE:g}] or max, got {value!r}")
    return rate


def rate_label(rate: float) -> float | str:
    """``rate`` as status reports and the progress bar show it: ``"max"`` when unpaced (JSON
    has no infinity)."""
    return "max" if rate == UNPACED else rate


class ReplayClock:
    """``rate`` is checked with check_rate; UNPACED plays as fast as the sink takes it."""

    def __init__(self, rate: float = 1.0, *, paused: bool = False) -> None:
        self._rate = check_rate(rate)
        self._paused = paused
        self._steps = 0
        self._seek: int | None = None
        self._anchor: tuple[int, int] | None = None  # (log time, wall time) that coincide
        # (log time, wall time, wall ns per log ns) while playing on an anchor, None after any
        # control and while paused. Read without the lock, by wait_until (a message that is
        # due, or overdue at a high rate, costs no lock round trip) and by the replay loop
        # (while it is the same object, no control came since the loop last waited). A control
        # is seen from the next message on.
        self.playing: tuple[int, int, float] | None = None
        self._now_log: int | None = None
        self._stopped = False
        self._changed = threading.Condition()

    # ---------------------------------------------------------------- controls (any thread)
    def pause(self) -> None:
        with self._changed:
            self._paused = True
            self._steps = 0
            self.playing = None
            self._changed.notify_all()

    def resume(self) -> None:
        with self._changed:
            self._paused = False
            self._anchor = None  # the schedule restarts from the next message
            self.playing = None
            self._changed.notify_all()

    def toggle(self) -> None:
        with self._changed:  # an RLock: pause/resume take it again
            (self.resume if self._paused else self.pause)()

    def step(self) -> None:
        """Release one message while paused (while playing there is nothing to release: steps
        do not pile up to burst out at the next pause)."""
        with self._changed:
            if self._paused:
                self._steps += 1
                self._changed.notify_all()

    def stop(self) -> None:
        """End the replay: a waiting replay loop returns within 0.1 s. Takes no lock, so a
        signal handler may call it."""
        self._stopped = True
        self.playing = None

    @property
    def stopped(self) -> bool:
        return self._stopped

    def set_rate(self, rate: float) -> None:
        check_rate(rate)
        with self._changed:
            self._rate = rate
            self._anchor = None
            self.playing = None
            self._changed.notify_all()

    def seek(self, log_time_ns: int) -> None:
        with self._changed:
            self._seek = log_time_ns
            self._now_log = log_time_ns  # what status reports until the next message
            self._anchor = None
            self.playing = None
            self._changed.notify_all()

    def status(self) -> ClockStatus:
        with self._changed:
            return ClockStatus(self._paused, self._rate, self._now_log)

    # ----------------------------------------------------------------- the replay loop
    def resume_schedule(self) -> None:
        """Start the schedule afresh at the next message (a new segment or loop)."""
        with self._changed:
            self._anchor = None
            self.playing = None

    def take_seek(self) -> int | None:
        with self._changed:
            target, self._seek = self._seek, None
            return target

    def wait_until(self, log_time_ns: int) -> int | None:
        """Block until ``log_time_ns`` is due; returns the scheduled wall time (ns), or None when
        the replay was stopped or a seek arrived meanwhile (``take_seek`` tells which: the
        caller ends, or restarts from the seek's time). Unpaced, a message is due when it is
        asked for, so its lag measures the replay's own delays, not the time since the start."""
        playing = self.playing
        if playing is not None:
            log0, wall0, scale = playing
            now = _monotonic_ns()
            due = wall0 + int((log_time_ns - log0) * scale) if scale else now
            if due - now <= SPIN_NS:
                while now < due:
                    now = _monotonic_ns()
                self._now_log = log_time_ns
                return due
        with self._changed:
            while True:
                if self._seek is not None or self._stopped:
                    return None
                if self._paused:
                    if self._steps:
                        self._steps -= 1
                        self._now_log = log_time_ns
                        self._anchor = None
                        return time.monotonic_ns()
                    self._changed.wait(0.1)
                    continue
                if self._anchor is None:
                    self._anchor = (log_time_ns, time.monotonic_ns())
                log0, wall0 = self._anchor
                due = wall0 + int((log_time_ns - log0) / self._rate)
                remaining = due - time.monotonic_ns()
                if remaining > SPIN_NS:
                    # Wake early and re-check: controls may change the schedule meanwhile.
                    self._changed.wait(min((remaining - SPIN_NS) / 1e9, 0.1))
                    continue
                self.playing = (log0, wall0, 1.0 / self._rate)
                break
        while time.monotonic_ns() < due:
            pass
        self._now_log = log_time_ns
        return due
