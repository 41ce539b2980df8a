"""One entry point for a log's summary: the indexed fast path where the summary section covers
the log, the streamed scan where it does not (or the file was cut short)."""

from __future__ import annotations

import os
from pathlib import Path

from silog.logs.errors import DamagedLogError, LogError
from silog.logs.indexed import (
    SummarySection,
    indexed_summary,
    read_footer,
    read_summary_section,
)
from silog.logs.layout import LogSummary
from silog.logs.records import HEADER, MAGIC, RECORD_HEAD, kind_of
from silog.logs.scan import scan_log


def load_summary(path: str | os.PathLike[str], *, check_crc: bool = True) -> LogSummary:
    """The summary of the log at ``path``. Raises LogError for a file that is missing or not
    MCAP, DamagedLogError (a LogError) for one that contradicts itself. A file cut short is no
    error: its summary says what was recovered (``recovery``)."""
    path = Path(path)
    if not path.is_file():
        raise LogError(f"{path}: {'is not a file' if path.exists() else 'does not exist'}")
    try:
        with open(path, "rb") as stream:
            return _load(stream.fileno(), path, check_crc)
    except OSError as exc:
        raise LogError(f"{path}: cannot read: {exc.strerror or exc}") from None


def _load(fd: int, path: Path, check_crc: bool) -> LogSummary:
    size = os.fstat(fd).st_size
    if os.pread(fd, len(MAGIC), 0) != MAGIC:
        raise LogError(f"{path}: not an MCAP file (it does not start with the MCAP magic)")
    first = os.pread(fd, RECORD_HEAD.size, len(MAGIC))
    if len(first) == RECORD_HEAD.size and first[0] != HEADER:
        raise DamagedLogError(path, len(MAGIC), kind_of(first[0]), "the first record is no Header")
    found = read_footer(fd, path, size)
    if found is None:  # no footer: a recorder that stopped before the summary
        return scan_log(path, size, complete=False, check_crc=check_crc)
    footer, footer_at = found
    section = read_summary_section(fd, path, footer, footer_at, check_crc)
    if section.covers():
        return indexed_summary(fd, path, size, section, check_crc)
    scanned = scan_log(path, size, complete=True, check_crc=check_crc)
    _agrees(path, section, scanned)
    return scanned


def _agrees(path: Path, section: SummarySection, scanned: LogSummary) -> None:
    """What a partial summary section says must match what the scan found (a cheap check
    that catches a damaged summary in a file without a summary CRC)."""
    # A schema or channel without messages may be in the summary alone (a writer registers
    # them lazily in the data section): it is taken from there.
    for schema_id, schema in section.schemas.items():
        if scanned.schemas.setdefault(schema_id, schema) != schema:
            raise DamagedLogError(
                path,
                section.footer.summary_start,
                "Schema",
                f"the summary's schema {schema_id} ({schema.name}) differs from the data section's",
            )
    for channel_id, channel in section.channels.items():
        if scanned.channels.setdefault(channel_id, channel) != channel:
            raise DamagedLogError(
                path,
                section.channels_at[channel_id],
                "Channel",
                f"the summary's channel {channel_id} ({channel.topic}) differs from the data "
                "section's",
            )
    stats = section.statistics
    if stats is None:
        return
    found = scanned.statistics
    for name in ("message_count", "channel_count", "schema_count", "chunk_count"):
        if getattr(stats, name) != getattr(found, name):
            raise DamagedLogError(
                path,
                section.statistics_at,
                "Statistics",
                f"its {name.replace('_', ' ')} "
                f"{getattr(stats, name)} differs from the data section's {getattr(found, name)}",
            )
    recorded = {k: v for k, v in stats.channel_message_counts.items() if v}
    if recorded and recorded != found.channel_message_counts:
        raise DamagedLogError(
            path,
            section.statistics_at,
            "Statistics",
            "its per-channel message counts differ from the data section's",
        )
