"""Which module defines each ``silog`` command, and the line ``silog --help`` lists for it.

The command line imports a command's module only when that command runs or shows its help, so
``silog query`` does not pay for the planner's or the replay's command line, and ``silog
--help`` for none of them. A test checks that every command a module registers is listed here
and that each one listed is registered by its module.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class CommandSpec:
    module: str  # importing it registers the command on ``silog.cli.common.main``
    summary: str  # its line in ``silog --help``


COMMANDS: dict[str, CommandSpec] = {
    "annotate": CommandSpec(
        "silog.cli.annotate", "Re-annotate logs into new files, other messages copied bit-exact."
    ),
    "convert": CommandSpec("silog.cli.convert", "Convert datasets into silog MCAP logs."),
    "diff": CommandSpec("silog.cli.diff", "Compare two plan runs clip by clip."),
    "distill": CommandSpec(
        "silog.cli.planner", "Distil the teacher's two-pass CFG into a one-pass intent embedder."
    ),
    "echo": CommandSpec("silog.cli.replay", "Print live messages of a replay."),
    "eval": CommandSpec(
        "silog.cli.evaluate", "Score plan runs against the logged future, raters and labels."
    ),
    "export": CommandSpec(
        "silog.cli.export", "Cut clip windows into new logs; recover, submissions, rosbag2."
    ),
    "index": CommandSpec("silog.cli.index", "Build and maintain the DuckDB index over logs."),
    "info": CommandSpec(
        "silog.cli.info", "Duration, time range, topics, metadata and sequence of MCAP logs."
    ),
    "plan": CommandSpec("silog.cli.planner", "Run the planner over logs' clips into /plan/RUN/*."),
    "query": CommandSpec("silog.cli.index", "Find clips with a SQL condition over the index."),
    "record": CommandSpec("silog.cli.replay", "Record a live stream into an MCAP file."),
    "replay": CommandSpec(
        "silog.cli.replay", "Replay logs on a monotonic schedule, optionally onto Zenoh."
    ),
    "synth": CommandSpec(
        "silog.cli.synth", "Generate synthetic datasets (no licence or download needed)."
    ),
    "train": CommandSpec("silog.cli.planner", "Train the SI planner on logs."),
    "zenoh": CommandSpec("silog.cli.replay", "Zenoh helpers."),
}
