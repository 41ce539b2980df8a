"""The ``silog`` command line. Exit codes: 0 success, 1 failure, 2 usage error,
3 finished but some input records were skipped (details in the report)."""

from __future__ import annotations

import json
import os
import sys
from collections import Counter
from pathlib import Path
from typing import Any

import click
from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TaskID,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Table

from silog import __version__

EXIT_OK, EXIT_FAILURE, EXIT_USAGE, EXIT_SKIPPED_INPUT = 0, 1, 2, 3

# Off a terminal rich would wrap at 80 columns; logs and pipes get wide lines instead.
err = Console(stderr=True, width=None if sys.stderr.isatty() else 160)
out = Console(width=None if sys.stdout.isatty() else 160)


def _fail(message: str, code: int = EXIT_FAILURE) -> None:
    err.print(f"[bold red]error:[/] {message}", highlight=False)
    sys.exit(code)


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="silog")
def main() -> None:
    """silog: WOD-E2E driving logs as MCAP, with SI annotations, index, planner and replay."""


# ---------------------------------------------------------------------------------------- synth
@main.group()
def synth() -> None:
    """Generate synthetic datasets (no licence or download needed)."""


def _parse_size(_ctx: click.Context, _param: click.Parameter, value: str | None) -> Any:
    if value is None:
        return None
    try:
        width, height = (int(v) for v in value.lower().split("x"))
    except ValueError:
        raise click.BadParameter("expected WxH, e.g. 972x1079") from None
    return (width, height)


@synth.command("wod")
@click.option(
    "--out",
    "out_dir",
    type=click.Path(file_okay=False, path_type=Path),
    required=True,
    help="Directory for the shards, side files and ground truth.",
)
@click.option(
    "--split", type=click.Choice(["training", "val", "test"]), default="val", show_default=True
)
@click.option("--sequences", type=click.IntRange(min=1), default=4, show_default=True)
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--shards", type=click.IntRange(min=1), default=2, show_default=True)
@click.option(
    "--frames",
    "frames_per_sequence",
    type=click.IntRange(min=1),
    default=None,
    help="Frames per sequence at 10 Hz (default: a short sequence).",
)
@click.option(
    "--image-size",
    callback=_parse_size,
    default=None,
    help="FRONT camera size WxH; 972x1079 is the real size.",
)
@click.option(
    "--sensor-noise",
    type=click.FloatRange(0, 64),
    default=0.0,
    show_default=True,
    help="Camera noise sigma in 8-bit levels; about 12 gives JPEGs as large as real ones.",
)
@click.option("--json", "as_json", is_flag=True, help="Print a JSON summary on stdout.")
def synth_wod(
    out_dir: Path,
    split: str,
    sequences: int,
    seed: int,
    shards: int,
    frames_per_sequence: int | None,
    image_size: tuple[int, int] | None,
    sensor_noise: float,
    as_json: bool,
) -> None:
    """Write WOD-E2E shards of procedural driving scenes, in the exact released format."""
    from silog.synth import SynthConfig, generate_wod_split

    overrides: dict[str, Any] = {}
    if frames_per_sequence is not None:
        overrides["frames_per_sequence"] = frames_per_sequence
    if image_size is not None:
        overrides["image_size"] = image_size
    try:
        config = SynthConfig(
            out_dir=out_dir,
            split=split,
            sequences=sequences,
            seed=seed,
            shards=shards,
            sensor_noise=sensor_noise,
            **overrides,
        )
    except ValueError as exc:
        _fail(str(exc), EXIT_USAGE)
    with _progress() as bar:
        task = bar.add_task("synth frames", total=None, rate="")

        def on_progress(done: int, total: int) -> None:
            bar.update(task, completed=done, total=total)

        try:
            summary = generate_wod_split(config, progress=on_progress)
        except ValueError as exc:
            _fail(str(exc), EXIT_USAGE)
    result = {
        "shards": [str(p) for p in summary.shard_paths],
        "ground_truth": str(summary.ground_truth_path),
        "side_files": [str(p) for p in summary.side_files],
        "sequences": len(summary.sequence_ids),
        "frames": summary.frame_count,
        "intent_counts": summary.intent_counts,
    }
    if as_json:
        click.echo(json.dumps(result, indent=2))
    else:
        err.print(
            f"wrote {len(summary.shard_paths)} shards, {summary.frame_count} frames of "
            f"{len(summary.sequence_ids)} sequences to {out_dir}"
        )


