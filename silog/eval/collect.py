"""Reading what evaluation needs from logs: each clip's ground truth and context, and the plans
of named runs (``/plan/<run>/...``), joined by frame name.

Everything is read with the schemas stored in the logs, so logs written by older or newer silog
versions read the same way.
"""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from silog.log_reader import LogError, LogSummary, iter_raw_messages, read_summary
from silog.logformat import topics
from silog.logformat.taxonomy import INTENT_INDEX
from silog.logformat.trajectory import FUTURE_STEPS
from silog.logs.decoding import decode_or_raise
from silog.schema_decoder import SchemaDecoder


class EvalInputError(Exception):
    """Logs or runs that cannot be evaluated (no clips, an unknown run, malformed plans)."""


class EvalLogError(EvalInputError):
    """A log the reading layer could not read (damaged, unreadable); a caller that skips bad
    logs (``on_damaged``) skips these, not logs that lack a run."""


@dataclass(frozen=True)
class RunPlan:
    trajectory: np.ndarray  # (20, 2) ego frame at the clip
    intent: str  # what the action head was conditioned on
    decoded_intent: str
    forced: bool
    parse_ok: bool
    sweep: np.ndarray | None  # (20, 20, 2) one trajectory per intent, taxonomy order
    cot_text: str
    checkpoint_hash: str
    distilled: bool
    guidance_scale: float


@dataclass(frozen=True)
class EvalClip:
    log: Path
    log_key: str
    sequence_id: str
    frame_name: str
    clip_index: int
    time_ns: int
    past: np.ndarray  # (16, 6): x, y, vx, vy, ax, ay
    future: np.ndarray | None  # (20, 2), None in the test split
    intent: str  # the label, "" when none
    intent_trusted: bool  # not a rules pseudo-label
    lon_action: str
    lat_action: str
    route: str
    scenario_cluster: str
    init_speed: float
    rated: tuple[np.ndarray, ...] = ()  # rater trajectories (T, 2) of a rated frame
    rated_scores: np.ndarray | None = None
    plans: dict[str, RunPlan] = field(default_factory=dict)
    # Counterfactual groups (counterfactual.py); logs written before these label fields
    # existed read as no group.
    counterfactual_group: str = ""  # "" when the clip is in none
    counterfactual_variant: str = ""
    counterfactual_decision: bool = False  # a decision clip of its group

    @property
    def trusted_intent_index(self) -> int:
        """The label's taxonomy index when it is trusted, else -1."""
        return INTENT_INDEX.get(self.intent, -1) if self.intent_trusted else -1


def collect(
    logs: Sequence[Path],
    runs: Sequence[str],
    on_log: Callable[[Path, int], None] | None = None,
    *,
    on_damaged: Callable[[str], None] | None = None,
    check_crc: bool = True,
) -> list[EvalClip]:
    """Every clip of ``logs`` with the plans of ``runs``, which every log with clips must hold.

    Logs without ``/label/clip`` messages add nothing (an error only when no log has a clip).
    Every log's runs are checked from its summary before any is read, so an unknown run fails
    at once, naming the runs present. ``on_log(path, clips)`` is called after each log. With
    ``on_damaged``, a log that cannot be read is handed to it (its located error) and left
    out; without it, EvalLogError. ``check_crc`` off skips the logs' checksums.
    """
    paths = [Path(p) for p in logs]
    runs = list(dict.fromkeys(runs))
    for run in runs:
        try:
            topics.validate_run_name(run)
        except topics.InvalidRunName as exc:
            raise EvalInputError(str(exc)) from exc
    summaries = _summaries(paths, on_damaged, check_crc)
    labelled = [(path, summary) for path, summary in summaries if _clip_count(summary)]
    if not labelled:
        raise EvalInputError("no /label/clip messages in these logs: nothing to evaluate")
    present = {path: _runs_of(summary) for path, summary in labelled}
    for run in runs:
        missing = [path for path, found in present.items() if run not in found]
        if missing:
            counts = Counter(name for found in present.values() for name in found)
            listed = ", ".join(
                f"{name} ({n} of {len(present)} logs)" for name, n in sorted(counts.items())
            )
            raise EvalInputError(
                f"no plan run {run!r} in {len(missing)} of {len(present)} logs "
                f"(first: {missing[0]}); runs present: {listed or 'none'}"
            )
    decoder = SchemaDecoder()
    clips: list[EvalClip] = []
    for path, summary in summaries:
        found = (
            _skipping(on_damaged, _log_clips, path, summary, runs, decoder, check_crc)
            if path in present
            else []
        )
        clips.extend(found)
        if on_log is not None:
            on_log(path, len(found))
    return clips


