"""Reading what evaluation needs from logs: each clip's ground truth and context, and the plans
of named runs (``/plan/<run>/...``), joined by frame name.

Everything is read with the schemas stored in the logs, so logs written by older or newer silog
versions read the same way.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from silog import topics
from silog.annotate.taxonomy import INTENT_INDEX
from silog.log_reader import LogError, iter_raw_messages, read_summary
from silog.schema_decoder import SchemaDecoder

HORIZON = 20


class EvalInputError(Exception):
    """Logs or runs that cannot be evaluated (no clips, an unknown run, malformed plans)."""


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


def runs_in_log(path: Path) -> list[str]:
    summary = read_summary(path)
    found = {topics.plan_run_of_topic(c.topic) for c in summary.channels.values()}
    return sorted(r for r in found if r)


def collect(logs: Sequence[Path], runs: Sequence[str]) -> list[EvalClip]:
    """Every clip of ``logs`` with the plans of ``runs`` (each run must be in every log)."""
    decoder = SchemaDecoder()
    clips: list[EvalClip] = []
    for path in logs:
        clips.extend(_log_clips(Path(path), list(runs), decoder))
    if not clips:
        raise EvalInputError("no /label/clip messages in these logs: nothing to evaluate")
    return clips


def _log_clips(path: Path, runs: list[str], decoder: SchemaDecoder) -> list[EvalClip]:
    from queries.extract import log_key

    try:
        summary = read_summary(path)
    except LogError as exc:
        raise EvalInputError(str(exc)) from exc
    present = {topics.plan_run_of_topic(c.topic) for c in summary.channels.values()}
    missing = [r for r in runs if r not in present]
    if missing:
        raise EvalInputError(
            f"{path}: no plan run {', '.join(map(repr, missing))} "
            f"(runs here: {', '.join(sorted(r for r in present if r)) or 'none'})"
        )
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
        for schema, channel, message in iter_raw_messages(path, topics=wanted):
            if schema is None:
                continue
            value = decoder.decode(schema.name, schema.data.decode(), message.data)
            if channel.topic == topics.LABEL_CLIP:
                labels.append((message.log_time, value))
            elif channel.topic == topics.WOD_RATED:
                rated[message.log_time] = value
            else:
                run = topics.plan_run_of_topic(channel.topic)
                kind = channel.topic.rsplit("/", 1)[-1]
                plans[run].setdefault(value.frame_name, {})[kind] = value
    except LogError as exc:
        raise EvalInputError(str(exc)) from exc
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
                init_speed=float(np.hypot(label.past.vel_x[-1], label.past.vel_y[-1]))
                if len(label.past.vel_x)
                else 0.0,
                rated=trajectories,
                rated_scores=np.array([r.score for r in raters.trajectories], np.float64)
                if raters is not None and trajectories
                else None,
                plans={run: _run_plan(path, run, label.frame_name, plans[run]) for run in runs},
            )
        )
    return clips


def _run_plan(path: Path, run: str, frame_name: str, found: dict[str, dict[str, Any]]) -> RunPlan:
    parts = found.get(frame_name)
    if not parts or "trajectory" not in parts:
        raise EvalInputError(f"{path}: run {run!r} has no plan for clip {frame_name}")
    plan = parts["trajectory"]
    trajectory = _xy(plan.trajectory)
    if trajectory.shape != (HORIZON, 2) or not np.isfinite(trajectory).all():
        raise EvalInputError(f"{path}: run {run!r}, clip {frame_name}: malformed trajectory")
    sweep = None
    if "intent_sweep" in parts:
        message = parts["intent_sweep"]
        order = [INTENT_INDEX[name] for name in message.intents]
        sweep = np.zeros((len(INTENT_INDEX), HORIZON, 2))
        for index, item in zip(order, message.trajectories, strict=True):
            sweep[index] = _xy(item)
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
