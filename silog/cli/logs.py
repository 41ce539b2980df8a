"""How every command that reads logs treats the bad ones, in one place: a damaged or unreadable
log is one located line and skipped (exit 3 at the end), a log cut short is read up to its cut
with a warning (exit 3), and ``--strict`` stops at the first of either (exit 1). A command
left with no readable log exits 1."""

from __future__ import annotations

import sys
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import click

from silog.cli.common import EXIT_SKIPPED_INPUT, err, fail


def log_reading_options(command: Any) -> Any:
    """--strict and --no-crc-check."""
    command = click.option(
        "--no-crc-check",
        is_flag=True,
        help="Do not check the logs' checksums (summary, data section, chunks).",
    )(command)
    return click.option(
        "--strict",
        is_flag=True,
        help="Stop at the first damaged or cut-short log instead of skipping it.",
    )(command)


@dataclass
class LogProblems:
    """The logs a command skipped (damaged, unreadable) or read only in part (cut short)."""

    strict: bool = False
    skipped: list[str] = field(default_factory=list)
    partial: list[str] = field(default_factory=list)

    def skip(self, reason: str) -> None:
        """A log that cannot be read: stop (--strict) or say so and go on."""
        if self.strict:
            fail(reason)
        err.print(f"[yellow]skipped[/] {reason}", highlight=False, soft_wrap=True)
        self.skipped.append(reason)

    def cut_short(self, warning: str) -> None:
        if self.strict:
            fail(f"{warning} (--strict)")
        err.print(f"[yellow]warning:[/] {warning}", highlight=False, soft_wrap=True)
        self.partial.append(warning)

    def to_json(self) -> dict[str, list[str]]:
        return {"skipped_logs": self.skipped, "partial_logs": self.partial}

    def exit(self) -> None:
        """Exit 3 when some log was skipped or read in part; return otherwise."""
        if self.skipped or self.partial:
            sys.exit(EXIT_SKIPPED_INPUT)


def read_logs(
    paths: Iterable[Path | str], problems: LogProblems, *, check_crc: bool = True
) -> dict[Path, Any]:
    """The summaries (silog.log_reader.LogSummary) of the readable logs among ``paths``, in
    order; the others go to ``problems``. None readable: exit 1."""
    from silog.log_reader import LogError, read_summary

    paths = list(dict.fromkeys(Path(p) for p in paths))
    summaries: dict[Path, Any] = {}
    for path in paths:
        try:
            summary = read_summary(path, check_crc=check_crc)
        except LogError as exc:
            if len(paths) == 1:  # the only log: one error line, nothing to go on with
                fail(str(exc))
            problems.skip(str(exc))
            continue
        if summary.warning is not None:
            problems.cut_short(summary.warning)
        summaries[path] = summary
    if paths and not summaries:
        fail(f"no readable log among {', '.join(map(str, paths))}")
    return summaries
