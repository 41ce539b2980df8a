"""Clip windows: ``(log, t_start, t_end)`` in seconds of log time, one JSON object per line.

``silog query --windows-out`` writes them; ``silog export`` (and later replay, plan, eval and
diff) read them. Extra keys (sequence_id, clip_index, frame_name, intent) ride along.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any


class WindowFileError(ValueError):
    def __init__(self, path: Path, line: int, message: str) -> None:
        self.path, self.line = path, line
        super().__init__(f"{path}:{line}: {message}")


# Seconds of epoch-scale log time (1.7e9 s) in a float64 are only good to ~0.24 us, so a
# window that starts or ends exactly on a message could round past it: in nanoseconds, windows
# reach half a microsecond further on both sides (log times are whole microseconds in WOD-E2E).
BOUNDARY_SLACK_NS = 500


@dataclass(frozen=True, order=True)
class Window:
    log: str
    t_start: float
    t_end: float

    @property
    def start_ns(self) -> int:
        return max(0, math.floor(self.t_start * 1e9) - BOUNDARY_SLACK_NS)

    @property
    def end_ns(self) -> int:
        return math.ceil(self.t_end * 1e9) + BOUNDARY_SLACK_NS


def write_windows(path: Path, windows: list[dict[str, Any]]) -> None:
    tmp = path.with_name(f".{path.name}.partial")
    with open(tmp, "w") as stream:
        for window in windows:
            stream.write(json.dumps(window) + "\n")
    os.replace(tmp, path)


def read_windows(path: Path) -> list[Window]:
    windows = []
    for number, text in enumerate(path.read_text().splitlines(), start=1):
        if not text.strip():
            continue
        try:
            record = json.loads(text)
        except json.JSONDecodeError as exc:
            raise WindowFileError(path, number, f"not JSON: {exc.msg}") from None
        if not isinstance(record, dict):
            raise WindowFileError(path, number, "expected a JSON object")
        log, start, end = record.get("log"), record.get("t_start"), record.get("t_end")
        if not isinstance(log, str) or not all(isinstance(v, int | float) for v in (start, end)):
            raise WindowFileError(path, number, "needs 'log' (string), 't_start' and 't_end'")
        if end < start:
            raise WindowFileError(path, number, f"t_end {end} is before t_start {start}")
        windows.append(Window(log, float(start), float(end)))
    return windows


def read_window_spans(path: Path) -> list[tuple[Path, int, int]]:
    """(log, start ns, end ns) of each window of ``path`` (WindowFileError names a bad line)."""
    return [(Path(w.log), w.start_ns, w.end_ns) for w in read_windows(path)]


def merge_overlapping(windows: list[Window]) -> list[Window]:
    """Per log, windows that overlap or touch become one (a query's clips overlap heavily)."""
    merged: list[Window] = []
    for window in sorted(windows):
        last = merged[-1] if merged else None
        if last is not None and last.log == window.log and window.t_start <= last.t_end:
            merged[-1] = Window(last.log, last.t_start, max(last.t_end, window.t_end))
        else:
            merged.append(window)
    return merged
