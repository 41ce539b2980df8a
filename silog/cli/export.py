"""`silog export`: clip windows cut into new logs, `silog export wod-submission` and
`silog export rosbag2`.

The group keeps the original invocation, ``silog export --windows FILE --out DIR``, working as
well as its explicit form ``silog export windows``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import click

from silog.cli.common import (
    EXIT_SKIPPED_INPUT,
    EXIT_USAGE,
    err,
    error_text,
    fail,
    main,
    progress_bar,
)
from silog.cli.logs import LogProblems, log_reading_options, read_logs


def _windows_options(required: bool) -> Any:
    """The options of the window export; on the group they cannot be required, or a
    subcommand would need them too."""

    def decorate(command: Any) -> Any:
        options = [
            click.option(
                "--windows",
                "windows_file",
                type=click.Path(exists=True, dir_okay=False, path_type=Path),
                required=required,
                help="JSONL of clip windows (silog query --windows-out).",
            ),
            click.option(
                "--out",
                "out_dir",
                type=click.Path(file_okay=False, path_type=Path),
                required=required,
                help="Directory for the cut logs.",
            ),
            click.option(
                "--pre-roll",
                type=click.FloatRange(min=0),
                default=0.0,
                show_default=True,
                help="Seconds of extra context before each window.",
            ),
            click.option(
                "--no-merge", is_flag=True, help="One file per window even where windows overlap."
            ),
            click.option(
                "--json", "as_json", is_flag=True, help="Print the exported files as JSON."
            ),
        ]
        for option in reversed(options):
            command = option(command)
        return command

    return decorate


@main.group(invoke_without_command=True)
@_windows_options(required=False)
@log_reading_options
@click.pass_context
def export(
    ctx: click.Context,
    windows_file: Path | None,
    out_dir: Path | None,
    pre_roll: float,
    no_merge: bool,
    as_json: bool,
    strict: bool,
    no_crc_check: bool,
) -> None:
    """Cut clip windows out of logs into new MCAP files (with the last message before each
    window on every channel, so static transforms and camera infos are present):
    `silog export --windows FILE --out DIR`, the same as `silog export windows`. Or write a
    WOD-E2E challenge submission: `silog export wod-submission`. Or write ROS 2 bags:
    `silog export rosbag2`. Or write a complete, indexed copy of a log cut short by a crash:
    `silog export recover`."""
    given = (
        windows_file is not None
        or out_dir is not None
        or no_merge
        or as_json
        or pre_roll
        or strict
        or no_crc_check
    )
    if ctx.invoked_subcommand is not None:
        if given:
            fail(
                f"options before '{ctx.invoked_subcommand}' belong to the window export; "
                f"put them after the subcommand (see silog export {ctx.invoked_subcommand} "
                "--help)",
                EXIT_USAGE,
            )
        return
    if windows_file is None or out_dir is None:
        click.echo(ctx.get_help(), err=True)
        fail("give --windows FILE and --out DIR, or a subcommand", EXIT_USAGE)
    _export_windows(windows_file, out_dir, pre_roll, no_merge, as_json, strict, no_crc_check)


@export.command("windows")
@_windows_options(required=True)
@log_reading_options
def export_windows_command(
    windows_file: Path,
    out_dir: Path,
    pre_roll: float,
    no_merge: bool,
    as_json: bool,
    strict: bool,
    no_crc_check: bool,
) -> None:
    """Cut clip windows out of logs into new MCAP files (what bare `silog export` does), one
    per window, named after its log (with the log's folder first where logs share a name). A
    window holding no message of its log gets no file: exit 3, or 1 when nothing is exported.
    The windows of a log that is missing or damaged are skipped (exit 3; --strict: exit 1
    before any file is written)."""
    _export_windows(windows_file, out_dir, pre_roll, no_merge, as_json, strict, no_crc_check)


@export.command("recover")
@click.argument("log", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option(
    "--out",
    "target",
    type=click.Path(dir_okay=False, path_type=Path),
    required=True,
    help="The complete log to write (never the source).",
)
@click.option(
    "--compression",
    type=click.Choice(["none", "lz4", "zstd"]),
    default="none",
    show_default=True,
)
@click.option("--no-crc-check", is_flag=True, help="Do not check the source's checksums.")
@click.option("--json", "as_json", is_flag=True, help="Print the report as JSON on stdout.")
def export_recover(
    log: Path, target: Path, compression: str, no_crc_check: bool, as_json: bool
) -> None:
    """Write a complete, indexed copy of LOG (as `mcap recover` does): for a log cut short
    by a crash, every message and metadata record up to its last complete record (exit 3,
    saying what was lost); for a valid log without summary or indexes, the same log indexed
    (exit 0). A damaged log is refused (exit 1): it is never rewritten under a fresh
    checksum. The copy appears only when complete; LOG is only read."""
    from silog.log_reader import LogError
    from silog.recover import RecoverTargetError, recover_log

    try:
        recovered = recover_log(log, target, compression=compression, check_crc=not no_crc_check)
    except RecoverTargetError as exc:
        fail(str(exc), EXIT_USAGE)
    except LogError as exc:
        fail(str(exc))
    warning = recovered.summary.warning
    if warning is not None:
        err.print(f"[yellow]warning:[/] {warning}", highlight=False, soft_wrap=True)
    if as_json:
        click.echo(json.dumps(recovered.to_json(), indent=2))
    else:
        err.print(
            f"{target}: {recovered.messages} messages and {recovered.metadata} metadata "
            f"records of {log}",
            highlight=False,
        )
    if warning is not None:
        sys.exit(EXIT_SKIPPED_INPUT)


def _export_windows(
    windows_file: Path,
    out_dir: Path,
    pre_roll: float,
    no_merge: bool,
    as_json: bool,
    strict: bool = False,
    no_crc_check: bool = False,
) -> None:
    from silog.log_reader import LogError
    from silog.window_cuts import SkippedWindow, export_windows
    from silog.windows import WindowFileError, read_windows

    skipped: list[SkippedWindow] = []
    problems = LogProblems(strict=strict)
    try:
        windows = read_windows(windows_file)
    except (WindowFileError, ValueError, OSError) as exc:
        fail(error_text(exc))
    # Every log is read before the first file is written: a bad one is skipped or stops
    # the run here.
    readable = read_logs([w.log for w in windows], problems, check_crc=not no_crc_check)
    summaries = {str(path): summary for path, summary in readable.items()}
    windows = [w for w in windows if w.log in summaries]
    try:
        exported = export_windows(
            windows,
            out_dir,
            pre_roll_s=pre_roll,
            merge=not no_merge,
            on_skip=skipped.append,
            summaries=summaries,
            check_crc=not no_crc_check,
        )
    except (LogError, ValueError, OSError) as exc:
        fail(error_text(exc))
    for window in skipped:
        err.print(f"[yellow]warning:[/] skipped {window}", highlight=False)
    if skipped and not exported:
        fail(f"nothing exported: no window of {windows_file} holds a message of its log")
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
        also = f"; {len(skipped)} skipped (no message inside)" if skipped else ""
        err.print(
            f"{len(windows)} windows -> {len(exported)} files in {out_dir}{also}", highlight=False
        )
    if skipped:
        sys.exit(EXIT_SKIPPED_INPUT)
    problems.exit()


@export.command("wod-submission")
@click.argument("logs", nargs=-1, required=True, type=click.Path(exists=True, path_type=Path))
@click.option("--run", required=True, help="The plan run whose /plan/<run>/trajectory to submit.")
@click.option(
    "--out",
    "out_dir",
    type=click.Path(file_okay=False, path_type=Path),
    required=True,
    help="Directory for the shards and the .tar.gz to upload.",
)
@click.option(
    "--frames",
    "frames_file",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    help="test_sequence_frames_for_submission.json (or its _as_list.txt); default: each "
    "log's submission_frame_name metadata.",
)
@click.option("--name", default="mysubmission", show_default=True, help="Shard file name stem.")
@click.option(
    "--shards", type=click.IntRange(min=1), default=1, show_default=True, help="Shard count."
)
@click.option("--account-name", default="", help="The Waymo Open Dataset account (e-mail).")
@click.option("--method-name", default="", help="unique_method_name on the leaderboard.")
@click.option("--authors", multiple=True, help="An author (repeatable).")
@click.option("--affiliation", default="")
@click.option("--description", default="")
@click.option("--method-link", default="", help="A link to a paper or code.")
@click.option(
    "--uses-public-model-pretraining/--no-uses-public-model-pretraining",
    default=None,
    help="Required: whether the method starts from a public pretrained model.",
)
@click.option(
    "--num-model-parameters", default="", help='Required: the model size, e.g. "1.2M", "200K".'
)
@click.option(
    "--public-model-names", multiple=True, help="A public pretrained model used (repeatable)."
)
@click.option(
    "--allow-missing",
    is_flag=True,
    help="Write the submission even when some requested frames have no prediction.",
)
@log_reading_options
@click.option("--json", "as_json", is_flag=True, help="Print the report as JSON on stdout.")
def wod_submission(
    logs: tuple[Path, ...],
    run: str,
    out_dir: Path,
    frames_file: Path | None,
    name: str,
    shards: int,
    account_name: str,
    method_name: str,
    authors: tuple[str, ...],
    affiliation: str,
    description: str,
    method_link: str,
    uses_public_model_pretraining: bool | None,
    num_model_parameters: str,
    public_model_names: tuple[str, ...],
    allow_missing: bool,
    strict: bool,
    no_crc_check: bool,
    as_json: bool,
) -> None:
    """Write a WOD-E2E challenge submission from a plan run in LOGS (files or directories):
    one prediction per requested frame, the run's trajectory at that frame, in raw
    E2EDChallengeSubmission shards plus a .tar.gz to upload. Every shard is read back and
    compared with what was meant. Exit 1 when requested frames have no prediction (unless
    --allow-missing), a log is damaged or the read-back differs, 2 when required metadata is
    missing, 3 when a log was cut short (read up to its cut, with a warning; --strict: exit 1
    before anything is written)."""
    from silog.converters.wod.submission import (
        SubmissionError,
        SubmissionMetadata,
        SubmissionMetadataError,
    )
    from silog.converters.wod.submission_export import SubmissionInputError, export_wod_submission
    from silog.log_reader import LogError
    from silog.logformat.topics import InvalidRunName

    metadata = SubmissionMetadata(
        account_name=account_name,
        unique_method_name=method_name,
        authors=authors,
        affiliation=affiliation,
        description=description,
        method_link=method_link,
        uses_public_model_pretraining=uses_public_model_pretraining,
        num_model_parameters=num_model_parameters.strip(),
        public_model_names=public_model_names,
    )
    missing = metadata.missing_required()
    if missing:
        flags = {
            "uses_public_model_pretraining": "--uses-public-model-pretraining or "
            "--no-uses-public-model-pretraining",
            "num_model_parameters": "--num-model-parameters",
        }
        fail(
            "a valid submission needs " + " and ".join(flags.get(m, m) for m in missing),
            EXIT_USAGE,
        )
    for field, flag in (
        (account_name, "--account-name"),
        (method_name, "--method-name"),
    ):
        if not field:
            err.print(f"[yellow]warning:[/] no {flag}: the leaderboard entry will have none")
    problems = LogProblems(strict=strict)
    try:
        report = export_wod_submission(
            logs,
            run,
            out_dir,
            metadata,
            frames_file=frames_file,
            name=name,
            shards=shards,
            allow_missing=allow_missing,
            on_cut_short=problems.cut_short,
            check_crc=not no_crc_check,
        )
    except (SubmissionMetadataError, SubmissionInputError, InvalidRunName) as exc:
        fail(str(exc), EXIT_USAGE)
    except (SubmissionError, LogError, OSError) as exc:
        fail(error_text(exc))
    if report.missing:
        shown = ", ".join(report.missing[:10]) + (" ..." if len(report.missing) > 10 else "")
        err.print(
            f"[yellow]warning:[/] {len(report.missing)} of {report.frames_requested} requested "
            f"frames have no prediction and are left out: {shown}",
            highlight=False,
        )
    if as_json:
        click.echo(json.dumps(report.to_json(), indent=2))
    else:
        written = report.written
        err.print(
            f"{written.predictions} predictions of run {run!r} for {report.frames_requested} "
            f"requested frames ({report.frames_source}) in {len(written.shards)} shard(s) under "
            f"{out_dir}; upload {written.archive}",
            highlight=False,
        )
        if report.unrequested:
            err.print(f"{report.unrequested} trajectories at frames not requested: left out")
    if not report.verified:
        for problem in report.problems:
            err.print(f"[bold red]read-back:[/] {problem}", highlight=False)
        fail("the files read back differ from the predictions meant to be written")
    if not as_json:
        err.print("read back: every shard and the archive hold exactly these predictions")
    problems.exit()


@export.command("rosbag2")
@click.argument("logs", nargs=-1, required=True, type=click.Path(exists=True, path_type=Path))
@click.option(
    "--out",
    "out_dir",
    type=click.Path(path_type=Path),
    required=True,
    help="The bag directory for one log; for several logs (or a directory of them), the "
    "directory that gets one bag per log, named after the log. Never overwritten.",
)
@click.option(
    "--storage",
    type=click.Choice(["mcap", "sqlite3"]),
    default="mcap",
    show_default=True,
    help="rosbag2 storage plugin of the bag.",
)
@click.option("--topics", "include", help="Only topics matching this regex.")
@click.option("--exclude", help="Leave out topics matching this regex.")
@click.option(
    "--compression",
    type=click.Choice(["none", "zstd"]),
    default="none",
    show_default=True,
    help="zstd: MCAP chunk compression, or the whole SQLite file (rosbag2 file mode).",
)
@click.option(
    "--bag-version",
    type=click.Choice(["8", "9"]),
    default="8",
    show_default=True,
    help="metadata.yaml version: 8 reads in Humble and later, 9 in Jazzy and later.",
)
@click.option("--json", "as_json", is_flag=True, help="Print the written bags as JSON.")
def rosbag2(
    logs: tuple[Path, ...],
    out_dir: Path,
    storage: str,
    include: str | None,
    exclude: str | None,
    compression: str,
    bag_version: str,
    as_json: bool,
) -> None:
    """Write LOGS (files or directories of .mcap) as rosbag2 bags for `ros2 bag info` and
    `ros2 bag play`: every message's CDR bytes unchanged at its log time, one connection per
    topic carrying the log's own message definition (custom silog_msgs types included) and
    type hash; /tf_static and camera infos offered transient-local. Each bag appears only
    when complete. Exit 1 when an output exists or a log is not a complete, exportable MCAP."""
    import re

    from silog.converters.rosbag.to_rosbag2 import (
        BagExistsError,
        Rosbag2Options,
        RosbagExportError,
        plan_export,
        write_bag,
    )
    from silog.replay.source import TopicFilter

    try:
        topic_filter = TopicFilter(
            re.compile(include) if include else None, re.compile(exclude) if exclude else None
        )
    except re.error as exc:
        fail(f"bad topic regex: {exc}", EXIT_USAGE)
    options = Rosbag2Options(
        storage=storage,
        compression=compression,
        bag_version=int(bag_version),
        topic_filter=topic_filter,
    )
    written = []
    try:
        plans = plan_export(list(logs), out_dir, options)
        with progress_bar() as bar:
            task = bar.add_task(
                "export rosbag2", total=sum(p.messages for p in plans), rate=f"0/{len(plans)} bags"
            )
            for plan in plans:
                written.append(write_bag(plan, options, lambda n: bar.update(task, advance=n)))
                bar.update(task, rate=f"{len(written)}/{len(plans)} bags")
    except (RosbagExportError, OSError) as exc:
        if written:
            err.print(f"{len(written)} bag(s) were complete before the error and are kept")
        hint = "; choose another --out" if isinstance(exc, BagExistsError) else ""
        fail(f"{error_text(exc)}{hint}")
    if as_json:
        click.echo(json.dumps({"bags": [bag.to_json() for bag in written]}, indent=2))
        return
    for bag in written:
        err.print(
            f"{bag.source} -> {bag.bag}: {bag.messages} messages on {len(bag.topics)} topics "
            f"({bag.storage}, compression {bag.compression}, metadata version {bag.bag_version})",
            highlight=False,
        )
