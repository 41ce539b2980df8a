"""`silog eval`: metrics of plan runs over logs, stored in the index for queries."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from silog.cli.common import (
    EXIT_USAGE,
    err,
    fail,
    frames_matching,
    index_option,
    log_paths,
    main,
    out,
    progress_bar,
    window_spans,
)
from silog.cli.logs import LogProblems, log_reading_options, read_logs

if TYPE_CHECKING:
    from silog.eval.collect import EvalClip
    from silog.eval.no_camera import NoCameraBaseline

SHOWN = (
    ("ade3", "ADE@3s"),
    ("ade5", "ADE@5s"),
    ("fde3", "FDE@3s"),
    ("fde5", "FDE@5s"),
    ("rfs", "RFS"),
    ("inside_trust_region", "in TR"),
    ("intent_correct", "intent acc"),
)


@main.command(name="eval")
@click.argument("logs", nargs=-1, required=True, type=click.Path(exists=True, path_type=Path))
@click.option("--run", "runs", multiple=True, required=True, help="Plan run(s) to evaluate.")
@click.option("--query", help="Only the clips matching this index filter expression.")
@click.option(
    "--windows",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    help="Only clips inside these windows (silog query --windows-out).",
)
@click.option(
    "--by",
    multiple=True,
    type=click.Choice(["intent", "meta_action", "lon_action", "lat_action", "route", "cluster"]),
    help="Also break the metrics down by this (repeatable).",
)
@index_option("Index for --query and for storing the per-clip results")
@click.option(
    "--store/--no-store",
    default=True,
    show_default=True,
    help="Store per-clip results in the index's predictions table when the index exists.",
)
@click.option(
    "--no-camera-baseline",
    "no_camera_logs",
    multiple=True,
    type=click.Path(exists=True, path_type=Path),
    help="Training logs (files or directories, repeatable) to fit a learned baseline on that "
    "sees the ego past and route but no camera; shown as the no_camera baseline.",
)
@log_reading_options
@click.option("--json", "as_json", is_flag=True, help="Print the report as JSON on stdout.")
def evaluate(
    logs: tuple[Path, ...],
    runs: tuple[str, ...],
    query: str | None,
    windows: Path | None,
    by: tuple[str, ...],
    index_dir: Path,
    store: bool,
    no_camera_logs: tuple[Path, ...],
    strict: bool,
    no_crc_check: bool,
    as_json: bool,
) -> None:
    """Score plan runs (silog plan) against the logged future, the raters and the labels,
    next to constant-velocity and constant-turn-rate baselines on the same clips.

    Per run: ADE/FDE at 3 s and 5 s, the Rater Feedback Score and trust-region rate on rated
    frames, the leaderboard's cluster-averaged RFS with its ADE tie-breaker, decoded-intent
    accuracy, and with intent sweeps their faithfulness (against the labeler's ceiling) and
    diversity. Results go to the index (silog query "ade5 > 2" --run NAME).

    --no-camera-baseline fits a ridge/softmax baseline on the past and route of other logs'
    clips: what a planner does better than it must come from the cameras. Where the clips hold
    counterfactual decision clips, every row also gets the pair accuracy.

    A damaged or unreadable log is skipped with a located line (exit 3; --strict: exit 1 at
    once); a log cut short by a crash is scored up to its cut, with a warning (exit 3)."""
    from silog.eval.collect import EvalInputError, collect
    from silog.eval.evaluate import evaluate_run

    if query is not None and windows is not None:
        fail("use --query or --windows, not both", EXIT_USAGE)
    problems = LogProblems(strict=strict)
    check_crc = not no_crc_check
    # Summaries first, as every command reads logs: cut-short logs warn, unreadable ones skip.
    paths = list(read_logs(log_paths(logs), problems, check_crc=check_crc))
    training = (
        list(read_logs(log_paths(no_camera_logs), problems, check_crc=check_crc))
        if no_camera_logs
        else []
    )
    runs = tuple(dict.fromkeys(runs))
    with progress_bar() as bar:
        task = bar.add_task("read logs", total=len(paths), rate="")
        read = 0

        def on_log(_path: Path, count: int) -> None:
            nonlocal read
            read += count
            bar.update(task, advance=1, rate=f"{read} clips")

        try:
            clips = collect(paths, runs, on_log, on_damaged=problems.skip, check_crc=check_crc)
        except EvalInputError as exc:
            fail(str(exc))
    clips = _select(clips, query, windows, index_dir)
    no_camera, fitted = (
        _fit_no_camera(training, clips, problems, check_crc) if training else (None, None)
    )
    reports = {}
    rows_by_run = {}
    for run in runs:
        try:
            rows, report = evaluate_run(clips, run, by, no_camera)
        except EvalInputError as exc:
            fail(str(exc))
        reports[run] = report
        rows_by_run[run] = rows
    stored = {}
    if store:
        from silog.queries.build import store_predictions  # duckdb, only when storing
        from silog.queries.database import DATABASE

        if (index_dir / DATABASE).is_file():
            for run, rows in rows_by_run.items():
                stored[run] = store_predictions(index_dir, run, _prediction_table(run, rows))
    result: dict[str, Any] = {
        "clips": len(clips),
        "runs": reports,
        "stored_in_index": stored,
        **problems.to_json(),
    }
    if fitted is not None:
        result["no_camera_baseline"] = fitted
    if as_json:
        click.echo(json.dumps(result, indent=1))
    else:
        _print_reports(reports, by)
        for run, count in stored.items():
            err.print(
                f"{count} clips of run {run!r} stored in {index_dir} "
                f'(silog query "ade5 > 2" --run {run} --index {index_dir})'
            )
    problems.exit()


def _fit_no_camera(
    training: list[Path], clips: list[EvalClip], problems: LogProblems, check_crc: bool
) -> tuple[NoCameraBaseline, dict[str, Any]]:
    """The no-camera baseline fitted on the training logs' usable clips, and what to report
    about the fit; a warning when evaluated sequences were trained on (an in-sample row)."""
    from silog.eval.collect import EvalInputError, training_clips
    from silog.eval.evaluate import fit_no_camera
    from silog.logformat.taxonomy import INTENTS

    with progress_bar() as bar:
        task = bar.add_task("read training logs", total=len(training), rate="")
        usable = 0

        def on_log(_path: Path, count: int) -> None:
            nonlocal usable
            usable += count
            bar.update(task, advance=1, rate=f"{usable} usable clips")

        try:
            train = training_clips(training, on_log, on_damaged=problems.skip, check_crc=check_crc)
        except EvalInputError as exc:
            problem = exc
        else:
            problem = None
    if problem is not None:  # after the bar, so the error is the last line
        fail(f"--no-camera-baseline: {problem}")
    try:
        model = fit_no_camera(train)
    except EvalInputError as exc:
        fail(f"--no-camera-baseline: {exc}")
    seen = {c.sequence_id for c in train}
    overlap = {c.sequence_id for c in clips} & seen
    if overlap:
        err.print(
            f"[yellow]warning:[/] {len(overlap)} evaluated sequences are also in the "
            "--no-camera-baseline training logs: the no_camera row is partly in-sample",
            highlight=False,
        )
    return model, {
        "training_logs": len(training),
        "samples": model.samples,
        "intent_samples": model.intent_samples,
        "intents": [INTENTS[k] for k in model.intent_classes],
        "ridge_penalty": model.ridge_penalty,
        "intent_penalty": model.intent_penalty,
        "holdout": model.holdout,
        "evaluated_sequences_in_training": len(overlap),
    }


def _select(clips: list[Any], query: str | None, windows: Path | None, index_dir: Path) -> list:
    if query is None and windows is None:
        return clips
    if query is not None:
        names = frames_matching(query, index_dir)
        chosen = [c for c in clips if c.frame_name in names]
    else:
        by_log: dict[Path, list[tuple[int, int]]] = {}
        for log, start, end in window_spans(windows):  # type: ignore[arg-type]
            by_log.setdefault(log.resolve(), []).append((start, end))
        resolved = {path: path.resolve() for path in {c.log for c in clips}}
        chosen = [
            c
            for c in clips
            if any(start <= c.time_ns <= end for start, end in by_log.get(resolved[c.log], ()))
        ]
    if not chosen:
        fail("the selection matches no clip of these logs", EXIT_USAGE)
    return chosen


def _prediction_table(run: str, rows: list[Any]) -> Any:
    import pyarrow as pa

    from silog.queries.tables import PREDICTIONS

    def value(row: Any, name: str) -> Any:
        return row.values.get(name)

    def flag(row: Any, name: str) -> bool | None:
        v = row.values.get(name)
        return None if v is None else bool(v)

    records = []
    for row in rows:
        clip, plan = row.clip, row.clip.plans[run]
        records.append(
            {
                "run": run,
                "checkpoint": plan.checkpoint_hash,
                "log": str(clip.log.resolve()),  # absolute, like the clips table's
                "log_key": clip.log_key,
                "frame_name": clip.frame_name,
                "clip_index": clip.clip_index,
                "planned_intent": plan.intent,
                "decoded_intent": plan.decoded_intent,
                "intent_correct": flag(row, "intent_correct"),
                "parse_ok": plan.parse_ok,
                "ade3": value(row, "ade3"),
                "ade5": value(row, "ade5"),
                "fde3": value(row, "fde3"),
                "fde5": value(row, "fde5"),
                "rfs": value(row, "rfs"),
                "inside_trust_region": flag(row, "inside_trust_region"),
                "top_rated_ade5": value(row, "top_rated_ade5"),
                "rfs_best_intent": value(row, "rfs_best_intent"),
                "rfs_decoded_intent": value(row, "rfs_decoded_intent"),
                "mped5": value(row, "mped5"),
                "distilled": plan.distilled,
                "guidance_scale": plan.guidance_scale,
            }
        )
    return pa.Table.from_pylist(records, schema=PREDICTIONS)


def _cell(value: Any, name: str) -> str:
    if value is None:
        return "-"
    if name in ("inside_trust_region", "intent_correct"):
        return f"{value:.1%}"
    return f"{value:.3f}"


def _print_reports(reports: dict[str, dict[str, Any]], by: tuple[str, ...]) -> None:
    from rich.table import Table

    table = Table(title="overall", title_justify="left")
    table.add_column("")
    table.add_column("clips", justify="right")
    for _, label in SHOWN:
        table.add_column(label, justify="right")
    first = next(iter(reports.values()))
    for name, summary in first["baselines"].items():
        table.add_row(name, str(summary["clips"]), *(_cell(summary.get(k), k) for k, _ in SHOWN))
    for run, report in reports.items():
        summary = report["overall"]
        table.add_row(
            f"[bold]{run}[/]", str(summary["clips"]), *(_cell(summary.get(k), k) for k, _ in SHOWN)
        )
    out.print(table)
    if any("pair_accuracy" in report for report in reports.values()):
        _print_pairs(first["baselines"], reports)
    for run, report in reports.items():
        board = report["leaderboard"]
        if board is not None:
            clusters = ", ".join(f"{k} {v:.2f}" for k, v in board["per_cluster"].items())
            out.print(
                f"{run}: leaderboard RFS {board['average_score']:.3f} (cluster mean; frame mean "
                f"{board['frame_mean']:.3f}), tie-breaker ADE@5s {board['tie_breaker_ade5']:.3f}"
                f" — {clusters}",
                highlight=False,
            )
        sweep = report["sweep"]
        if sweep is not None:
            f = sweep["faithfulness"]
            ceiling = sweep["labeler_ceiling"]
            out.print(
                f"{run}: intent-sweep faithfulness {f['macro']:.1%} macro over "
                f"{len(f['per_intent'])} intents (lon {f['macro_lon']:.1%}, lat "
                f"{f['macro_lat']:.1%})"
                + (f"; labeler ceiling on ground truth {ceiling['macro']:.1%}" if ceiling else "")
                + (
                    f"; mode diversity {report['overall']['mped5']:.2f} m; multi-plan RFS best "
                    f"{report['overall']['rfs_best_intent']:.3f} / decoded "
                    f"{report['overall']['rfs_decoded_intent']:.3f}"
                    if report["overall"].get("rfs_best_intent") is not None
                    else ""
                ),
                highlight=False,
            )
        for grouping in by:
            group_table = Table(title=f"{run} by {grouping}", title_justify="left")
            group_table.add_column(grouping)
            group_table.add_column("clips", justify="right")
            for _, label in SHOWN:
                group_table.add_column(label, justify="right")
            for name, summary in report["groups"][grouping].items():
                group_table.add_row(
                    name, str(summary["clips"]), *(_cell(summary.get(k), k) for k, _ in SHOWN)
                )
            out.print(group_table)


def _print_pairs(baselines: dict[str, dict[str, Any]], reports: dict[str, dict[str, Any]]) -> None:
    """Counterfactual pair accuracy and its two parts per baseline and run, with one column
    per group family."""
    from rich.table import Table

    rows = {name: summary["pair_accuracy"] for name, summary in baselines.items()}
    rows.update({f"[bold]{run}[/]": report["pair_accuracy"] for run, report in reports.items()})
    families = sorted({f for pairs in rows.values() for f in pairs["per_family"]})
    table = Table(title="counterfactual pairs", title_justify="left")
    table.add_column("")
    for label in ("pairs", "pair acc", "intents right", "plans closer", *families):
        table.add_column(label, justify="right")

    def share(value: float | None) -> str:
        return "-" if value is None else f"{value:.1%}"

    for name, pairs in rows.items():
        per_family = pairs["per_family"]
        table.add_row(
            name,
            str(pairs["pairs"]),
            share(pairs["accuracy"]),
            share(pairs["intent_accuracy"]),
            share(pairs["plan_accuracy"]),
            *(share(per_family[f]["accuracy"]) if f in per_family else "-" for f in families),
        )
    out.print(table)
    first = next(iter(rows.values()))
    if first["unpaired_decision_clips"] or first["ambiguous_decision_clips"]:
        out.print(
            f"decision clips left out of pairs: {first['unpaired_decision_clips']} without a "
            f"partner variant, {first['ambiguous_decision_clips']} at a moment with a repeated "
            "variant",
            highlight=False,
        )
