"""The diff as a log for viewers: both runs' paths and the per-clip numbers, with the sources'
transforms."""

from __future__ import annotations

import heapq
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from silog import __version__
from silog.eval.diff.errors import DiffError
from silog.eval.diff.metrics import ClipDiff
from silog.eval.diff.pairing import PairedClip
from silog.log_reader import LogError, iter_raw_messages
from silog.logformat import ros_builders as ros
from silog.logformat import topics
from silog.logformat.log_writer import LogWriter
from silog.logformat.messages import message_class
from silog.logformat.trajectory import STATE_RATE_HZ

DIFF_A_PATH = "/diff/a/path"
DIFF_B_PATH = "/diff/b/path"
DIFF_CLIP = "/diff/clip"
PLAN_DIFF_TYPE = "silog_msgs/msg/PlanDiff"
PATH_TYPE = "nav_msgs/msg/Path"
STEP_NS = int(1e9 / STATE_RATE_HZ)


@dataclass(frozen=True)
class DiffLogResult:
    target: Path
    clips: int
    copied: int  # /tf and /tf_static messages copied from the sources


def write_diff_log(
    target: Path,
    pairs: Sequence[PairedClip],
    diffs: Sequence[ClipDiff],
    tf_sources: Sequence[Path],
) -> DiffLogResult:
    """A log for viewers: per clip both runs' paths on /diff/a/path and /diff/b/path (base_link,
    like /plan/<run>/path) and the numbers on /diff/clip, with /tf and /tf_static copied from
    ``tf_sources`` so a 3D panel can place base_link. Written atomically."""
    target = Path(target)
    for source in tf_sources:
        if target.resolve() == Path(source).resolve():
            raise DiffError(f"{target}: the diff log would overwrite a source log")
    if len(pairs) != len(diffs):
        raise ValueError("pairs and diffs must be parallel")
    message_type = message_class(PLAN_DIFF_TYPE)
    planned: list[tuple[int, int, str, str, object]] = []
    for order, (pair, diff) in enumerate(zip(pairs, diffs, strict=True)):
        t = pair.clip.time_ns
        for topic, trajectory in (
            (DIFF_A_PATH, pair.a.trajectory),
            (DIFF_B_PATH, pair.b.trajectory),
        ):
            path = ros.path(t, topics.BASE_FRAME, trajectory[:, 0], trajectory[:, 1], None, STEP_NS)
            planned.append((t, order, topic, PATH_TYPE, path))
        planned.append((t, order, DIFF_CLIP, PLAN_DIFF_TYPE, _plan_diff(message_type, pair, diff)))
    planned.sort(key=lambda item: (item[0], item[1]))
    copied = 0
    try:
        with LogWriter(target) as log:
            for item in heapq.merge(
                *(_tf_stream(Path(s), n) for n, s in enumerate(dict.fromkeys(tf_sources))),
                (
                    (t, 1, order, ("diff", (topic, typename, message)))
                    for t, order, topic, typename, message in planned
                ),
                key=lambda item: item[:3],
            ):
                kind, payload = item[3]
                if kind == "copy":
                    log.copy_message(*payload)
                    copied += 1
                else:
                    topic, typename, message = payload
                    log.write(topic, typename, item[0], message)
            log.add_metadata(
                "diff",
                {
                    "run_a": pairs[0].run_a if pairs else "",
                    "run_b": pairs[0].run_b if pairs else "",
                    "clips": str(len(diffs)),
                    "logs": ",".join(dict.fromkeys(d.log for d in diffs)),
                    "silog_version": __version__,
                },
            )
    except LogError as exc:
        raise DiffError(str(exc)) from exc
    return DiffLogResult(target, len(diffs), copied)


def _tf_stream(path: Path, number: int) -> Iterator[tuple[int, int, int, tuple[str, Any]]]:
    # Copies sort before the diff messages of the same time, so a viewer has the pose first.
    for schema, channel, message in iter_raw_messages(path, topics=[topics.TF, topics.TF_STATIC]):
        yield (message.log_time, 0, number, ("copy", (schema, channel, message)))


def _plan_diff(message_type: type, pair: PairedClip, diff: ClipDiff) -> object:
    def value(metrics: dict[str, float | None], metric: str) -> float:
        found = metrics[metric]
        return math.nan if found is None else float(found)

    return message_type(
        header=ros.header(pair.clip.time_ns, topics.BASE_FRAME),
        frame_name=diff.frame_name,
        run_a=pair.run_a,
        run_b=pair.run_b,
        mean_distance=diff.mean_distance,
        endpoint_distance=diff.endpoint_distance,
        ade3_a=value(diff.metrics_a, "ade3"),
        ade3_b=value(diff.metrics_b, "ade3"),
        ade5_a=value(diff.metrics_a, "ade5"),
        ade5_b=value(diff.metrics_b, "ade5"),
        fde5_a=value(diff.metrics_a, "fde5"),
        fde5_b=value(diff.metrics_b, "fde5"),
        rfs_a=value(diff.metrics_a, "rfs"),
        rfs_b=value(diff.metrics_b, "rfs"),
        intent_a=diff.intent_a,
        intent_b=diff.intent_b,
        intents_agree=diff.intents_agree,
    )
