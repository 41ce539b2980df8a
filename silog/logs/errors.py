"""The errors of reading a log. Every one names the file; damage also names the byte offset and
the kind of record, so a user can look at the spot (``xxd -s OFFSET``)."""

from __future__ import annotations

import os


class LogError(Exception):
    """A file that is not a readable MCAP log (missing, not MCAP, damaged)."""


class DamagedLogError(LogError):
    """A log whose bytes contradict themselves: a record that does not parse, a checksum that
    does not match, a summary that disagrees with the records it describes."""

    def __init__(self, path: str | os.PathLike[str], offset: int, kind: str, reason: str) -> None:
        self.path = os.fspath(path)
        self.offset = offset
        self.kind = kind
        self.reason = reason
        super().__init__(f"{self.path}: damaged at byte {offset} ({kind}): {reason}")


class RecordError(ValueError):
    """A record body that does not parse; the caller knows where the record lies and turns
    this into a DamagedLogError. ``at``: where the bad record starts, relative to the bytes
    parsed, when a walk over several records found it."""

    def __init__(self, reason: str, at: int | None = None) -> None:
        super().__init__(reason)
        self.at = at
