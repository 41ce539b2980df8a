"""Live replay control from the terminal: space pauses and resumes, the right arrow steps one
message, up and down double and halve the rate. The terminal is put in cbreak mode while the
replay runs and given back as it was."""

from __future__ import annotations

import contextlib
import os
import sys
import threading
from collections.abc import Iterator
from contextlib import AbstractContextManager

from silog.replay.clock import MAX_RATE, UNPACED, ReplayClock


def next_rate(rate: float, faster: bool) -> float:
    """Up doubles the rate and down halves it, within [0.01, MAX_RATE]; down from max goes to
    MAX_RATE."""
    if rate == UNPACED:
        return UNPACED if faster else MAX_RATE
    return min(max(rate * (2.0 if faster else 0.5), 0.01), MAX_RATE)


def keyboard_controls(clock: ReplayClock) -> AbstractContextManager[None]:
    """Space pauses/resumes, right arrow steps, up/down double/halve the rate (on a tty)."""
    if not sys.stdin.isatty():
        return contextlib.nullcontext()
    return _controls(clock)


@contextlib.contextmanager
def _controls(clock: ReplayClock) -> Iterator[None]:
    import select
    import termios
    import tty

    fd = sys.stdin.fileno()
    saved = termios.tcgetattr(fd)
    done = threading.Event()

    def read_keys() -> None:
        buffer = ""
        while not done.is_set():
            if not select.select([fd], [], [], 0.1)[0]:
                continue
            buffer += os.read(fd, 8).decode(errors="ignore")
            while buffer:
                if buffer.startswith(" "):
                    clock.toggle()
                    buffer = buffer[1:]
                elif buffer.startswith("\x1b[C"):
                    clock.step()
                    buffer = buffer[3:]
                elif buffer.startswith(("\x1b[A", "\x1b[B")):
                    faster = buffer.startswith("\x1b[A")
                    clock.set_rate(next_rate(clock.status().rate, faster))
                    buffer = buffer[3:]
                elif buffer.startswith("\x1b") and len(buffer) < 3:
                    break
                else:
                    buffer = buffer[1:]

    tty.setcbreak(fd)
    thread = threading.Thread(target=read_keys, daemon=True)
    thread.start()
    try:
        yield
    finally:
        done.set()
        thread.join()
        termios.tcsetattr(fd, termios.TCSADRAIN, saved)