def _annotation_options(names: tuple[str, ...]) -> Any:
    """--annotator, --labels and the VLM client settings, shared by convert and annotate
    (VLM defaults come from the environment)."""

    def decorate(command: Any) -> Any:
        return _labels_options(names)(_vlm_options(command))

    return decorate


def _labels_options(names: tuple[str, ...]) -> Any:
    def decorate(command: Any) -> Any:
        command = click.option(
            "--labels",
            type=click.Path(exists=True, dir_okay=False, path_type=Path),
            help="JSONL of labels keyed by frame name, for --annotator import.",
        )(command)
        return click.option(
            "--annotator",
            type=click.Choice(list(names)),
            default="rules",
            show_default=True,
            help="Who labels the 2 Hz clips on /label/clip.",
        )(command)

    return decorate


def _vlm_options(command: Any) -> Any:
    options = [
        click.option(
            "--vlm-base-url",
            help="OpenAI-compatible API base URL "
            "(default: $SILOG_VLM_BASE_URL or $OPENAI_BASE_URL).",
        ),
        click.option("--vlm-model", help="Model name (default: $SILOG_VLM_MODEL)."),
        click.option(
            "--vlm-concurrency",
            type=click.IntRange(min=1),
            default=4,
            show_default=True,
            help="Requests in flight at once.",
        ),
        click.option(
            "--vlm-timeout",
            type=click.FloatRange(min=0.1),
            default=60.0,
            show_default=True,
            help="Seconds per request.",
        ),
        click.option("--vlm-retries", type=click.IntRange(min=0), default=3, show_default=True),
        click.option(
            "--vlm-cache",
            type=click.Path(file_okay=False, path_type=Path),
            help="Directory caching answers by frame, so a rerun does not pay twice.",
        ),
    ]
    for option in reversed(options):
        command = option(command)
    return command


def _annotator_choice(name: str, labels: Path | None, vlm: dict[str, Any]) -> Any:
    from silog.annotate.choice import AnnotatorChoice
    from silog.annotate.vlm import VlmConfig

    try:
        config = None
        if name == "vlm":
            overrides = {
                "base_url": vlm["vlm_base_url"],
                "model": vlm["vlm_model"],
                "concurrency": vlm["vlm_concurrency"],
                "timeout_s": vlm["vlm_timeout"],
                "retries": vlm["vlm_retries"],
                "cache_dir": vlm["vlm_cache"],
            }
            config = VlmConfig.from_env(**{k: v for k, v in overrides.items() if v is not None})
        return AnnotatorChoice(name, labels, config)
    except ValueError as exc:  # LabelFileError included: it names file and line
        _fail(
            str(exc),
            EXIT_USAGE if "needs --labels" in str(exc) or "only used" in str(exc) else EXIT_FAILURE,
        )


# -------------------------------------------------------------------------------------- convert
@main.group()
def convert() -> None:
    """Convert datasets into silog MCAP logs."""


def _parse_cameras(_ctx: click.Context, _param: click.Parameter, values: tuple[str, ...]) -> Any:
    from converters.wod.frame import CameraName

    if not values:
        return tuple(CameraName)[1:]
    names = [n.strip().lower() for v in values for n in v.split(",") if n.strip()]
    known = {c.slug: c for c in CameraName if c is not CameraName.UNKNOWN}
    unknown = [n for n in names if n not in known]
    if unknown:
        raise click.BadParameter(f"unknown camera {unknown[0]!r}; choose from {', '.join(known)}")
    return tuple(known[n] for n in dict.fromkeys(names))


