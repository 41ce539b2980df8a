"""`silog convert`: datasets into silog logs."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from silog.cli.common import (
    EXIT_SKIPPED_INPUT,
    annotation_options,
    annotator_choice,
    err,
    fail,
    main,
    print_label_warnings,
    progress_bar,
)

if TYPE_CHECKING:
    from rich.progress import Progress, TaskID


@main.group()
def convert() -> None:
    """Convert datasets into silog MCAP logs."""


def _parse_cameras(_ctx: click.Context, _param: click.Parameter, values: tuple[str, ...]) -> Any:
    from silog.converters.wod.frame import CameraName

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
@annotation_options(("rules", "import", "vlm", "none"))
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
    from silog.converters.wod.convert import ConvertOptions, convert_wod
    from silog.converters.wod.issues import StrictModeError
    from silog.output_lock import OutputLockedError

    choice = annotator_choice(annotator, labels, vlm)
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
    with progress_bar() as bar:
        try:
            report = convert_wod(list(sources), options, _ConvertBars(bar))
        except StrictModeError as exc:
            fail(f"--strict: {exc}")
        except (FileNotFoundError, ValueError, OutputLockedError) as exc:
            fail(str(exc))
    if as_json:
        click.echo(json.dumps(report.to_json(), indent=2))
    else:
        _print_convert_report(report)
    if report.sequences_written + report.sequences_skipped == 0:
        fail("no log written: no sequence had a readable frame (see the skipped input above)")
    if choice.no_line_matched(report.label_warnings):
        fail(f"no line of {labels} names a frame of these shards; every clip has the rules label")
    if report.issues or (choice.name == "vlm" and report.fell_back_to_rules):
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
    from silog.converters.wod.issues import count_by_kind

    err.print(
        f"{report.sequences_written} logs written, {report.sequences_skipped} already done, "
        f"{report.sequences_failed} failed; {report.frames} frames, {report.images} images, "
        f"{report.input_bytes / 1e6:.1f} MB in, {report.output_bytes / 1e6:.1f} MB out, "
        f"{report.seconds:.1f} s"
    )
    if report.fell_back_to_rules:
        err.print(
            f"{report.fell_back_to_rules} clips labelled by the rules fallback "
            "(no label line, or the VLM gave no answer)"
        )
    print_label_warnings(report.label_warnings)
    for warning in report.warnings:
        err.print(f"[yellow]warning:[/] {warning}", highlight=False, soft_wrap=True)
    if report.issues:
        counts = ", ".join(f"{n} {kind}" for kind, n in count_by_kind(report.issues).items())
        err.print(f"[yellow]skipped input[/]: {counts}", highlight=False)
        for issue in report.issues[:20]:
            err.print(f"  {issue}", highlight=False)
        if len(report.issues) > 20:
            err.print(f"  ... and {len(report.issues) - 20} more (see --json)")


def _names_a_folder(value: str) -> bool:
    return value.endswith(("/", os.sep))


def _log_out(_ctx: object, _param: object, value: str) -> str:
    """A trailing slash means a folder: ``afile/`` must not write over the file ``afile``, and
    a missing ``newdir/`` is created as a folder, never written as a file ``newdir``."""
    path = Path(value)
    if _names_a_folder(value) and path.exists() and not path.is_dir():
        raise click.BadParameter(f"{value} names a folder, but {path} is a file")
    return value  # the text itself: Path() would drop the trailing slash that says "folder"


@convert.command("rosbag")
@click.argument("bag", type=click.Path(exists=True, path_type=Path))
@click.option(
    "--out",
    "out_text",
    callback=_log_out,
    required=True,
    help="The log file to write (an existing directory, or any path ending in '/': "
    "<sequence id>.mcap inside it).",
)
@click.option(
    "--map",
    "mapping_path",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    required=True,
    help="YAML mapping the bag's topics onto silog's (format: docs/ROSBAG.md).",
)
@click.option(
    "--annotator",
    type=click.Choice(["rules", "none"]),
    default="rules",
    show_default=True,
    help="Who labels the 2 Hz clips on /label/clip.",
)
@click.option(
    "--compression",
    type=click.Choice(["none", "lz4", "zstd"]),
    default="none",
    show_default=True,
    help="MCAP chunk compression.",
)
@click.option("--json", "as_json", is_flag=True, help="Print the report as JSON on stdout.")
def convert_rosbag_command(
    bag: Path, out_text: str, mapping_path: Path, annotator: str, compression: str, as_json: bool
) -> None:
    """Convert a ROS 1 bag (.bag file) or ROS 2 bag directory (sqlite3 or mcap storage) into
    one silog log, sampled on a frame grid clocked by one camera.

    Exit codes: 0 written, 1 bad bag or mapping (nothing written), 3 written but some input was
    left out (frames without a clock image, missing images, gaps in the ego motion)."""
    from silog.converters.rosbag.errors import BagImportError
    from silog.converters.rosbag.import_bag import ImportOptions, import_bag
    from silog.converters.rosbag.mapping import MappingError, load_mapping

    out = Path(out_text)
    try:
        mapping = load_mapping(mapping_path)
    except MappingError as exc:
        fail(str(exc))
    options = ImportOptions(
        out=out,
        out_is_dir=_names_a_folder(out_text),
        mapping=mapping,
        mapping_path=mapping_path,
        annotator=annotator,
        compression=compression,
    )
    with progress_bar() as bar:
        try:
            report = import_bag(bag, options, _ImportBars(bar))
        except BagImportError as exc:
            fail(f"{type(exc).__name__}: {exc}")
    if as_json:
        click.echo(json.dumps(report.to_json(), indent=2))
    else:
        err.print(
            f"{report.log}: {report.frames} frames ({report.frames_with_future} with a future, "
            f"{report.frames_without_past} left out without a past), {report.clips} clips, "
            f"{report.images} images ({report.images_encoded} encoded to JPEG), "
            f"{report.output_bytes / 1e6:.1f} MB, {report.seconds:.1f} s",
            highlight=False,
        )
        for issue in report.issues[:20]:
            err.print(f"  [yellow]left out[/] {issue}", highlight=False)
        if len(report.issues) > 20:
            err.print(f"  ... and {len(report.issues) - 20} more (see --json)")
    if report.issues:
        sys.exit(EXIT_SKIPPED_INPUT)


class _ImportBars:
    def __init__(self, bar: Progress) -> None:
        self.bar = bar
        self.task: TaskID | None = None

    def pass_started(self, name: str, messages: int) -> None:
        if self.task is not None:
            self.bar.update(self.task, completed=self.bar.tasks[self.task].total)
        self.task = self.bar.add_task(name, total=messages, rate="")

    def messages_done(self, count: int) -> None:
        assert self.task is not None
        self.bar.advance(self.task, count)
