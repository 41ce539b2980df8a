"""`silog info`."""

from __future__ import annotations

import json
from typing import Any

import click
from rich.table import Table

from silog.cli.common import (
    fail,
    main,
    out,
)


@main.command()
@click.argument("logs", nargs=-1, required=True, type=click.Path(exists=True, dir_okay=False))
@click.option("--json", "as_json", is_flag=True, help="Print JSON on stdout.")
def info(logs: tuple[str, ...], as_json: bool) -> None:
    """Duration, time range, topics (count, rate, type), metadata and sequence of MCAP logs."""
    from silog.info import log_info
    from silog.log_reader import LogError

    results = []
    for log in logs:
        try:
            results.append(log_info(log))
        except LogError as exc:
            fail(str(exc))
    if as_json:
        click.echo(json.dumps(results[0] if len(results) == 1 else results, indent=2))
        return
    for result in results:
        _print_info(result)


def _print_info(result: dict[str, Any]) -> None:
    out.print(f"[bold]{result['path']}[/]  ({result['size_bytes'] / 1e6:.2f} MB)", highlight=False)
    out.print(f"sequence: {result['sequence_id']}")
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