@convert.command("wod")
@click.argument("sources", nargs=-1, required=True, type=click.Path(exists=True, path_type=Path))
@click.option(
    "--out",
    "out_dir",
    type=click.Path(file_okay=False, path_type=Path),
    required=True,
    help="Directory for the logs (one <sequence id>.mcap per sequence).",
)
@click.option(
    "--cameras",
    multiple=True,
    callback=_parse_cameras,
    help="Cameras to keep, comma-separated (default: all 8).",
)
@click.option(
    "--workers",
    type=click.IntRange(min=1),
    default=1,
    show_default=True,
    help="Sequences converted in parallel.",
)
@click.option("--resume", is_flag=True, help="Skip sequences whose log is already complete.")
@click.option("--strict", is_flag=True, help="Fail on the first bad record instead of skipping.")
@click.option(
    "--compression",
    type=click.Choice(["none", "lz4", "zstd"]),
    default="none",
    show_default=True,
    help="MCAP chunk compression.",
)
@click.option(
    "--split",
    type=click.Choice(["training", "val", "test"]),
    default=None,
    help="Split name (default: from the shard file names).",
)
@click.option(
    "--scenario-clusters",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    help="val_sequence_name_to_scenario_cluster.json (default: found beside the shards).",
)
@click.option(
    "--submission-frames",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    help="test_sequence_frames_for_submission.json (default: found beside the shards).",
)
@_annotation_options(("rules", "import", "vlm", "none"))
@click.option("--json", "as_json", is_flag=True, help="Print the report as JSON on stdout.")
def convert_wod_command(
    sources: tuple[Path, ...],
    out_dir: Path,
    cameras: tuple[Any, ...],
    workers: int,
    resume: bool,
    strict: bool,
    compression: str,
    split: str | None,
    scenario_clusters: Path | None,
    submission_frames: Path | None,
    annotator: str,
    labels: Path | None,
    as_json: bool,
    **vlm: Any,
) -> None:
    """Convert WOD-E2E TFRecord shards (files or directories) into one MCAP log per sequence."""
    from converters.wod.convert import ConvertOptions, convert_wod
    from converters.wod.issues import StrictModeError

    choice = _annotator_choice(annotator, labels, vlm)
    options = ConvertOptions(
        out_dir=out_dir,
        cameras=cameras,
        workers=workers,
        resume=resume,
        strict=strict,
        compression=compression,
        split=split,
        scenario_clusters=scenario_clusters,
        submission_frames=submission_frames,
        annotator=choice,
    )
    with _progress() as bar:
        try:
            report = convert_wod(list(sources), options, _ConvertBars(bar))
        except StrictModeError as exc:
            _fail(f"--strict: {exc}")
        except (FileNotFoundError, ValueError) as exc:
            _fail(str(exc))
    if as_json:
        click.echo(json.dumps(report.to_json(), indent=2))
    else:
        _print_convert_report(report)
    if report.sequences_written + report.sequences_skipped == 0:
        sys.exit(EXIT_FAILURE)
    if report.issues:
        sys.exit(EXIT_SKIPPED_INPUT)


class _ConvertBars:
    def __init__(self, bar: Progress) -> None:
        self.bar = bar
        self.scan: TaskID | None = None
        self.frames: TaskID | None = None
        self.bytes_done = 0
        self.started = 0.0

    def catalog_started(self, shards: int, total_bytes: int) -> None:
        self.scan = self.bar.add_task("scan shards", total=shards, rate="")

    def shard_cataloged(self, shard: Path, records: int) -> None:
        assert self.scan is not None
        self.bar.advance(self.scan)

    def conversion_started(self, frames: int, total_bytes: int, skipped_frames: int) -> None:
        import time

        self.started = time.monotonic()
        label = "convert frames" + (f" ({skipped_frames} done before)" if skipped_frames else "")
        self.frames = self.bar.add_task(label, total=frames, rate="")

    def frames_done(self, frames: int, payload_bytes: int) -> None:
        import time

        assert self.frames is not None
        self.bytes_done += payload_bytes
        elapsed = max(time.monotonic() - self.started, 1e-6)
        task = self.bar.tasks[self.frames]
        rate = (
            f"{(task.completed + frames) / elapsed:6.1f} frames/s "
            f"{self.bytes_done / elapsed / 1e6:7.1f} MB/s"
        )
        self.bar.update(self.frames, advance=frames, rate=rate)


def _print_convert_report(report: Any) -> None:
    from converters.wod.issues import count_by_kind

    err.print(
        f"{report.sequences_written} logs written, {report.sequences_skipped} already done, "
        f"{report.sequences_failed} failed; {report.frames} frames, {report.images} images, "
        f"{report.input_bytes / 1e6:.1f} MB in, {report.output_bytes / 1e6:.1f} MB out, "
        f"{report.seconds:.1f} s"
    )
    for warning in report.label_warnings[:10]:
        err.print(f"[yellow]label[/] {warning}", highlight=False)
    if report.issues:
        err.print(f"[yellow]skipped input[/]: {count_by_kind(report.issues)}")
        for issue in report.issues[:20]:
            err.print(f"  {issue}", highlight=False)
        if len(report.issues) > 20:
            err.print(f"  ... and {len(report.issues) - 20} more (see --json)")