def training_clips(
    logs: Sequence[Path],
    on_log: Callable[[Path, int], None] | None = None,
    *,
    on_damaged: Callable[[str], None] | None = None,
    check_crc: bool = True,
) -> list[EvalClip]:
    """The clips of ``logs`` a learned baseline can be fitted on: those with a logged future
    and a trusted intent label (a rules pseudo-label would teach the rules back).

    Read exactly as evaluation reads clips, so training and evaluation see the same values;
    no plan run is needed. ``on_log(path, usable clips)`` is called after each log. None
    usable is an error naming the logs' clip counts.
    """
    paths = [Path(p) for p in logs]
    decoder = SchemaDecoder()
    usable: list[EvalClip] = []
    total = 0
    for path, summary in _summaries(paths, on_damaged, check_crc):
        found = (
            _skipping(on_damaged, _log_clips, path, summary, [], decoder, check_crc)
            if _clip_count(summary)
            else []
        )
        total += len(found)
        kept = [c for c in found if c.future is not None and c.trusted_intent_index >= 0]
        usable.extend(kept)
        if on_log is not None:
            on_log(path, len(kept))
    if not usable:
        raise EvalInputError(
            f"no usable clip in {len(paths)} training logs ({total} clips; a clip needs a "
            "logged future and a trusted intent label)"
        )
    return usable


def _summaries(
    paths: Sequence[Path], on_damaged: Callable[[str], None] | None, check_crc: bool
) -> list[tuple[Path, LogSummary]]:
    summaries = []
    for path in paths:
        try:
            summaries.append((path, read_summary(path, check_crc=check_crc)))
        except LogError as exc:
            if on_damaged is None:
                raise EvalLogError(str(exc)) from exc
            on_damaged(str(exc))
    if paths and not summaries:
        raise EvalLogError(f"no readable log among {', '.join(map(str, paths))}")
    return summaries


def _skipping(
    on_damaged: Callable[[str], None] | None,
    read: Callable[..., list[EvalClip]],
    *args: Any,
) -> list[EvalClip]:
    """``read(*args)``, or no clips when the log is damaged and ``on_damaged`` takes it."""
    try:
        return read(*args)
    except EvalLogError as exc:
        if on_damaged is None:
            raise
        on_damaged(str(exc))
        return []


def _clip_count(summary: LogSummary) -> int:
    counts = summary.statistics.channel_message_counts
    return sum(
        counts.get(channel_id, 0)
        for channel_id, channel in summary.channels.items()
        if channel.topic == topics.LABEL_CLIP
    )


def _runs_of(summary: LogSummary) -> list[str]:
    found = {topics.plan_run_of_topic(c.topic) for c in summary.channels.values()}
    return sorted(r for r in found if r)


def _log_clips(
    path: Path,
    summary: LogSummary,
    runs: list[str],
    decoder: SchemaDecoder,
    check_crc: bool = True,
) -> list[EvalClip]:
    from silog.queries.extract import log_key

    wanted = [topics.LABEL_CLIP, topics.WOD_RATED]
    for run in runs:
        wanted += [
            topics.plan_trajectory_topic(run),
            topics.plan_reasoning_topic(run),
            topics.plan_sweep_topic(run),
        ]
    labels: list[tuple[int, Any]] = []
    rated: dict[int, Any] = {}
    plans: dict[str, dict[str, dict[str, Any]]] = {run: {} for run in runs}
    try:
        for schema, channel, message in iter_raw_messages(
            summary, topics=wanted, check_crc=check_crc
        ):
            if schema is None:
                continue
            value = decode_or_raise(decoder, summary, channel.topic, schema, message.data)
            if channel.topic == topics.LABEL_CLIP:
                labels.append((message.log_time, value))
            elif channel.topic == topics.WOD_RATED:
                rated[message.log_time] = value
            else:
                run = topics.plan_run_of_topic(channel.topic)
                kind = channel.topic.rsplit("/", 1)[-1]
                plans[run].setdefault(value.frame_name, {})[kind] = value
    except LogError as exc:
        raise EvalLogError(str(exc)) from exc
    wod = summary.metadata.get("wod", {})
    key = log_key(path)
    clips = []
    for time_ns, label in labels:
        raters = rated.get(time_ns)
        trajectories = tuple(
            np.stack([np.asarray(r.pos_x, np.float64), np.asarray(r.pos_y, np.float64)], axis=1)
            for r in (raters.trajectories if raters is not None else [])
        )
        clips.append(
            EvalClip(
                log=path,
                log_key=key,
                sequence_id=str(label.sequence_id),
                frame_name=str(label.frame_name),
                clip_index=int(label.clip_index),
                time_ns=int(time_ns),
                past=_past(label.past),
                future=_xy(label.future) if len(label.future.pos_x) else None,
                intent=str(label.intent),
                intent_trusted=bool(label.intent)
                and not (label.intent_source == "rules" and label.needs_llm),
                lon_action=str(label.lon_action),
                lat_action=str(label.lat_action),
                route=str(label.route_command),
                scenario_cluster=str(wod.get("scenario_cluster", "")),
                init_speed=_init_speed(label.past),
                rated=trajectories,
                rated_scores=np.array([r.score for r in raters.trajectories], np.float64)
                if raters is not None and trajectories
                else None,
                plans={run: _run_plan(path, run, label.frame_name, plans[run]) for run in runs},
                counterfactual_group=str(getattr(label, "counterfactual_group", "")),
                counterfactual_variant=str(getattr(label, "counterfactual_variant", "")),
                counterfactual_decision=bool(getattr(label, "counterfactual_decision", False)),
            )
        )
    return clips


