"""What a log holds and where: the result of reading its summary section or of scanning its
data section, the same shape either way, so nothing downstream asks which it was."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from mcap.records import Channel, ChunkIndex, Schema, Statistics


@dataclass(frozen=True)
class LooseRun:
    """Consecutive records outside chunks holding messages (an unchunked log), read as one
    uncompressed block: ``length`` bytes of whole records from ``offset``."""

    offset: int
    length: int
    message_start_time: int
    message_end_time: int
    channel_ids: frozenset[int]


@dataclass(frozen=True)
class Recovery:
    """A log cut short (a recorder killed before it wrote the summary): what was readable."""

    cut_at: int  # where the first incomplete record starts (or the file ends)
    cut_kind: str  # what the incomplete record was ("end of file" when it ended cleanly)
    file_size: int
    messages: int  # messages recovered

    def describe(self) -> str:
        lost = self.file_size - self.cut_at
        what = (
            f"{lost} bytes of an incomplete {self.cut_kind} record lost" if lost else ("no footer")
        )
        return (
            f"cut short at byte {self.cut_at} ({what}): read up to there, "
            f"{self.messages} messages recovered"
        )


@dataclass(frozen=True)
class LogSummary:
    """A log's summary. ``statistics`` is the file's own where it has a usable one, else
    counted from its records; ``chunk_indexes`` likewise (a scan builds them, without message
    index offsets)."""

    path: Path
    size: int
    statistics: Statistics
    channels: dict[int, Channel]
    schemas: dict[int, Schema]
    metadata: dict[str, dict[str, str]]
    chunk_indexes: list[ChunkIndex]
    loose_runs: list[LooseRun] = field(default_factory=list)
    # First and last log time per channel where known without reading messages.
    channel_ranges: dict[int, tuple[int, int]] = field(default_factory=dict)
    # The channels each chunk holds (by chunk offset) where known: a topic filter skips the rest.
    chunk_channels: dict[int, frozenset[int]] = field(default_factory=dict)
    attachment_count: int = 0
    recovery: Recovery | None = None
    indexed: bool = True  # read through the summary section (False: the data section scanned)

    @property
    def sequence_id(self) -> str | None:
        """The sequence the log holds, as its writer recorded it (None: not recorded)."""
        for record in ("silog", "wod"):
            value = self.metadata.get(record, {}).get("sequence_id")
            if value:
                return value
        return None

    @property
    def empty(self) -> bool:
        return self.statistics.message_count == 0

    @property
    def warning(self) -> str | None:
        """The line to show for a log read only in part, or None."""
        if self.recovery is None:
            return None
        return f"{self.path}: {self.recovery.describe()}"