# ------------------------------------------------------------------------------------- annotate
@main.command()
@click.argument("logs", nargs=-1, required=True, type=click.Path(exists=True, path_type=Path))
@click.option(
    "--out",
    "out_dir",
    type=click.Path(file_okay=False, path_type=Path),
    required=True,
    help="Directory for the relabelled logs (same file names).",
)
@_annotation_options(("rules", "import", "vlm"))
@click.option("--json", "as_json", is_flag=True, help="Print a JSON summary on stdout.")
def annotate(
    logs: tuple[Path, ...],
    out_dir: Path,
    annotator: str,
    labels: Path | None,
    as_json: bool,
    **vlm: Any,
) -> None:
    """Re-annotate existing logs into new files; every other message is copied bit-exact."""
    from converters.wod.frame import split_frame_name
    from silog.annotate.relabel import relabel_log
    from silog.log_reader import LogError

    choice = _annotator_choice(annotator, labels, vlm)
    paths = [p for log in logs for p in (sorted(log.glob("*.mcap")) if log.is_dir() else [log])]
    out_dir.mkdir(parents=True, exist_ok=True)
    results = []
    with _progress() as bar:
        task = bar.add_task("annotate logs", total=len(paths), rate="")
        for path in paths:
            try:
                sequence_id = split_frame_name(f"{path.stem}-0")[0]
                result = relabel_log(path, out_dir / path.name, choice.for_sequence(sequence_id))
            except (LogError, ValueError) as exc:
                _fail(str(exc))
            results.append(result)
            bar.update(task, advance=1, rate=f"{result.clips} clips")
    summary = {
        "logs": [str(r.target) for r in results],
        "clips": sum(r.clips for r in results),
        "messages_copied": sum(r.messages_copied for r in results),
        "label_counts": dict(
            sorted(sum((Counter(r.label_counts) for r in results), Counter()).items())
        ),
    }
    if as_json:
        click.echo(json.dumps(summary, indent=2))
    else:
        err.print(
            f"{len(results)} logs relabelled into {out_dir}: {summary['clips']} clips, "
            f"{summary['messages_copied']} messages copied unchanged"
        )


