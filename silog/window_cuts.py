"""``silog export``: clip windows cut out of logs into new MCAP files.

Each window's file holds every message in ``[t_start - pre_roll, t_end]`` plus, for every
channel, the last message before that start (as ``mcap filter --include-last`` does), so static
transforms, camera infos and the latest labels are there when a viewer opens the cut. Bytes,
times and sequence numbers are copied unchanged; sources are only read.

Cuts are named ``<log stem>_<t_start ms>-<t_end ms>.mcap``. When different logs of one export
share a stem (``logs/val/<id>.mcap`` and ``logs/val-gt/<id>.mcap``), their cuts are prefixed
with as many parent folder names as tell them apart (``val-gt_<id>_…``); no two cuts of a run
ever get one name.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

from mcap.records import Channel, Message, Schema

from silog.log_reader import LogSummary, iter_raw_messages, read_summary
from silog.logformat.log_writer import LogWriter
from silog.windows import Window, merge_overlapping


@dataclass(frozen=True)
class ExportedWindow:
    window: Window
    path: Path
    messages: int


@dataclass(frozen=True)
class SkippedWindow:
    """A window with no message of its log inside it (past the log's end, say): no file."""

    window: Window
    reason: str

    def __str__(self) -> str:
        w = self.window
        return f"{w.log} [{w.t_start:.3f}, {w.t_end:.3f}] s: {self.reason}"


class EmptyWindowError(ValueError):
    """A window with nothing of its log inside it, when no ``on_skip`` takes it."""


class _NothingInside(Exception):
    pass


def export_windows(
    windows: list[Window],
    out_dir: Path,
    *,
    pre_roll_s: float = 0.0,
    merge: bool = True,
    on_skip: Callable[[SkippedWindow], None] | None = None,
    summaries: Mapping[str, LogSummary] | None = None,
    check_crc: bool = True,
) -> list[ExportedWindow]:
    """Cut each window (overlapping ones of a log merged, unless ``merge`` is off; identical
    ones once) into its own file under ``out_dir``. Every log is checked before the first file
    is written. A window with no message of its log inside it gets no file: it goes to
    ``on_skip``, or without one raises :class:`EmptyWindowError`. ``summaries``: the logs'
    summaries where the caller has read them (by the windows' ``log``)."""
    chosen = merge_overlapping(windows) if merge else sorted(set(windows))
    known = dict(summaries or {})
    summaries = {
        log: known[log] if log in known else read_summary(Path(log), check_crc=check_crc)
        for log in dict.fromkeys(w.log for w in chosen)
    }
    targets = [out_dir / name for name in cut_file_names(chosen)]
    for window, target in zip(chosen, targets, strict=True):
        if target.resolve() == Path(window.log).resolve():
            raise ValueError(f"{window.log}: the export would overwrite its source")
    exported = []
    for window, target in zip(chosen, targets, strict=True):
        summary = summaries[window.log]
        reason = _outside_reason(window, summary)
        if reason is None:
            out_dir.mkdir(parents=True, exist_ok=True)
            cut = _cut(window, target, pre_roll_s, summary, check_crc)
            if cut is not None:
                exported.append(cut)
                continue
            reason = "no message of its log inside it"
        if on_skip is None:
            raise EmptyWindowError(str(SkippedWindow(window, reason)))
        on_skip(SkippedWindow(window, reason))
    return exported


def cut_file_names(windows: list[Window]) -> list[str]:
    """One file name per window, all different (case-insensitively, for every filesystem):
    ``<label>_<t_start ms>-<t_end ms>.mcap`` with the label of :func:`log_labels`; a name that
    is still taken (windows equal to the millisecond) gets ``_2``, ``_3``, ... ."""
    labels = log_labels([w.log for w in windows])
    names: list[str] = []
    taken: set[str] = set()
    for window in windows:
        base = (
            f"{labels[window.log]}_{round(window.t_start * 1000):08d}-"
            f"{round(window.t_end * 1000):08d}"
        )
        name, number = f"{base}.mcap", 1
        while name.casefold() in taken:
            number += 1
            name = f"{base}_{number}.mcap"
        taken.add(name.casefold())
        names.append(name)
    return names


def log_labels(logs: list[str]) -> dict[str, str]:
    """The name each log's cuts start with: its stem, or, where different logs share that
    stem, the stem after the fewest parent folder names that tell those logs apart."""
    files = {log: Path(log).resolve() for log in dict.fromkeys(logs)}
    by_stem: dict[str, set[Path]] = defaultdict(set)
    for path in files.values():
        by_stem[path.stem.casefold()].add(path)
    labels: dict[Path, str] = {}
    for group in by_stem.values():
        labels.update(_distinct_labels(sorted(group)))
    return {log: labels[path] for log, path in files.items()}


def _distinct_labels(paths: list[Path]) -> dict[Path, str]:
    if len(paths) == 1:
        return {paths[0]: paths[0].stem}
    folders = {p: p.parent.relative_to(p.anchor).parts for p in paths}
    labels = {p: p.stem for p in paths}
    for depth in range(1, max(map(len, folders.values())) + 1):
        labels = {p: "_".join((*folders[p][-depth:], p.stem)) for p in paths}
        if len({label.casefold() for label in labels.values()}) == len(paths):
            break
    return labels  # still equal (x.mcap beside x.log): cut_file_names numbers them


def _outside_reason(window: Window, summary: LogSummary) -> str | None:
    """Why the window cannot hold a message of its log, from the summary alone; None when it
    may."""
    stats = summary.statistics
    if stats.message_count == 0:
        return "its log has no messages"
    if window.start_ns > stats.message_end_time:
        return f"past the end of its log (last message at {stats.message_end_time / 1e9:.3f} s)"
    if window.end_ns < stats.message_start_time:
        return f"before its log begins (first message at {stats.message_start_time / 1e9:.3f} s)"
    return None


def _cut(
    window: Window, target: Path, pre_roll_s: float, summary: LogSummary, check_crc: bool
) -> ExportedWindow | None:
    """The cut, or None (and no file) when no message of the log lies inside the window."""
    source = Path(window.log)
    start_ns = max(0, window.start_ns - round(pre_roll_s * 1e9))
    end_ns = window.end_ns
    before: dict[int, tuple[Schema | None, Channel, Message]] = {}
    count = inside = 0
    try:
        with LogWriter(target) as log:
            copy = log.copy_message

            for schema, channel, message in iter_raw_messages(summary, check_crc=check_crc):
                if message.log_time < start_ns:
                    before[channel.id] = (schema, channel, message)
                    continue
                if message.log_time > end_ns:
                    break
                if before:
                    for latched in sorted(before.values(), key=lambda m: m[2].log_time):
                        copy(*latched)
                        count += 1
                    before.clear()
                copy(schema, channel, message)
                count += 1
                inside += message.log_time >= window.start_ns
            if not inside:
                raise _NothingInside  # the partial file is removed
            for name, data in summary.metadata.items():
                log.add_metadata(name, data)
            log.add_metadata(
                "export",
                {
                    "source": str(source),
                    "t_start": f"{window.t_start:.3f}",
                    "t_end": f"{window.t_end:.3f}",
                    "pre_roll": f"{pre_roll_s:.3f}",
                },
            )
    except _NothingInside:
        return None
    return ExportedWindow(window, target, count)
