"""Planner output as log channels: the ``/plan/<run>/`` messages of one clip, and a copy of a log
with a plan run added.

The copy is a new file (temp + rename, so a failed run leaves nothing under the target name):
every message of the source keeps its bytes, log and publish time, sequence number and schema,
and the plan messages are merged in at each plan's anchor time. Runs stack: a log that already
has other runs' channels keeps them, but a run name may appear only once in a log.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from silog import __version__
from silog.log_reader import LogSummary, iter_raw_messages, read_summary
from silog.logformat import ros_builders as ros
from silog.logformat import topics
from silog.logformat.log_writer import LogWriter
from silog.logformat.messages import message_class
from silog.logformat.taxonomy import INTENT_SPAN, INTENTS
from silog.logformat.trajectory import FUTURE_STEPS, STATE_RATE_HZ, TrajectoryStates, ego_trajectory
from silog.planner.results import ClipPlan

STEP_NS = int(1e9 / STATE_RATE_HZ)
METADATA_PREFIX = "plan/"

# What is left of a CoT once its intent span and step headings are gone is its reasoning.
_COT_HEADINGS = re.compile(r"\b(?:Perceive|Predict|Judge|Plan):")


class PlanLogError(Exception):
    """A plan run that cannot be written into a log."""


class PlanTargetError(PlanLogError):
    """The target would overwrite the source log."""


class PlanRunExistsError(PlanLogError):
    """The source log already has a plan run of this name."""


class PlanOrderError(PlanLogError):
    """Plans not in strictly increasing anchor-time order."""


class PlanValueError(PlanLogError):
    """A ClipPlan or run description that does not fit the plan channels."""


@dataclass(frozen=True)
class PlanRunInfo:
    """What one plan run used: stored on every trajectory message and in the ``plan/<run>``
    metadata record."""

    run: str
    checkpoint_hash: str
    checkpoint_path: str
    config: dict[str, Any]
    guidance_scale: float
    distilled: bool
    forced_intent: str | None

    def __post_init__(self) -> None:
        topics.validate_run_name(self.run)
        if self.forced_intent is not None and self.forced_intent not in INTENTS:
            raise PlanValueError(f"forced intent {self.forced_intent!r} is not a taxonomy intent")


@dataclass(frozen=True)
class PlanLogResult:
    source: Path
    target: Path
    messages_copied: int
    plans_written: int


def metadata_name(run: str) -> str:
    return METADATA_PREFIX + topics.validate_run_name(run)


def run_metadata(info: PlanRunInfo) -> dict[str, str]:
    """The ``plan/<run>`` metadata record (without the counts only known after writing)."""
    try:
        config = json.dumps(info.config, sort_keys=True, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise PlanValueError(f"run {info.run}: config is not plain JSON ({exc})") from exc
    return {
        "run": info.run,
        "checkpoint_hash": info.checkpoint_hash,
        "checkpoint_path": info.checkpoint_path,
        "config": config,
        "guidance_scale": repr(float(info.guidance_scale)),
        "distilled": "true" if info.distilled else "false",
        "forced_intent": info.forced_intent or "",
        "silog_version": __version__,
    }


def plan_messages(plan: ClipPlan, info: PlanRunInfo) -> list[tuple[str, str, object]]:
    """(topic, typename, message) of one clip's plan: trajectory, path, reasoning and, when the
    planner swept the intents, the sweep. All stamped at the anchor time, in base_link."""
    trajectory = _points(plan.trajectory, (FUTURE_STEPS, 2), "trajectory", plan)
    _check_intents(plan)
    t = plan.log_time_ns
    decoded = INTENTS[plan.decoded_intent_index]
    extra_names = sorted(plan.extra)
    planned = message_class(topics.PLAN_TRAJECTORY_TYPE)(
        header=ros.header(t, topics.BASE_FRAME),
        run=info.run,
        frame_name=plan.frame_name,
        trajectory=_ego_trajectory(trajectory, t),
        intent=plan.intent_name,
        intent_index=plan.intent_index,
        decoded_intent=decoded,
        decoded_intent_index=plan.decoded_intent_index,
        forced_intent=plan.forced_intent,
        parse_ok=plan.parse_ok,
        guidance_scale=float(info.guidance_scale),
        distilled=info.distilled,
        checkpoint_hash=info.checkpoint_hash,
        cot_latency_ms=float(plan.cot_latency_ms),
        action_latency_ms=float(plan.action_latency_ms),
        extra_names=extra_names,
        extra_values=np.array([plan.extra[n] for n in extra_names], dtype=np.float64),
    )
    # Same frame and pose stamps as /ego/future_path, so viewers draw both the same way.
    path = ros.path(t, topics.BASE_FRAME, trajectory[:, 0], trajectory[:, 1], None, STEP_NS)
    reasoning = message_class(topics.PLAN_REASONING_TYPE)(
        header=ros.header(t, topics.BASE_FRAME),
        run=info.run,
        frame_name=plan.frame_name,
        cot_text=plan.cot_text,
        decoded_intent=decoded,
        decoded_intent_index=plan.decoded_intent_index,
        parse_ok=plan.parse_ok,
        reasonless=is_reasonless(plan.cot_text),
    )
    made: list[object] = [planned, path, reasoning]
    if plan.sweep is not None:
        sweep = _points(plan.sweep, (len(INTENTS), FUTURE_STEPS, 2), "sweep", plan)
        message = message_class(topics.PLAN_SWEEP_TYPE)(
            header=ros.header(t, topics.BASE_FRAME),
            run=info.run,
            frame_name=plan.frame_name,
            intent=plan.intent_name,
            intent_index=plan.intent_index,
            intents=list(INTENTS),
            trajectories=[_ego_trajectory(points, t) for points in sweep],
        )
        made.append(message)
    channels = plan_topics(info.run, sweep=plan.sweep is not None)
    return [(topic, typename, m) for (topic, typename), m in zip(channels, made, strict=True)]


def plan_topics(run: str, *, sweep: bool = False) -> list[tuple[str, str]]:
    """(topic, typename) of a run's plan channels, in plan_messages' order: a replay
    advertises them before the first clip is planned."""
    found = [
        (topics.plan_trajectory_topic(run), topics.PLAN_TRAJECTORY_TYPE),
        (topics.plan_path_topic(run), topics.PLAN_PATH_TYPE),
        (topics.plan_reasoning_topic(run), topics.PLAN_REASONING_TYPE),
    ]
    if sweep:
        found.append((topics.plan_sweep_topic(run), topics.PLAN_SWEEP_TYPE))
    return found


def is_reasonless(cot_text: str) -> bool:
    """True when the text has no reasoning besides its intent spans and step headings.

    A span counts whatever the case of its tags or name (see ``INTENT_SPAN``), so a text the
    bridge reads as an intent alone is reasonless however the model spelt it."""
    return not _COT_HEADINGS.sub("", INTENT_SPAN.sub("", cot_text)).strip()


def write_plan_log(
    source: Path,
    target: Path,
    plans: Iterable[ClipPlan],
    info: PlanRunInfo,
    *,
    check_crc: bool = True,
) -> PlanLogResult:
    """``source`` copied to ``target`` with the plan run ``info.run`` added.

    ``plans`` is consumed lazily, one plan ahead of the copy, so a planner can produce them
    as it goes; they must come in strictly increasing anchor time. Plan messages follow the
    source's messages of the same log time. Any error, including one raised by ``plans``,
    leaves no file under ``target``. A source cut short is copied up to its cut (the caller
    warns); ``check_crc`` off skips its checksums.
    """
    source, target = Path(source), Path(target)
    _check_not_source(source, target)
    summary = read_summary(source, check_crc=check_crc)
    _check_run_is_new(summary, info.run)
    record = run_metadata(info)  # config errors surface before anything is written
    copied = 0
    written = 0
    ordered = _in_time_order(plans)
    with LogWriter(target) as log:
        pending = next(ordered, None)
        for schema, channel, message in iter_raw_messages(summary, check_crc=check_crc):
            while pending is not None and pending.log_time_ns < message.log_time:
                _write_plan(log, pending, info)
                written += 1
                pending = next(ordered, None)
            log.copy_message(schema, channel, message)
            copied += 1
        while pending is not None:
            _write_plan(log, pending, info)
            written += 1
            pending = next(ordered, None)
        for name, data in summary.metadata.items():
            log.add_metadata(name, data)
        log.add_metadata(
            metadata_name(info.run), {**record, "plans": str(written), "planned_from": source.name}
        )
    return PlanLogResult(source, target, copied, written)


def _write_plan(log: LogWriter, plan: ClipPlan, info: PlanRunInfo) -> None:
    for topic, typename, message in plan_messages(plan, info):
        log.write(topic, typename, plan.log_time_ns, message)


def _in_time_order(plans: Iterable[ClipPlan]) -> Iterator[ClipPlan]:
    previous: ClipPlan | None = None
    for plan in plans:
        if plan.log_time_ns < 0:
            raise PlanOrderError(f"plan {plan.frame_name}: negative log time {plan.log_time_ns}")
        if previous is not None and plan.log_time_ns <= previous.log_time_ns:
            raise PlanOrderError(
                f"plan {plan.frame_name} at {plan.log_time_ns} ns does not come after "
                f"plan {previous.frame_name} at {previous.log_time_ns} ns: plans must be sorted "
                "by anchor time, one per clip"
            )
        yield plan
        previous = plan


def _check_not_source(source: Path, target: Path) -> None:
    same = target.resolve() == source.resolve()
    if not same and target.exists() and source.exists():
        same = os.path.samefile(source, target)  # a hard link is the same file too
    if same:
        raise PlanTargetError(f"{source}: the output would overwrite the original; choose another")


def _check_run_is_new(summary: LogSummary, run: str) -> None:
    prefix = topics.plan_topic_prefix(run)
    taken = sorted(c.topic for c in summary.channels.values() if c.topic.startswith(prefix))
    if taken or metadata_name(run) in summary.metadata:
        where = ", ".join(taken) if taken else f"metadata record {metadata_name(run)}"
        raise PlanRunExistsError(
            f"{summary.path}: already has plan run {run!r} ({where}); choose a new run name"
        )


def _check_intents(plan: ClipPlan) -> None:
    for field, index in (
        ("intent_index", plan.intent_index),
        ("decoded_intent_index", plan.decoded_intent_index),
    ):
        if not 0 <= index < len(INTENTS):
            raise PlanValueError(f"plan {plan.frame_name}: {field} {index} is not in 0..19")
    if plan.intent_name != INTENTS[plan.intent_index]:
        raise PlanValueError(
            f"plan {plan.frame_name}: intent_name {plan.intent_name!r} is not intent "
            f"{plan.intent_index} ({INTENTS[plan.intent_index]})"
        )


def _points(values: np.ndarray, shape: tuple[int, ...], name: str, plan: ClipPlan) -> np.ndarray:
    points = np.asarray(values, dtype=np.float32)
    if points.shape != shape:
        raise PlanValueError(
            f"plan {plan.frame_name}: {name} has shape {points.shape}, expected {shape}"
        )
    return points


def _ego_trajectory(points: np.ndarray, t: int) -> object:
    # CDR serialization needs each array contiguous; a column of (N, 2) points is not.
    xs, ys = np.ascontiguousarray(points.T)
    states = TrajectoryStates(pos_x=xs, pos_y=ys)
    return ego_trajectory(states, t, time_offset=1.0 / STATE_RATE_HZ, frame_id=topics.BASE_FRAME)