# ------------------------------------------------------------------------------- index, query
DEFAULT_INDEX = Path("silog-index")
_INDEX_OPTION = click.option(
    "--index",
    "index_dir",
    type=click.Path(file_okay=False, path_type=Path),
    default=DEFAULT_INDEX,
    show_default=True,
    envvar="SILOG_INDEX",
    help="Index directory (or $SILOG_INDEX).",
)
TABLE_ROWS = 100  # the table view's default; json and csv give every row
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
def index_build(sources: tuple[Path, ...], index_dir: Path, as_json: bool) -> None:
    """Index logs (files or directories, searched recursively): only new or changed logs are
    read again, and logs no longer under SOURCES leave the index."""
    from queries.build import build_index, find_logs

    try:
        total = len(find_logs(sources))
    except FileNotFoundError as exc:
        _fail(str(exc), EXIT_USAGE)
    with _progress() as bar:
        task = bar.add_task("index logs", total=total, rate="")
        read = 0

        def on_log(_path: Path, was_read: bool) -> None:
            nonlocal read
            read += int(was_read)
            bar.update(task, advance=1, rate=f"{read} read")

        report = build_index(sources, index_dir, on_log)
    if as_json:
        click.echo(json.dumps(report.to_json(), indent=2))
    else:
        err.print(
            f"{report.logs} logs: {report.indexed} indexed, {report.unchanged} unchanged, "
            f"{report.removed} removed; {report.clips} clips in {index_dir} "
            f"({report.seconds:.2f} s)"
        )
    for error in report.errors:
        err.print(f"[yellow]skipped[/] {error}", highlight=False)
    if report.errors:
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
    "--windows-out",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Write the clip windows (log, t_start, t_end) as JSONL for export/replay.",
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
    windows_out: Path | None,
) -> None:
    """Find clips: EXPRESSION is a SQL condition over the clips table, e.g.
    "intent='yielding' AND lon_action='decelerate'". Exit code 1 when nothing matches."""
    from queries.engine import IndexQuery, QueryError, QueryResult
    from queries.presets import load_presets
    from silog.windows import write_windows

    presets = load_presets()
    if list_presets:
        for item in presets.values():
            click.echo(f"{item.name:28} {item.description}")
        return
    given = [x for x in (expression, sql, preset) if x]
    if len(given) != 1:
        _fail("give exactly one of EXPRESSION, --sql or --preset", EXIT_USAGE)
    if preset and preset not in presets:
        _fail(f"no preset {preset!r}; see --list-presets", EXIT_USAGE)
    try:
        with IndexQuery(index_dir) as engine:
            shown = None  # rows matched, when the table shows only the first TABLE_ROWS
            if sql:
                result = engine.select(sql, limit=limit)
                windows = result.windows() if windows_out else None
            else:
                text = presets[preset].expression if preset else str(expression)
                orders = [o.strip() for o in order_by.split(",")] if order_by else None
                if count:
                    result, windows = engine.filter(text, count=True), None
                else:
                    table_view = output_format == "table"
                    result = engine.filter(
                        text,
                        order_by=orders,
                        limit=limit if limit is not None or not table_view else TABLE_ROWS + 1,
                        columns=list(CLIP_TABLE_COLUMNS) if table_view else None,
                    )
                    if table_view and limit is None and len(result.rows) > TABLE_ROWS:
                        shown = engine.filter(text, count=True).rows[0][0]
                        result = QueryResult(result.columns, result.rows[:TABLE_ROWS])
                    windows = (
                        engine.filter(
                            text, order_by=orders, limit=limit, columns=WINDOW_QUERY_COLUMNS
                        ).windows()
                        if windows_out
                        else None
                    )
    except QueryError as exc:
        _fail(str(exc))
    if windows is not None and windows_out is not None:
        write_windows(windows_out, windows)
        err.print(f"{len(windows)} windows written to {windows_out}")
    _print_result(result, output_format, clip_view=not sql and not count)
    if shown is not None:
        err.print(
            f"showing {TABLE_ROWS} of {shown} clips: --limit N for more, --format json or "
            "csv for all"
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
        columns = (
            [c for c in CLIP_TABLE_COLUMNS if c in result.columns] if clip_view else result.columns
        )
        table = Table(*columns, box=None, pad_edge=False)
        for record in result.records():
            table.add_row(*(_cell(record[c]) for c in columns))
        out.print(table)
        err.print(f"{len(result.rows)} rows")


def _cell(value: Any) -> str:
    return f"{value:.2f}" if isinstance(value, float) else str(value)


@main.command()
@click.option(
    "--windows",
    "windows_file",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    required=True,
    help="JSONL of clip windows (silog query --windows-out).",
)
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), required=True)
@click.option(
    "--pre-roll",
    type=click.FloatRange(min=0),
    default=0.0,
    show_default=True,
    help="Seconds of extra context before each window.",
)
@click.option("--no-merge", is_flag=True, help="One file per window even where windows overlap.")
@click.option("--json", "as_json", is_flag=True, help="Print the exported files as JSON.")
def export(
    windows_file: Path, out_dir: Path, pre_roll: float, no_merge: bool, as_json: bool
) -> None:
    """Cut clip windows out of logs into new MCAP files (with the last message before each
    window on every channel, so static transforms and camera infos are present)."""
    from silog.export import export_windows
    from silog.log_reader import LogError
    from silog.windows import WindowFileError, read_windows

    try:
        windows = read_windows(windows_file)
        exported = export_windows(windows, out_dir, pre_roll_s=pre_roll, merge=not no_merge)
    except (WindowFileError, LogError, ValueError, OSError) as exc:
        _fail(str(exc))
    if as_json:
        click.echo(
            json.dumps(
                [
                    {
                        "path": str(e.path),
                        "log": e.window.log,
                        "t_start": e.window.t_start,
                        "t_end": e.window.t_end,
                        "messages": e.messages,
                    }
                    for e in exported
                ],
                indent=2,
            )
        )
    else:
        err.print(f"{len(windows)} windows -> {len(exported)} files in {out_dir}")


# ------------------------------------------------------------------------ replay, echo, record
def _zenoh_options(command: Any) -> Any:
    options = [
        click.option(
            "--zenoh-config",
            type=click.Path(exists=True, dir_okay=False, path_type=Path),
            help="A Zenoh JSON5 config file (endpoints are checked).",
        ),
        click.option(
            "--listen",
            multiple=True,
            help="Endpoint to listen on, e.g. tcp/127.0.0.1:7447 (repeatable).",
        ),
        click.option("--connect", multiple=True, help="Endpoint to connect to (repeatable)."),
        click.option("--allow-network", is_flag=True, help="Allow endpoints off loopback."),
    ]
    for option in reversed(options):
        command = option(command)
    return command


def _zenoh_session(
    zenoh_config: Path | None,
    listen: tuple[str, ...],
    connect: tuple[str, ...],
    allow_network: bool,
) -> Any:
    from silog.replay.zenoh_config import ZenohConfigError, ZenohSettings, open_session

    settings = ZenohSettings(list(listen), list(connect), zenoh_config, allow_network)
    try:
        return open_session(settings)
    except ZenohConfigError as exc:
        _fail(str(exc), EXIT_USAGE)
    except Exception as exc:  # zenoh's own errors: a port in use, a bad config file
        _fail(f"cannot open a Zenoh session: {exc}")


