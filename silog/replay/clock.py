"""The replay schedule: log time -> monotonic wall time at a rate, with pause, step, seek.

Controls come from other threads (keyboard, the Zenoh control queryable) and the replay loop
waits on a condition variable, so a pause takes effect immediately and a resume re-anchors the
schedule instead of bursting through the messages that fell due while paused.
"""

from __future__ import annotations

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


class ReplayClock:
    def __init__(self, rate: float = 1.0, *, paused: bool = False) -> None:
        if rate <= 0:
            raise ValueError(f"rate must be positive, got {rate}")
        self._rate = rate
        self._paused = paused
        self._steps = 0
        self._seek: int | None = None
        self._anchor: tuple[int, int] | None = None  # (log time, wall time) that coincide
        # (log time, wall time, wall ns per log ns) while playing on an anchor, None after any
        # control: the replay loop reads it without the lock, so a message that is due (or
        # overdue at a high rate) costs no lock round trip. A control is seen from the next
        # message on.
        self._running: tuple[int, int, float] | None = None
        self._now_log: int | None = None
        self._changed = threading.Condition()

    # ---------------------------------------------------------------- controls (any thread)
    def pause(self) -> None:
        with self._changed:
            self._paused = True
            self._running = None
            self._changed.notify_all()

    def resume(self) -> None:
        with self._changed:
            self._paused = False
            self._anchor = None  # the schedule restarts from the next message
            self._running = None
            self._changed.notify_all()

    def toggle(self) -> None:
        (self.resume if self._paused else self.pause)()

    def step(self) -> None:
        """Release one message while paused."""
        with self._changed:
            self._steps += 1
            self._changed.notify_all()

    def set_rate(self, rate: float) -> None:
        if not 0 < rate <= 1000:
            raise ValueError(f"rate must be in (0, 1000], got {rate}")
        with self._changed:
            self._rate = rate
            self._anchor = None
            self._running = None
            self._changed.notify_all()

    def seek(self, log_time_ns: int) -> None:
        with self._changed:
            self._seek = log_time_ns
            self._anchor = None
            self._running = None
            self._changed.notify_all()

    def status(self) -> ClockStatus:
        with self._changed:
            return ClockStatus(self._paused, self._rate, self._now_log)

    # ----------------------------------------------------------------- the replay loop
    def resume_schedule(self) -> None:
        """Start the schedule afresh at the next message (a new segment or loop)."""
        with self._changed:
            self._anchor = None
            self._running = None

    def take_seek(self) -> int | None:
        with self._changed:
            target, self._seek = self._seek, None
            return target

    def wait_until(self, log_time_ns: int) -> int | None:
        """Block until ``log_time_ns`` is due; returns the scheduled wall time (ns), or None when
        a seek arrived meanwhile (the caller restarts from there)."""
        running = self._running
        if running is not None:
            log0, wall0, scale = running
            due = wall0 + int((log_time_ns - log0) * scale)
            now = _monotonic_ns()
            if due - now <= SPIN_NS:
                while now < due:
                    now = _monotonic_ns()
                self._now_log = log_time_ns
                return due
        with self._changed:
            while True:
                if self._seek is not None:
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
                self._running = (log0, wall0, 1.0 / self._rate)
                break
        while time.monotonic_ns() < due:
            pass
        self._now_log = log_time_ns
        return due
