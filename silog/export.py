"""``silog export``: clip windows cut out of logs into new MCAP files.

Each window's file holds every message in ``[t_start - pre_roll, t_end]`` plus, for every
channel, the last message before that start (as ``mcap filter --include-last`` does), so static
transforms, camera infos and the latest labels are there when a viewer opens the cut. Bytes,
times and sequence numbers are copied unchanged; sources are only read.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from mcap.records import Channel, Message, Schema

from silog.log_reader import iter_raw_messages, read_summary
from silog.log_writer import LogWriter
from silog.windows import Window, merge_overlapping


@dataclass(frozen=True)
class ExportedWindow:
    window: Window
    path: Path
    messages: int


def export_windows(
    windows: list[Window], out_dir: Path, *, pre_roll_s: float = 0.0, merge: bool = True
) -> list[ExportedWindow]:
    out_dir.mkdir(parents=True, exist_ok=True)
    chosen = merge_overlapping(windows) if merge else sorted(windows)
    return [export_window(w, out_dir, pre_roll_s) for w in chosen]


def window_file_name(window: Window) -> str:
    stem = Path(window.log).stem
    return f"{stem}_{round(window.t_start * 1000):08d}-{round(window.t_end * 1000):08d}.mcap"


def export_window(window: Window, out_dir: Path, pre_roll_s: float) -> ExportedWindow:
    source = Path(window.log)
    summary = read_summary(source)
    start_ns = max(0, window.start_ns - round(pre_roll_s * 1e9))
    end_ns = window.end_ns
    target = out_dir / window_file_name(window)
    if target.resolve() == source.resolve():
        raise ValueError(f"{source}: the export would overwrite its source")
    before: dict[int, tuple[Schema | None, Channel, Message]] = {}
    count = 0
    with LogWriter(target) as log:
        copy = log.copy_message

        for schema, channel, message in iter_raw_messages(source):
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
        for latched in sorted(before.values(), key=lambda m: m[2].log_time):
            copy(*latched)  # a window past the last message: the final state is still exported
            count += 1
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
    return ExportedWindow(window, target, count)