def _stop_on_signals() -> Any:
    """A stop flag set by SIGINT/SIGTERM, so files are finished instead of cut off."""
    import signal
    import threading

    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    return stop


@main.command()
@click.argument(
    "logs", nargs=-1, required=True, type=click.Path(exists=True, dir_okay=False, path_type=Path)
)
@click.option("--rate", type=click.FloatRange(min=0.001, max=1000), default=1.0, show_default=True)
@click.option("--loop", is_flag=True, help="Start over at the end.")
@click.option("--start", "start_s", type=float, help="Seconds after the first message.")
@click.option("--end", "end_s", type=float, help="Seconds after the first message.")
@click.option("--topics", help="Only topics matching this regex.")
@click.option("--exclude", help="Leave out topics matching this regex.")
@click.option(
    "--windows",
    "windows_file",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    help="Play only these clip windows (silog query --windows-out).",
)
@click.option("--paused", is_flag=True, help="Start paused (resume, step or seek to go on).")
@click.option(
    "--clock",
    "clock_hz",
    type=click.FloatRange(min=0.1, max=1000),
    is_flag=False,
    flag_value=100.0,
    default=None,
    help="Publish /clock (rosgraph_msgs/Clock): log time at message times, at most HZ per "
    "second of log time (default 100).",
)
@click.option(
    "--publish",
    type=click.Choice(["none", "zenoh"]),
    default="none",
    show_default=True,
    help="Where messages go; none only schedules them.",
)
@click.option("--key-prefix", help="Zenoh key prefix (default silog/<first log's name>).")
@click.option("--best-effort", is_flag=True, help="Drop instead of blocking when congested.")
@click.option(
    "--wait-subscribers",
    type=click.FloatRange(min=0),
    default=0.0,
    help="Seconds to wait for a subscriber on every topic before playing.",
)
@_zenoh_options
@click.option("--json", "as_json", is_flag=True, help="Print the timing report as JSON.")
def replay(
    logs: tuple[Path, ...],
    rate: float,
    loop: bool,
    start_s: float | None,
    end_s: float | None,
    topics: str | None,
    exclude: str | None,
    windows_file: Path | None,
    paused: bool,
    clock_hz: float | None,
    publish: str,
    key_prefix: str | None,
    best_effort: bool,
    wait_subscribers: float,
    zenoh_config: Path | None,
    listen: tuple[str, ...],
    connect: tuple[str, ...],
    allow_network: bool,
    as_json: bool,
) -> None:
    """Replay logs in log-time order on a monotonic schedule, optionally onto Zenoh, and
    report the timing fidelity. Control it live through <prefix>/@control."""
    import re
    import time

    from silog.log_reader import LogError, read_summary
    from silog.replay.clock import ReplayClock
    from silog.replay.player import ReplayOptions
    from silog.replay.player import replay as run_replay
    from silog.replay.source import TopicFilter, time_range
    from silog.windows import WindowFileError, read_windows

    try:
        topic_filter = TopicFilter(
            re.compile(topics) if topics else None, re.compile(exclude) if exclude else None
        )
        windows = read_windows(windows_file) if windows_file else None
        first_ns, last_ns = time_range(list(logs))
    except re.error as exc:
        _fail(f"bad topic regex: {exc}", EXIT_USAGE)
    except (WindowFileError, LogError) as exc:
        _fail(str(exc))
    clock = ReplayClock(rate, paused=paused)
    options = ReplayOptions(
        rate=rate, loop=loop, start_s=start_s, end_s=end_s, topics=topic_filter, windows=windows
    )
    sink: Any = _NullSink()
    session = None
    if publish == "zenoh":
        from silog.replay.zenoh_sink import ZenohSink

        session = _zenoh_session(zenoh_config, listen, connect, allow_network)
        prefix = key_prefix or f"silog/{logs[0].stem}"
        sink = ZenohSink(
            session,
            prefix,
            clock,
            best_effort=best_effort,
            start_ns=first_ns,
            clock_period_ns=round(1e9 / clock_hz) if clock_hz else None,
        )
        for log in logs:
            summary = read_summary(log)
            for channel in summary.channels.values():
                if topic_filter(channel.topic):
                    sink.declare(
                        channel.topic,
                        summary.schemas.get(channel.schema_id),
                        channel.message_encoding,
                    )
        err.print(f"publishing on {prefix}/** (control: {prefix}/@control)")
        if wait_subscribers and not sink.wait_for_subscribers(wait_subscribers):
            err.print("[yellow]not every topic has a subscriber yet; playing anyway[/]")
    stop = _stop_on_signals()
    total = max(last_ns - first_ns, 1)
    with _progress() as bar:
        task = bar.add_task("replay", total=round(total / 1e9, 1), rate="")

        last_update = [0.0]

        def on_progress(t: int, _start: int, _end: int, lag_ms: float) -> None:
            now = time.monotonic()
            if now - last_update[0] < 0.1:  # a bar update per message would cost ~10 %
                return
            last_update[0] = now
            bar.update(
                task,
                completed=round((t - first_ns) / 1e9, 1),
                rate=f"x{clock.status().rate:g} lag {lag_ms:5.1f} ms",
            )

        try:
            with _keyboard_controls(clock):
                report = run_replay(
                    list(logs),
                    sink,
                    clock,
                    options,
                    on_progress=on_progress,
                    should_stop=stop.is_set,
                )
        finally:
            # An open session with callback queryables would keep the process from exiting.
            if session is not None:
                time.sleep(LINGER_S)  # zenoh drops what is still queued when a session closes
                sink.close()
                session.close()
    summary_json = report.to_json()
    if as_json:
        click.echo(json.dumps(summary_json, indent=2))
    else:
        err.print(
            f"{summary_json['messages']} messages in {summary_json['wall_s']} s "
            f"({summary_json['msgs_per_s']} msg/s, {summary_json['mb_per_s']} MB/s); "
            f"lag p50 {summary_json['lag_p50_ms']} ms, p99 {summary_json['lag_p99_ms']} ms, "
            f"max {summary_json['lag_max_ms']} ms; drops {summary_json['drops']}, "
            f"blocked puts {summary_json['blocked_puts']}"
        )


