"""`silog info`."""

from __future__ import annotations

import json
from typing import Any

import click

from silog.cli.common import (
    fail,
    main,
    out,
)
from silog.cli.logs import LogProblems, log_reading_options, read_logs


@main.command()
@click.argument("logs", nargs=-1, required=True, type=click.Path(exists=True, dir_okay=False))
@click.option("--json", "as_json", is_flag=True, help="Print JSON on stdout.")
@log_reading_options
def info(logs: tuple[str, ...], as_json: bool, strict: bool, no_crc_check: bool) -> None:
    """Duration, time range, topics (count, rate, type), metadata and sequence of MCAP logs.

    A damaged log is one line naming file, byte offset and record and is left out (exit 3;
    --strict: exit 1 at once); a log cut short is read up to its cut, with a warning (exit 3);
    an empty log is shown as empty."""
    from silog.info import log_info
    from silog.log_reader import LogError

    problems = LogProblems(strict=strict)
    results = []
    for summary in read_logs(logs, problems, check_crc=not no_crc_check).values():
        try:
            results.append(log_info(summary, check_crc=not no_crc_check))
        except LogError as exc:
            problems.skip(str(exc))
    if not results:
        fail("no log could be read")
    if as_json:
        click.echo(json.dumps(results[0] if len(results) == 1 else results, indent=2))
    else:
        for result in results:
            _print_info(result)
    problems.exit()


def _print_info(result: dict[str, Any]) -> None:
    from rich.table import Table

    out.print(f"[bold]{result['path']}[/]  ({result['size_bytes'] / 1e6:.2f} MB)", highlight=False)
    out.print(f"sequence: {result['sequence_id']}")
    if result["empty"]:
        out.print("empty: the log holds no messages")
    out.print(
        f"duration: {result['duration_s']:.2f} s   time: {result['start_ns'] / 1e9:.3f} s"
        f" .. {result['end_ns'] / 1e9:.3f} s   messages: {result['message_count']}"
    )
    table = Table("topic", "type", "count", "rate (Hz)", box=None, pad_edge=False)
    for topic in result["topics"]:
        table.add_row(topic["topic"], topic["type"], str(topic["count"]), f"{topic['rate_hz']:.2f}")
    out.print(table)
    if result.get("labels"):
        for name, counts in result["labels"].items():
            line = ", ".join(f"{k} {v}" for k, v in counts.items())
            out.print(f"[bold]{name}[/]: {line}", highlight=False)
    for name, values in result["metadata"].items():
        out.print(f"[bold]metadata {name}[/]")
        for key, value in values.items():
            out.print(f"  {key}: {value}", highlight=False)
