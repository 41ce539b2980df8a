"""Shared pieces of the command line: consoles, exit codes, progress bars, option groups."""

from __future__ import annotations

import errno
import functools
import importlib
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

import click

from silog import __version__
from silog.cli.commands import COMMANDS

if TYPE_CHECKING:
    from rich.console import Console
    from rich.progress import Progress

EXIT_OK, EXIT_FAILURE, EXIT_USAGE, EXIT_SKIPPED_INPUT = 0, 1, 2, 3
EXIT_TIME_LIMIT = 5  # a query ran past --timeout (4 is the regression gate's)


class LazyConsole:
    """A rich Console on stdout or stderr, made when first printed to: importing rich costs
    about as much as a whole ``silog query`` does besides, so a command that prints without it
    (query, every --help) does not pay for it."""

    def __init__(self, *, stderr: bool) -> None:
        self._stderr = stderr

    @functools.cached_property
    def console(self) -> Console:
        from rich.console import Console

        stream = sys.stderr if self._stderr else sys.stdout
        # Off a terminal rich would wrap at 80 columns; logs and pipes get wide lines instead.
        return Console(stderr=self._stderr, width=None if stream.isatty() else 160)

    def print(self, *objects: Any, **options: Any) -> None:
        self.console.print(*objects, **options)


err = LazyConsole(stderr=True)

out = LazyConsole(stderr=False)


def fail(message: str, code: int = EXIT_FAILURE) -> NoReturn:
    # soft_wrap: off a terminal rich would break a long path over lines; an error stays one.
    err.print(f"[bold red]error:[/] {message}", highlight=False, soft_wrap=True)
    sys.exit(code)


# Errors that only writing (creating a file or directory) gives.
_WRITE_ERRNOS = frozenset(
    {errno.EEXIST, errno.ENOTDIR, errno.EISDIR, errno.EROFS, errno.ENOSPC, errno.EDQUOT}
)


def describe_os_error(exc: OSError) -> str:
    """``cannot write PATH: reason`` (or read/access) for an OSError that names its file."""
    name = _file_name(exc.filename)
    path = name if exc.filename2 is None else f"{name} -> {_file_name(exc.filename2)}"
    reason = exc.strerror or str(exc)
    if exc.errno in _WRITE_ERRNOS:
        return f"cannot write {path}: {reason}"
    if exc.errno in (errno.EACCES, errno.EPERM):
        unreadable = os.path.exists(name) and not os.access(name, os.R_OK)
        return f"cannot {'read' if unreadable else 'write'} {path}: {reason}"
    return f"cannot access {path}: {reason}"


def error_text(exc: Exception) -> str:
    """An error as one line for the user: an OSError that names its file as
    describe_os_error words it, anything else as its own message."""
    if isinstance(exc, OSError) and exc.filename is not None:
        return describe_os_error(exc)
    return str(exc)


def _file_name(name: object) -> str:
    return os.fsdecode(name) if isinstance(name, str | bytes | os.PathLike) else str(name)


