"""`silog index build`, `silog query` (`silog export` is in silog/cli/export.py)."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import click

from silog.cli.common import (
    EXIT_FAILURE,
    EXIT_SKIPPED_INPUT,
    EXIT_TIME_LIMIT,
    EXIT_USAGE,
    err,
    fail,
    index_option,
    main,
    progress_bar,
)
from silog.cli.logs import log_reading_options

_INDEX_OPTION = index_option()

TABLE_ROWS = 100  # the table view's default; json and csv give every row

# Added to the table view when a query joins a plan run (--run).
RUN_TABLE_COLUMNS = ["decoded_intent", "ade5", "rfs"]

WINDOW_QUERY_COLUMNS = [
    "log",
    "t_start",
    "t_end",
    "sequence_id",
    "clip_index",
    "frame_name",
    "intent",
]

# Shown in the table view of clip results; --format json/csv give every column.
CLIP_TABLE_COLUMNS = (
    "sequence_id",
    "clip_index",
    "t_anchor",
    "route_command",
    "lon_action",
    "lat_action",
    "intent",
    "intent_source",
    "speed_start",
    "speed_end",
)


@main.group()
def index() -> None:
    """Build and maintain the DuckDB index over logs."""


@index.command("build")
@click.argument("sources", nargs=-1, required=True, type=click.Path(exists=True, path_type=Path))
@_INDEX_OPTION
@click.option("--json", "as_json", is_flag=True, help="Print the report as JSON on stdout.")
@log_reading_options
def index_build(
    sources: tuple[Path, ...], index_dir: Path, as_json: bool, strict: bool, no_crc_check: bool
) -> None:
    """Index logs (files or directories, searched recursively): only new or changed logs are
    read again, and logs no longer under SOURCES leave the index. A damaged log is one located
    line and left out, a log cut short is indexed up to its cut with a warning (both exit 3;
    --strict: exit 1 before anything is written)."""
    from silog.log_reader import LogError
    from silog.queries.build import build_index, find_logs

    try:
        total = len(find_logs(sources))
    except FileNotFoundError as exc:
        fail(str(exc), EXIT_USAGE)
    with progress_bar() as bar:
        task = bar.add_task("index logs", total=total, rate="")
        read = 0

        def on_log(_path: Path, was_read: bool) -> None:
            nonlocal read
            read += int(was_read)
            bar.update(task, advance=1, rate=f"{read} read")

        try:
            report = build_index(
                sources, index_dir, on_log, check_crc=not no_crc_check, strict=strict
            )
        except LogError as exc:
            fail(str(exc))
    if as_json:
        click.echo(json.dumps(report.to_json(), indent=2))
    else:
        err.print(
            f"{report.logs} logs: {report.indexed} indexed, {report.unchanged} unchanged, "
            f"{report.removed} removed; {report.clips} clips in {index_dir} "
            f"({report.seconds:.2f} s)"
        )
    for repaired in report.repaired:
        err.print(f"[yellow]repaired:[/] {repaired}", highlight=False, soft_wrap=True)
    for warning in report.warnings:
        err.print(f"[yellow]warning:[/] {warning}", highlight=False, soft_wrap=True)
    for error in report.errors:
        err.print(f"[yellow]skipped[/] {error}", highlight=False, soft_wrap=True)
    if report.errors or report.warnings:
        sys.exit(EXIT_SKIPPED_INPUT)


@main.command()
@click.argument("expression", required=False)
@_INDEX_OPTION
@click.option("--sql", help="A full SELECT over the clips, logs and predictions tables.")
@click.option("--preset", help="A saved query (see --list-presets).")
@click.option("--list-presets", is_flag=True, help="List the saved queries and exit.")
@click.option("--limit", type=click.IntRange(min=0), help="At most this many rows.")
@click.option("--order-by", help="Comma-separated columns, '-' for descending (-speed_start).")
@click.option(
    "--format",
    "output_format",
    type=click.Choice(["table", "json", "csv"]),
    default="table",
    show_default=True,
)
@click.option("--count", is_flag=True, help="Only count the matching clips.")
@click.option(
    "--run",
    "run_name",
    help="Join this evaluated plan run (silog eval --index): its columns (ade5, rfs, "
    "decoded_intent, ...) become usable in EXPRESSION.",
)
@click.option(
    "--windows-out",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Write the clip windows (log, t_start, t_end) as JSONL for export/replay.",
)
@click.option(
    "--timeout",
    "timeout_s",
    type=click.FloatRange(min=0),
    default=10.0,
    show_default=True,
    help="Seconds the query may run (all of it); past that it is stopped with exit code 5. "
    "0: no limit.",
)
def query(
    expression: str | None,
    index_dir: Path,
    sql: str | None,
    preset: str | None,
    list_presets: bool,
    limit: int | None,
    order_by: str | None,
    output_format: str,
    count: bool,
    run_name: str | None,
    windows_out: Path | None,
    timeout_s: float,
) -> None:
    """Find clips: EXPRESSION is a SQL condition over the clips table, e.g.
    "intent='yielding' AND lon_action='decelerate'". Exit code 1 when nothing matches, 2 for a
    bad expression or SQL, an unknown --run, or no index at --index, 5 when the query ran past
    --timeout."""
    from silog.queries.presets import load_presets

    presets = load_presets() if preset or list_presets else {}
    if list_presets:
        for item in presets.values():
            click.echo(f"{item.name:28} {item.description}")
        return
    # duckdb and the engine: not needed for --list-presets
    from silog.queries.engine import IndexQuery, QueryError, QueryResult, QueryTimeoutError

    given = [x for x in (expression, sql, preset) if x]
    if len(given) != 1:
        fail("give exactly one of EXPRESSION, --sql or --preset", EXIT_USAGE)
    if preset and preset not in presets:
        fail(f"no preset {preset!r}; see --list-presets", EXIT_USAGE)
    if run_name and sql:
        fail(
            "--run joins a run onto clip filters; with --sql join the predictions table yourself",
            EXIT_USAGE,
        )
    try:
        with IndexQuery(index_dir, timeout_s=timeout_s or None) as engine:
            shown = None  # rows matched, when the table shows only the first TABLE_ROWS
            if sql:
                result = engine.select(sql, limit=limit)
                windows = result.windows() if windows_out else None
            else:
                text = presets[preset].expression if preset else str(expression)
                orders = [o.strip() for o in order_by.split(",")] if order_by else None
                if count:
                    result, windows = engine.filter(text, count=True, run=run_name), None
                else:
                    table_view = output_format == "table"
                    table_columns = list(CLIP_TABLE_COLUMNS)
                    if run_name:
                        table_columns += RUN_TABLE_COLUMNS
                    result = engine.filter(
                        text,
                        order_by=orders,
                        limit=limit if limit is not None or not table_view else TABLE_ROWS + 1,
                        columns=table_columns if table_view else None,
                        run=run_name,
                    )
                    if table_view and limit is None and len(result.rows) > TABLE_ROWS:
                        shown = engine.filter(text, count=True, run=run_name).rows[0][0]
                        result = QueryResult(result.columns, result.rows[:TABLE_ROWS])
                    windows = (
                        engine.filter(
                            text,
                            order_by=orders,
                            limit=limit,
                            columns=WINDOW_QUERY_COLUMNS,
                            run=run_name,
                        ).windows()
                        if windows_out
                        else None
                    )
    except QueryTimeoutError as exc:
        fail(str(exc), EXIT_TIME_LIMIT)
    except QueryError as exc:
        fail(str(exc), EXIT_USAGE)
    if windows is not None and windows_out is not None:
        from silog.windows import write_windows

        try:
            write_windows(windows_out, windows)
        except OSError as exc:  # it names its temporary file; the user gave windows_out
            fail(f"cannot write {windows_out}: {exc.strerror or exc}")
        click.echo(f"{len(windows)} windows written to {windows_out}", err=True)
    _print_result(result, output_format, clip_view=not sql and not count)
    if shown is not None:
        click.echo(
            f"showing {TABLE_ROWS} of {shown} clips: --limit N for more, --format json or "
            "csv for all",
            err=True,
        )
    if not count and not result.rows:
        sys.exit(EXIT_FAILURE)


def _print_result(result: Any, output_format: str, *, clip_view: bool) -> None:
    import csv

    if output_format == "json":
        click.echo(json.dumps(result.records(), indent=2, default=str))
    elif output_format == "csv":
        writer = csv.writer(sys.stdout)
        writer.writerow(result.columns)
        writer.writerows(result.rows)
    else:
        shown = [*CLIP_TABLE_COLUMNS, *RUN_TABLE_COLUMNS]
        columns = [c for c in shown if c in result.columns] if clip_view else result.columns
        records = result.records()
        click.echo(_aligned([columns, *([_cell(r[c]) for c in columns] for r in records)]))
        click.echo(f"{len(result.rows)} row{'' if len(result.rows) == 1 else 's'}", err=True)


def _aligned(lines: list[list[str]]) -> str:
    """Cells left-aligned in columns two spaces apart. Plain text rather than a rich table:
    values are printed as they are (rich would read ``[...]`` in them as markup), and the query
    does not import rich."""
    widths = [max(len(line[i]) for line in lines) for i in range(len(lines[0]))]
    return "\n".join(
        "  ".join(cell.ljust(width) for cell, width in zip(line, widths, strict=True)).rstrip()
        for line in lines
    )


def _cell(value: Any) -> str:
    if value is None:  # SQL NULL
        return "-"
    return f"{value:.2f}" if isinstance(value, float) else str(value)