def _run_plan(path: Path, run: str, frame_name: str, found: dict[str, dict[str, Any]]) -> RunPlan:
    parts = found.get(frame_name)
    if not parts or "trajectory" not in parts:
        raise EvalInputError(f"{path}: run {run!r} has no plan for clip {frame_name}")
    plan = parts["trajectory"]
    trajectory = _xy(plan.trajectory)
    if trajectory.shape != (FUTURE_STEPS, 2) or not np.isfinite(trajectory).all():
        raise EvalInputError(f"{path}: run {run!r}, clip {frame_name}: malformed trajectory")
    sweep = None
    if "intent_sweep" in parts:
        sweep = _sweep(path, run, frame_name, parts["intent_sweep"])
    reasoning = parts.get("reasoning")
    return RunPlan(
        trajectory=trajectory,
        intent=str(plan.intent),
        decoded_intent=str(plan.decoded_intent),
        forced=bool(plan.forced_intent),
        parse_ok=bool(plan.parse_ok),
        sweep=sweep,
        cot_text=str(reasoning.cot_text) if reasoning is not None else "",
        checkpoint_hash=str(plan.checkpoint_hash),
        distilled=bool(plan.distilled),
        guidance_scale=float(plan.guidance_scale),
    )


def _sweep(path: Path, run: str, frame_name: str, message: Any) -> np.ndarray:
    """(20, 20, 2) in taxonomy order; a sweep must hold every intent once, each a finite
    trajectory (a missing intent would otherwise score as a plan standing at the origin)."""
    names = [str(name) for name in message.intents]
    where = f"{path}: run {run!r}, clip {frame_name}: intent sweep"
    if sorted(names) != sorted(INTENT_INDEX) or len(message.trajectories) != len(names):
        raise EvalInputError(f"{where} does not hold one trajectory for each of the 20 intents")
    sweep = np.zeros((len(INTENT_INDEX), FUTURE_STEPS, 2))
    for name, item in zip(names, message.trajectories, strict=True):
        points = _xy(item)
        if points.shape != (FUTURE_STEPS, 2) or not np.isfinite(points).all():
            raise EvalInputError(f"{where}: malformed trajectory for {name}")
        sweep[INTENT_INDEX[name]] = points
    return sweep


def _init_speed(past: Any) -> float:
    """The RFS initial speed: the norm of the last past velocity, in float64 (the proto values
    are float32; rfs.py computes in float64 throughout)."""
    if not len(past.vel_x) or not len(past.vel_y):
        return 0.0
    return float(np.hypot(np.float64(past.vel_x[-1]), np.float64(past.vel_y[-1])))


def _xy(trajectory: Any) -> np.ndarray:
    return np.stack(
        [np.asarray(trajectory.pos_x, np.float64), np.asarray(trajectory.pos_y, np.float64)], axis=1
    )


def _past(past: Any) -> np.ndarray:
    columns = [past.pos_x, past.pos_y, past.vel_x, past.vel_y, past.accel_x, past.accel_y]
    length = len(past.pos_x)
    return np.stack(
        [np.asarray(c, np.float64) if len(c) == length else np.zeros(length) for c in columns],
        axis=1,
    )


def describe(clips: Sequence[EvalClip]) -> dict[str, Any]:
    return json.loads(
        json.dumps(
            {
                "clips": len(clips),
                "logs": len({c.log for c in clips}),
                "rated_clips": sum(1 for c in clips if c.rated),
                "with_future": sum(1 for c in clips if c.future is not None),
            }
        )
    )
