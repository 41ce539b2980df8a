"""``silog export recover``: a complete, indexed copy of a log, what ``mcap recover`` does.

For a log cut short by a crash (no summary, a last chunk cut in half) the copy holds every
message and metadata record up to the last complete record; for a valid log without a summary
or indexes it is the same log, indexed. A damaged log is refused, never rewritten under a
fresh checksum. The copy appears under its name only when complete (temp file, then rename);
the source is only read.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from silog.log_reader import LogSummary, iter_raw_messages, read_summary
from silog.logformat.log_writer import LogWriter


class RecoverTargetError(ValueError):
    """The copy would overwrite its source."""


@dataclass(frozen=True)
class RecoveredLog:
    source: Path
    target: Path
    messages: int
    metadata: int
    summary: LogSummary  # the source's, with ``recovery`` set where it was cut short

    def to_json(self) -> dict[str, object]:
        recovery = self.summary.recovery
        return {
            "source": str(self.source),
            "target": str(self.target),
            "messages": self.messages,
            "metadata": self.metadata,
            "cut_short": recovery.__dict__ if recovery else None,
            "attachments_left_out": self.summary.attachment_count,
        }


def recover_log(
    source: Path, target: Path, *, compression: str = "none", check_crc: bool = True
) -> RecoveredLog:
    """Copy what ``source`` holds into the complete log ``target``. Raises LogError for a
    source that is missing or damaged, RecoverTargetError for a target that is the source."""
    if target.exists() and target.resolve() == source.resolve():
        raise RecoverTargetError(f"{target}: the copy would overwrite its source")
    summary = read_summary(source, check_crc=check_crc)
    messages = 0
    with LogWriter(target, compression=compression) as log:
        for schema, channel, message in iter_raw_messages(summary, check_crc=check_crc):
            log.copy_message(schema, channel, message)
            messages += 1
        for name, data in summary.metadata.items():
            log.add_metadata(name, data)
    return RecoveredLog(source, target, messages, len(summary.metadata), summary)
