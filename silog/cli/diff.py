"""`silog diff`: compare two plan runs clip by clip, optionally as a regression gate."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import click

from silog.cli.common import (
    EXIT_FAILURE,
    EXIT_OK,
    EXIT_USAGE,
    err,
    error_text,
    fail,
    log_paths,
    main,
    out,
    progress_bar,
)
from silog.cli.logs import LogProblems, log_reading_options, read_logs

if TYPE_CHECKING:
    from silog.eval.diff import ClipDiff, DiffSummary, Gate, GateCheck, GroupSummary, PairedClip

EXIT_REGRESSION = 4


@main.command("diff")
@click.argument("logs", nargs=-1, required=True, type=click.Path(exists=True, path_type=Path))
@click.option("--a", "run_a", metavar="RUN", help="Run a, the reference (deltas are b - a).")
@click.option("--b", "run_b", metavar="RUN", help="Run b, compared against a.")
@click.option(
    "--by",
    type=click.Choice(["intent", "lon_action", "lat_action", "route"]),
    default="intent",
    show_default=True,
    help="Grouping of the per-group deltas printed (--json has them all).",
)
@click.option(
    "--worst",
    type=click.IntRange(min=0),
    default=10,
    show_default=True,
    help="List (and with --report, draw) the N clips where the runs are furthest apart.",
)
@click.option(
    "--tolerance",
    type=click.FloatRange(min=0),
    metavar="METRES",
    help="Gate: fail (exit 4) when the mean per-clip distance between the runs exceeds this.",
)
@click.option(
    "--max-regression",
    "max_regression",
    multiple=True,
    metavar="METRIC=VALUE",
    help="Gate: fail (exit 4) when b regresses by more than VALUE: ade3, ade5, fde5 (an "
    "increase in m), rfs (a drop), intent_agreement (a drop of the a/b agreement rate below "
    "1). Repeatable.",
)
@click.option(
    "--report",
    "report_dir",
    type=click.Path(file_okay=False, path_type=Path),
    help="Write an HTML report (index.html and a bird's-eye PNG per worst clip) here.",
)
@click.option(
    "--out",
    "out_log",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Write the diff as an MCAP log for viewers (/diff/a/path, /diff/b/path, /diff/clip).",
)
@log_reading_options
@click.option("--json", "as_json", is_flag=True, help="Print everything as JSON.")
def diff(
    logs: tuple[Path, ...],
    run_a: str | None,
    run_b: str | None,
    by: str,
    worst: int,
    tolerance: float | None,
    max_regression: tuple[str, ...],
    report_dir: Path | None,
    out_log: Path | None,
    strict: bool,
    no_crc_check: bool,
    as_json: bool,
) -> None:
    """Compare two plan runs clip by clip.

    \b
    silog diff LOGS... --a RUN_A --b RUN_B    two runs stored in the same logs
    silog diff A.mcap B.mcap [--a RUN] [--b RUN]
                                              one run in each of two logs of one sequence
                                              (default: the single run each log holds)

    Two files of the same sequence (by their metadata), or two files with a run left out, are
    the second form; clips are matched by frame name. Per clip: mean and 5 s endpoint distance
    between the runs, each run's ADE@3s/ADE@5s/FDE@5s against the logged future, RFS on rated
    frames (when silog.eval.rfs is installed), and whether both were conditioned on the same
    intent. Exit codes: 0 done (gate within limits), 1 failure, 2 usage error, 3 a log was
    cut short (compared up to its cut, with a warning) or, with runs in the same logs, a
    damaged log skipped (--strict: exit 1 at once), 4 the gate (--tolerance,
    --max-regression) was violated (4 wins over 3).
    """
    from silog.eval import diff as d

    gate = _gate(tolerance, max_regression)
    problems = LogProblems(strict=strict)
    check_crc = not no_crc_check
    given = log_paths(logs)
    # Summaries first, as every command reads logs: cut-short logs warn, unreadable ones skip.
    readable = read_logs(given, problems, check_crc=check_crc)
    paths = [p for p in given if p in readable]  # a log against itself stays two logs
    if problems.skipped and _two_files(logs, given):
        fail(f"two logs to compare and one is unreadable: {problems.skipped[0]}")
    pair_form = _is_pair_form(logs, paths, run_a, run_b, check_crc)
    if not pair_form and (run_a is None or run_b is None):
        fail(
            "name both runs with --a and --b (or give two logs of one sequence, one run each)",
            EXIT_USAGE,
        )
    if out_log is not None and any(_same_file(out_log, p) for p in paths):
        fail(f"--out {out_log} would overwrite an input log", EXIT_USAGE)
    try:
        with progress_bar() as bar:
            task = bar.add_task("read logs", total=len(paths), rate="")

            def on_progress(done: int, total: int) -> None:
                bar.update(task, completed=done, total=total, rate=f"{done}/{total} logs")

            if pair_form:
                pairs = d.load_log_pair(
                    paths[0], paths[1], run_a, run_b, on_progress, check_crc=check_crc
                )
            else:
                assert run_a is not None and run_b is not None
                pairs = d.load_same_logs(
                    paths,
                    run_a,
                    run_b,
                    on_progress,
                    on_damaged=problems.skip,
                    check_crc=check_crc,
                )
        frame_rfs = d.load_frame_rfs()
        diffs = d.compare(pairs, frame_rfs)
        summary = d.summarize(
            pairs,
            diffs,
            mode="logs" if pair_form else "runs",
            worst=worst,
            rfs_available=frame_rfs is not None,
        )
        checks = d.check_gate(summary, gate) if gate.active else []
    except d.AmbiguousRunError as exc:
        fail(str(exc), EXIT_USAGE)
    except d.DiffError as exc:
        fail(str(exc), EXIT_FAILURE)
    written = _write_outputs(summary, pairs, diffs, checks, report_dir, out_log, pair_form)
    passed = all(c.passed for c in checks)
    if as_json:
        document = summary.to_dict()
        document["gate"] = (
            {**gate.to_dict(), "passed": passed, "checks": [c.to_dict() for c in checks]}
            if gate.active
            else None
        )
        document["outputs"] = written
        document.update(problems.to_json())
        click.echo(json.dumps(document, indent=2, allow_nan=False))
    else:
        _print_summary(summary, by)
        _print_gate(checks)
        for kind, where in written.items():
            if where is not None:
                err.print(f"{kind}: {where}", highlight=False)
    if passed:
        problems.exit()  # 3 when a log was cut short or skipped
    raise SystemExit(EXIT_OK if passed else EXIT_REGRESSION)


def _gate(tolerance: float | None, specs: tuple[str, ...]) -> Gate:
    from silog.eval.diff import Gate, GateSpecError, parse_regression

    limits: dict[str, float] = {}
    for spec in specs:
        try:
            metric, value = parse_regression(spec)
        except GateSpecError as exc:
            fail(str(exc), EXIT_USAGE)
        if metric in limits:
            fail(f"--max-regression {metric} given twice", EXIT_USAGE)
        limits[metric] = value
    return Gate(tolerance, limits)


def _two_files(sources: tuple[Path, ...], paths: list[Path]) -> bool:
    return len(sources) == 2 and len(paths) == 2 and not any(s.is_dir() for s in sources)


def _is_pair_form(
    sources: tuple[Path, ...],
    paths: list[Path],
    run_a: str | None,
    run_b: str | None,
    check_crc: bool = True,
) -> bool:
    """Two log files with a run left out, or two logs of one sequence: one run in each."""
    from silog.eval.diff import DiffError, same_sequence

    if not _two_files(sources, paths):
        return False
    if run_a is None or run_b is None:
        return True
    try:
        return same_sequence(paths[0], paths[1], check_crc=check_crc)
    except DiffError as exc:
        fail(str(exc))


def _same_file(a: Path, b: Path) -> bool:
    return a.resolve() == b.resolve()


def _write_outputs(
    summary: DiffSummary,
    pairs: Sequence[PairedClip],
    diffs: Sequence[ClipDiff],
    checks: Sequence[GateCheck],
    report_dir: Path | None,
    out_log: Path | None,
    pair_form: bool,
) -> dict[str, str | None]:
    from silog.eval.diff import DiffError, write_diff_log

    written: dict[str, str | None] = {"report": None, "log": None}
    if report_dir is not None:
        from silog.eval.report import ReportError, write_report

        try:
            result = write_report(summary, pairs, report_dir, checks)
        except (ReportError, OSError) as exc:
            fail(f"--report: {error_text(exc)}")
        written["report"] = str(result.index)
    if out_log is not None:
        # The two-log form is one sequence: its poses come from log a alone, not twice.
        sources = [p.clip.log for p in pairs]
        try:
            result_log = write_diff_log(
                out_log, pairs, diffs, sources[:1] if pair_form else sources
            )
        except (DiffError, OSError) as exc:
            fail(f"--out: {error_text(exc)}")
        written["log"] = str(result_log.target)
    return written


# ---------------------------------------------------------------------------------------------
# Human-readable output


def _print_summary(summary: DiffSummary, by: str) -> None:
    from rich.table import Table

    from silog.eval.diff import METRIC_LABELS, METRICS

    a, b = summary.a, summary.b
    out.print(
        f"a = run {a.run!r} ({_logs_text(a.logs)}), b = run {b.run!r} ({_logs_text(b.logs)})",
        highlight=False,
    )
    out.print(
        f"{summary.clips} clips in {summary.logs} logs: runs {summary.mean_distance:.3f} m apart "
        f"on average (5 s endpoint {summary.endpoint_distance:.3f} m, largest clip "
        f"{summary.max_distance:.3f} m)",
        highlight=False,
    )
    out.print(
        f"intents agree on {summary.intent_agree}/{summary.clips} clips "
        f"({100 * summary.intent_agreement:.1f} %)",
        highlight=False,
    )
    table = Table(title="metrics (b - a)", title_justify="left")
    for column in ("metric", "a", "b", "b - a", "clips"):
        table.add_column(column, justify="left" if column == "metric" else "right")
    for metric in METRICS:
        found = summary.metrics[metric]
        if metric == "rfs" and not summary.rfs_available:
            table.add_row(METRIC_LABELS[metric], "-", "-", "silog.eval.rfs not installed", "0")
            continue
        table.add_row(
            METRIC_LABELS[metric],
            _num(found.a),
            _num(found.b),
            _num(found.delta, signed=True),
            str(found.clips),
        )
    out.print(table)
    _print_matrix(summary)
    out.print(f"by {by} (b - a):", highlight=False)
    for key, group in summary.groups[by].items():
        out.print(f"  {_group_line(key, group)}", highlight=False)
    if summary.worst:
        _print_worst(summary)


def _group_line(key: str, group: GroupSummary) -> str:
    from silog.eval.diff import METRIC_LABELS

    ade5 = group.metrics["ade5"]
    head = (
        f"{key}: ADE@5s {ade5.delta:+.2f} m on {ade5.clips} clips"
        if ade5.delta is not None
        else f"{key}: no logged future on {group.clips} clips"
    )
    extra = [
        f"{METRIC_LABELS[m]} {group.metrics[m].delta:+.2f}{'' if m == 'rfs' else ' m'}"
        + (f" on {group.metrics[m].clips}" if m == "rfs" else "")
        for m in ("ade3", "fde5", "rfs")
        if group.metrics[m].delta is not None
    ]
    tail = f"runs {group.mean_distance:.2f} m apart over {group.clips} clips"
    tail += f", intents agree {100 * group.intent_agreement:.0f} %"
    return head + " (" + ", ".join([*extra, tail]) + ")"


def _print_matrix(summary: DiffSummary) -> None:
    from rich.table import Table

    matrix = summary.matrix
    table = Table(
        title=f"intent matrix (rows a, columns b): {matrix.disagreements} disagreements",
        title_justify="left",
    )
    table.add_column("a \\ b")
    for name in matrix.intents:
        table.add_column(name, justify="right")
    for i, (name, row) in enumerate(zip(matrix.intents, matrix.counts, strict=True)):
        cells = [
            ("·" if not n else f"[bold]{n}[/]" if i == j else f"[red]{n}[/]")
            for j, n in enumerate(row)
        ]
        table.add_row(name, *cells)
    out.print(table)


def _print_worst(summary: DiffSummary) -> None:
    from rich.table import Table

    table = Table(title=f"{len(summary.worst)} clips furthest apart", title_justify="left")
    for column in ("log", "frame", "label", "intent a", "intent b", "mean m", "endpoint m"):
        table.add_column(column, justify="right" if column.endswith(" m") else "left")
    for d in summary.worst:
        table.add_row(
            Path(d.log).name,
            d.frame_name,
            d.intent or "-",
            d.intent_a,
            d.intent_b,
            f"{d.mean_distance:.3f}",
            f"{d.endpoint_distance:.3f}",
        )
    out.print(table)


def _print_gate(checks: Sequence[GateCheck]) -> None:
    if not checks:
        return
    failed = [c for c in checks if not c.passed]
    for check in checks:
        mark = "[green]pass[/]" if check.passed else "[bold red]FAIL[/]"
        out.print(f"gate {check.name}: {mark} {check.message}", highlight=False)
    if failed:
        err.print(
            f"[bold red]regression:[/] {', '.join(c.name for c in failed)} over the limit",
            highlight=False,
        )


def _logs_text(logs: tuple[str, ...]) -> str:
    return logs[0] if len(logs) == 1 else f"{len(logs)} logs"


def _num(value: float | None, signed: bool = False) -> str:
    if value is None:
        return "-"
    return f"{value:+.3f}" if signed else f"{value:.3f}"