LINGER_S = 0.5


class _NullSink:
    def publish(self, item: Any) -> bool:
        return True


def _keyboard_controls(clock: Any) -> Any:
    """Space pauses/resumes, right arrow steps, up/down double/halve the rate (on a tty)."""
    import contextlib
    import threading

    if not sys.stdin.isatty():
        return contextlib.nullcontext()

    @contextlib.contextmanager
    def controls() -> Any:
        import select
        import termios
        import tty

        fd = sys.stdin.fileno()
        saved = termios.tcgetattr(fd)
        done = threading.Event()

        def read_keys() -> None:
            buffer = ""
            while not done.is_set():
                if not select.select([fd], [], [], 0.1)[0]:
                    continue
                buffer += os.read(fd, 8).decode(errors="ignore")
                while buffer:
                    if buffer.startswith(" "):
                        clock.toggle()
                        buffer = buffer[1:]
                    elif buffer.startswith("\x1b[C"):
                        clock.step()
                        buffer = buffer[3:]
                    elif buffer.startswith(("\x1b[A", "\x1b[B")):
                        factor = 2.0 if buffer.startswith("\x1b[A") else 0.5
                        clock.set_rate(min(max(clock.status().rate * factor, 0.01), 1000))
                        buffer = buffer[3:]
                    elif buffer.startswith("\x1b") and len(buffer) < 3:
                        break
                    else:
                        buffer = buffer[1:]

        tty.setcbreak(fd)
        thread = threading.Thread(target=read_keys, daemon=True)
        thread.start()
        try:
            yield
        finally:
            done.set()
            thread.join()
            termios.tcsetattr(fd, termios.TCSADRAIN, saved)

    return controls()


@main.command()
@click.argument("key_expr")
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), required=True)
@click.option(
    "--idle",
    "idle_s",
    type=click.FloatRange(min=0),
    help="Stop after this many seconds without a message (once the first has arrived).",
)
@click.option("--count", "max_messages", type=click.IntRange(min=1), help="Stop after N.")
@click.option("--prefix", help="The replay's key prefix (default: the first two chunks).")
@_zenoh_options
def record(
    key_expr: str,
    out: Path,
    idle_s: float | None,
    max_messages: int | None,
    prefix: str | None,
    zenoh_config: Path | None,
    listen: tuple[str, ...],
    connect: tuple[str, ...],
    allow_network: bool,
) -> None:
    """Record a live stream (e.g. 'silog/demo/**') into an MCAP file with the sender's schemas;
    Ctrl-C finishes the file."""
    from silog.replay.record import record as run_record

    session = _zenoh_session(zenoh_config, listen, connect, allow_network)
    stop = _stop_on_signals()
    try:
        count, missing = run_record(
            session,
            key_expr,
            out,
            idle_s=idle_s,
            max_messages=max_messages,
            stop=stop.is_set,
            prefix=prefix,
        )
    finally:
        session.close()
    gaps = f"; {missing} missing (gaps in sequence numbers)" if missing else ""
    err.print(f"{count} messages recorded into {out}{gaps}")