class _SilogGroup(click.Group):
    """The ``silog`` group. Its commands are those of ``COMMANDS``, each module imported when
    one of its commands is looked up (to run or show its help), which registers them here.

    An OSError naming a file (an --out under a regular file, a directory without write
    permission, a full disk) ends the command with one line instead of a traceback. OSErrors
    without a file name, a broken pipe (click handles it) and everything else pass through
    unchanged."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(COMMANDS)

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        spec = COMMANDS.get(cmd_name)
        if spec is not None and cmd_name not in self.commands:
            importlib.import_module(spec.module)
        return super().get_command(ctx, cmd_name)

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        # The listed summaries, not the commands' own help: that would import every module.
        with formatter.section("Commands"):
            formatter.write_dl([(name, COMMANDS[name].summary) for name in self.list_commands(ctx)])

    def invoke(self, ctx: click.Context) -> Any:
        try:
            return super().invoke(ctx)
        except OSError as exc:
            if exc.filename is None or exc.errno == errno.EPIPE:
                raise
            fail(describe_os_error(exc))


@click.group(cls=_SilogGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="silog")
def main() -> None:
    """silog: WOD-E2E driving logs as MCAP, with SI annotations, index, planner and replay."""


def check_output_dir(path: Path) -> None:
    """Fail now rather than after the work when the directory ``path`` cannot be created: its
    nearest existing ancestor is not a directory or not writable. Creates nothing."""
    existing = path.absolute()
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if existing != path.absolute() and not existing.is_dir():
        fail(f"cannot write {path}: {existing} is not a directory")
    if existing.is_dir() and not os.access(existing, os.W_OK | os.X_OK):
        fail(f"cannot write {path}: {os.strerror(errno.EACCES)}")


def log_paths(sources: tuple[Path, ...]) -> list[Path]:
    """The logs given: files as they are, directories' ``*.mcap`` (not recursive); none is a
    usage error."""
    paths = [p for s in sources for p in (sorted(s.glob("*.mcap")) if s.is_dir() else [s])]
    if not paths:
        fail("no .mcap logs found in " + ", ".join(map(str, sources)), EXIT_USAGE)
    return paths


DEFAULT_INDEX = Path("silog-index")


def index_option(purpose: str = "Index directory") -> Any:
    """--index DIR, defaulting to ./silog-index or $SILOG_INDEX."""
    return click.option(
        "--index",
        "index_dir",
        type=click.Path(file_okay=False, path_type=Path),
        default=DEFAULT_INDEX,
        show_default=True,
        envvar="SILOG_INDEX",
        help=f"{purpose} (or $SILOG_INDEX).",
    )


def annotation_options(names: tuple[str, ...]) -> Any:
    """--annotator, --labels and the VLM client settings, shared by convert and annotate
    (VLM defaults come from the environment)."""

    def decorate(command: Any) -> Any:
        return labels_options(names)(vlm_options(command))

    return decorate


def labels_options(names: tuple[str, ...]) -> Any:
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


def vlm_options(command: Any) -> Any:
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


def annotator_choice(name: str, labels: Path | None, vlm: dict[str, Any]) -> Any:
    from silog.annotate.choice import AnnotatorChoice
    from silog.annotate.vlm_config import VlmConfig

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
        fail(
            str(exc),
            EXIT_USAGE if "needs --labels" in str(exc) or "only used" in str(exc) else EXIT_FAILURE,
        )


def print_label_warnings(warnings: list[str], shown: int = 10) -> None:
    """Label file lines naming frames the input does not have (AnnotatorChoice.unmatched_labels)."""
    for warning in warnings[:shown]:
        err.print(f"[yellow]label[/] {warning}", highlight=False)
    if len(warnings) > shown:
        err.print(f"  ... and {len(warnings) - shown} more (see --json)", highlight=False)


def zenoh_options(command: Any) -> Any:
    """The Zenoh session options, handed to ``command`` as one ``zenoh_settings``
    (silog.replay.zenoh_config.ZenohSettings)."""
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
        click.option(
            "--shared-memory",
            is_flag=True,
            help="Pass large messages to processes on this machine through Zenoh's shared "
            "memory: fewer copies, but Zenoh 1.10 can silently lose some when a process is "
            "descheduled under load, so it is off by default.",
        ),
    ]

    @functools.wraps(command)
    def with_settings(
        *args: Any,
        zenoh_config: Path | None,
        listen: tuple[str, ...],
        connect: tuple[str, ...],
        allow_network: bool,
        shared_memory: bool,
        **kwargs: Any,
    ) -> Any:
        from silog.replay.zenoh_config import ZenohSettings

        settings = ZenohSettings(
            list(listen), list(connect), zenoh_config, allow_network, shared_memory
        )
        return command(*args, zenoh_settings=settings, **kwargs)

    for option in reversed(options):
        with_settings = option(with_settings)
    return with_settings


def zenoh_session(settings: Any) -> Any:
    """The session ``settings`` (ZenohSettings) describe; exit 2 for settings that are refused,
    1 when Zenoh cannot open it."""
    from silog.replay.zenoh_config import ZenohConfigError, describe_zenoh_error, open_session

    try:
        return open_session(settings)
    except ZenohConfigError as exc:
        fail(str(exc), EXIT_USAGE)
    except Exception as exc:  # zenoh's own errors: a port in use, a bad config file
        fail(f"cannot open a Zenoh session: {describe_zenoh_error(exc)}")


def stop_on_signals(*also: Callable[[], None]) -> Any:
    """A stop flag set by SIGINT/SIGTERM, so files are finished instead of cut off. ``also``
    are called too (ReplayClock.stop, so a paused or waiting replay ends): they run in the
    signal handler, so they must not take a lock the interrupted code may hold."""
    import signal
    import threading

    stop = threading.Event()

    def handle(*_: Any) -> None:
        for callback in also:
            callback()
        stop.set()

    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, handle)
    return stop


def progress_bar() -> Progress:
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[rate]}"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=err.console,
        transient=False,
    )


def frames_matching(query: str, index_dir: Path) -> set[str]:
    """The frame names of the index's clips that ``query`` selects (--query)."""
    from silog.queries.engine import IndexQuery, QueryError

    try:
        with IndexQuery(index_dir) as engine:
            result = engine.filter(query, columns=["frame_name"])
    except QueryError as exc:
        fail(f"--query: {exc}", EXIT_USAGE)
    return {row[0] for row in result.rows}


def window_spans(windows: Path) -> list[tuple[Path, int, int]]:
    """(log, start ns, end ns) of each window in a --windows file."""
    from silog.windows import WindowFileError, read_window_spans

    try:
        return read_window_spans(windows)
    except WindowFileError as exc:
        fail(str(exc), EXIT_USAGE)