@main.command()
@click.argument("key_expr")
@click.option("--decode", is_flag=True, help="Decode with the schemas the replay serves.")
@click.option("--json", "as_json", is_flag=True, help="One JSON object per message.")
@click.option("--count", "max_messages", type=click.IntRange(min=1), help="Stop after N.")
@click.option("--prefix", help="The replay's key prefix (default: the first two chunks).")
@_zenoh_options
def echo(
    key_expr: str,
    decode: bool,
    as_json: bool,
    max_messages: int | None,
    prefix: str | None,
    zenoh_config: Path | None,
    listen: tuple[str, ...],
    connect: tuple[str, ...],
    allow_network: bool,
) -> None:
    """Print live messages of a replay (e.g. 'silog/demo/ego/state')."""
    from silog.replay.record import Receiver, describe, fetch_schemas
    from silog.schema_decoder import SchemaDecoder

    session = _zenoh_session(zenoh_config, listen, connect, allow_network)
    stop = _stop_on_signals()
    receiver = Receiver(session, key_expr, prefix=prefix)
    schemas = dict(receiver.schemas)
    decoder = SchemaDecoder()
    shown = 0
    try:
        for item in receiver.messages(idle_s=None, stop=stop.is_set):
            decoded = None
            if decode:
                schema = schemas.get(item.topic) or fetch_schemas(session, receiver.prefix).get(
                    item.topic
                )
                if schema:
                    decoded = decoder.decode(schema["schema"], schema["text"], item.data)
            view = describe(item, decoded)
            if as_json:
                click.echo(json.dumps(view, default=str))
            else:
                out.print(
                    f"{view['topic']}  t={view['t']:.3f}  seq={view['seq']}  "
                    f"{view['schema']}  {view['bytes']} B",
                    highlight=False,
                )
                if decoded is not None:
                    out.print(view["message"], highlight=False)
            shown += 1
            if max_messages is not None and shown >= max_messages:
                break
    finally:
        receiver.close()
        session.close()


@main.group()
def zenoh() -> None:
    """Zenoh helpers."""


@zenoh.command("doctor")
@_zenoh_options
@click.option("--json", "as_json", is_flag=True)
def zenoh_doctor(
    zenoh_config: Path | None,
    listen: tuple[str, ...],
    connect: tuple[str, ...],
    allow_network: bool,
    as_json: bool,
) -> None:
    """Print the effective session settings and run a pub/sub self-check on loopback."""
    import socket
    import threading
    import time

    from silog.replay.zenoh_config import ZenohSettings

    settings = ZenohSettings(list(listen), list(connect), zenoh_config, allow_network)
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    endpoint = f"tcp/127.0.0.1:{port}"
    publisher_session = _zenoh_session(None, (endpoint,), (), False)
    subscriber_session = _zenoh_session(None, (), (endpoint,), False)
    got = threading.Event()
    key = "silog/doctor/self-check"
    subscriber = subscriber_session.declare_subscriber(key, lambda _sample: got.set())
    started = time.monotonic()
    while not got.is_set() and time.monotonic() - started < 5.0:
        publisher_session.put(key, b"ping")
        got.wait(0.05)
    latency = time.monotonic() - started
    subscriber.undeclare()
    subscriber_session.close()
    publisher_session.close()
    result = {
        "effective": settings.effective(),
        "self_check": {"endpoint": endpoint, "ok": got.is_set(), "seconds": round(latency, 3)},
    }
    if as_json:
        click.echo(json.dumps(result, indent=2))
    else:
        for name, value in result["effective"].items():
            out.print(f"{name}: {value}", highlight=False)
        state = "ok" if got.is_set() else "FAILED"
        out.print(f"self-check on {endpoint}: {state} ({latency:.3f} s)", highlight=False)
    if not got.is_set():
        sys.exit(EXIT_FAILURE)


# ----------------------------------------------------------------------------------------- info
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
            _fail(str(exc))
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


def _progress() -> Progress:
    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[rate]}"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=err,
        transient=False,
    )
