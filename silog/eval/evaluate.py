"""Metrics of a plan run over clips: per clip, overall, per group, and the leaderboard's
aggregation, next to constant-velocity and constant-turn-rate baselines on the same clips and,
when given, a learned no-camera baseline (no_camera.py) fitted on other logs.

Per clip: ADE/FDE at 3 s and 5 s against the logged future; on rated frames the Rater Feedback
Score, the trust-region flag and the ADE against the top-rated rater trajectory; the intent the
CoT decoded against the (trusted) label; with an intent sweep, the multi-plan RFS (the best
over intents, and the decoded intent's) and whether each swept plan moves as its intent admits.
Where the clips hold counterfactual decision clips, the run and every baseline also get the
pair accuracy (counterfactual.py): the kinematic baselines have no intent and give both members
of a pair the same plan, so they never solve one.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from silog.eval.baselines import BASELINES
from silog.eval.collect import EvalClip, EvalInputError, RunPlan
from silog.eval.counterfactual import NO_INTENT, PairContext, score_pairs
from silog.eval.displacement import ade, fde
from silog.eval.diversity import pairwise_endpoint_distance
from silog.eval.faithfulness import labeler_ceiling, sweep_faithfulness
from silog.eval.no_camera import NoCameraBaseline, route_index
from silog.eval.rfs import frame_rfs, leaderboard_aggregate, top_rated_ade
from silog.logformat.taxonomy import INTENT_INDEX, INTENTS

GROUPINGS: dict[str, Callable[[EvalClip], str]] = {
    "intent": lambda c: c.intent or "(none)",
    "meta_action": lambda c: f"{c.lon_action or '-'}/{c.lat_action or '-'}",
    "lon_action": lambda c: c.lon_action or "-",
    "lat_action": lambda c: c.lat_action or "-",
    "route": lambda c: c.route,
    "cluster": lambda c: c.scenario_cluster or "(none)",
}
METRICS = ("ade3", "ade5", "fde3", "fde5", "rfs", "inside_trust_region", "top_rated_ade5")
NO_CAMERA = "no_camera"  # the learned baseline's row among the baselines


@dataclass
class ClipMetrics:
    clip: EvalClip
    values: dict[str, float | None] = field(default_factory=dict)


def trajectory_metrics(clip: EvalClip, trajectory: np.ndarray) -> dict[str, float | None]:
    values: dict[str, float | None] = dict.fromkeys(METRICS)
    if clip.future is not None:
        values["ade3"] = float(ade(trajectory, clip.future, 3.0))
        values["ade5"] = float(ade(trajectory, clip.future, 5.0))
        values["fde3"] = float(fde(trajectory, clip.future, 3.0))
        values["fde5"] = float(fde(trajectory, clip.future, 5.0))
    if clip.rated and clip.rated_scores is not None:
        score, inside = frame_rfs(trajectory, list(clip.rated), clip.rated_scores, clip.init_speed)
        values["rfs"] = float(score)
        values["inside_trust_region"] = 1.0 if inside else 0.0
        values["top_rated_ade5"] = float(
            top_rated_ade(trajectory, list(clip.rated), clip.rated_scores, 5.0)
        )
    return values


def clip_metrics(clips: Sequence[EvalClip], run: str) -> list[ClipMetrics]:
    rows = []
    for clip in clips:
        plan = clip.plans[run]
        values = trajectory_metrics(clip, plan.trajectory)
        values["intent_correct"] = (
            float(plan.decoded_intent == clip.intent) if clip.intent_trusted else None
        )
        values["parse_ok"] = float(plan.parse_ok)
        if plan.sweep is not None:
            values["mped5"] = float(pairwise_endpoint_distance(plan.sweep, 5.0))
            if clip.rated and clip.rated_scores is not None:
                scores = [
                    frame_rfs(p, list(clip.rated), clip.rated_scores, clip.init_speed)[0]
                    for p in plan.sweep
                ]
                values["rfs_best_intent"] = float(max(scores))
                values["rfs_decoded_intent"] = float(scores[INTENTS.index(plan.decoded_intent)])
        rows.append(ClipMetrics(clip, values))
    return rows


def summarize(rows: Sequence[ClipMetrics]) -> dict[str, Any]:
    """Means of every metric over the clips that have it, with the count."""
    names = sorted({k for r in rows for k in r.values})
    out: dict[str, Any] = {"clips": len(rows)}
    for name in names:
        present = [r.values[name] for r in rows if r.values.get(name) is not None]
        out[name] = float(np.mean(present)) if present else None
        out[f"{name}_n"] = len(present)
    return out


def grouped(rows: Sequence[ClipMetrics], by: str) -> dict[str, dict[str, Any]]:
    key = GROUPINGS[by]
    groups: dict[str, list[ClipMetrics]] = {}
    for row in rows:
        groups.setdefault(key(row.clip), []).append(row)
    return {name: summarize(members) for name, members in sorted(groups.items())}


def has_decision_clips(clips: Sequence[EvalClip]) -> bool:
    return any(c.counterfactual_decision for c in clips)


def pair_report(
    clips: Sequence[EvalClip], plans: Sequence[np.ndarray], decoded: Sequence[int]
) -> dict[str, Any]:
    """Pair accuracy of one planner's ``plans`` and ``decoded`` intent indices (NO_INTENT for
    a parse failure or a model without intents) over the clips' counterfactual groups,
    matched by clip index: members of one group sit at the same clip of their sequences."""
    contexts = [
        PairContext(
            group=c.counterfactual_group,
            variant=c.counterfactual_variant,
            decision=c.counterfactual_decision,
            moment=c.clip_index,
            label_intent=c.trusted_intent_index,
            future=c.future,
        )
        for c in clips
    ]
    return score_pairs(contexts, plans, decoded)


def _decoded_index(plan: RunPlan) -> int:
    return INTENT_INDEX.get(plan.decoded_intent, NO_INTENT) if plan.parse_ok else NO_INTENT


def no_camera_inputs(clips: Sequence[EvalClip]) -> tuple[np.ndarray, np.ndarray]:
    """The past (N, 16, 6) and route codes (N,) of ``clips``, as the no-camera baseline takes
    them; EvalInputError naming the clip for a past of another length or an unknown route."""
    for c in clips:
        if c.past.shape != (16, 6):
            raise EvalInputError(
                f"{c.log}: clip {c.frame_name}: past has {len(c.past)} steps; the no-camera "
                "baseline needs 16"
            )
    try:
        routes = np.array([route_index(c.route) for c in clips], dtype=np.int64)
    except ValueError as exc:
        raise EvalInputError(f"no-camera baseline: {exc}") from exc
    return np.stack([c.past for c in clips]), routes


def fit_no_camera(clips: Sequence[EvalClip]) -> NoCameraBaseline:
    """The no-camera baseline fitted on ``clips`` (collect.training_clips), the penalties
    chosen on held-out sequences."""
    past, route = no_camera_inputs(clips)
    future = np.stack([c.future for c in clips if c.future is not None])
    if len(future) != len(clips):
        raise EvalInputError("the no-camera baseline trains on clips with a logged future only")
    intent = np.array([c.trusted_intent_index for c in clips], dtype=np.int64)
    try:
        return NoCameraBaseline.fit(
            past, route, future, intent, groups=[f"{c.log_key}/{c.sequence_id}" for c in clips]
        )
    except ValueError as exc:
        raise EvalInputError(f"cannot fit the no-camera baseline: {exc}") from exc


def baseline_metrics(
    clips: Sequence[EvalClip], no_camera: NoCameraBaseline | None = None
) -> dict[str, dict[str, Any]]:
    """Each baseline's summary on ``clips``; the no-camera row (when given) also has intent
    accuracy, and every row the pair accuracy when the clips hold decision clips."""
    pasts = np.stack([c.past for c in clips])
    pairs = has_decision_clips(clips)
    out = {}
    for name, baseline in BASELINES.items():
        predictions = baseline(pasts)
        rows = [
            ClipMetrics(c, trajectory_metrics(c, p))
            for c, p in zip(clips, predictions, strict=True)
        ]
        out[name] = summarize(rows)
        if pairs:
            out[name]["pair_accuracy"] = pair_report(clips, predictions, [NO_INTENT] * len(clips))
    if no_camera is not None:
        past, route = no_camera_inputs(clips)
        predictions = no_camera.predict_trajectory(past, route)
        intents = no_camera.predict_intent(past, route)
        rows = []
        for c, p, k in zip(clips, predictions, intents, strict=True):
            values = trajectory_metrics(c, p)
            values["intent_correct"] = float(INTENTS[k] == c.intent) if c.intent_trusted else None
            rows.append(ClipMetrics(c, values))
        out[NO_CAMERA] = summarize(rows)
        if pairs:
            out[NO_CAMERA]["pair_accuracy"] = pair_report(clips, predictions, intents.tolist())
    return out


def leaderboard(rows: Sequence[ClipMetrics]) -> dict[str, Any] | None:
    """RFS averaged per scenario cluster, then over clusters; ADE vs the top-rated trajectory."""
    rated = [r for r in rows if r.values.get("rfs") is not None]
    if not rated:
        return None
    board = leaderboard_aggregate(
        [float(r.values["rfs"]) for r in rated],
        [r.clip.scenario_cluster or "Others" for r in rated],
    )
    board["tie_breaker_ade5"] = float(np.mean([r.values["top_rated_ade5"] for r in rated]))
    return board


def sweep_report(clips: Sequence[EvalClip], run: str) -> dict[str, Any] | None:
    """The run's sweep faithfulness and the labeler ceiling on the same clips; None without
    a sweep."""
    swept = sweep_faithfulness(
        (c.past, c.plans[run].sweep) for c in clips if c.plans[run].sweep is not None
    )
    if swept is None:
        return None
    truth = [
        (c.intent, c.past, c.future) for c in clips if c.intent_trusted and c.future is not None
    ]
    return {
        "faithfulness": swept.to_dict(),
        "labeler_ceiling": labeler_ceiling(truth).to_dict() if truth else None,
    }


def evaluate_run(
    clips: Sequence[EvalClip],
    run: str,
    by: Sequence[str] = (),
    no_camera: NoCameraBaseline | None = None,
) -> tuple[list[ClipMetrics], dict[str, Any]]:
    rows = clip_metrics(clips, run)
    report: dict[str, Any] = {
        "run": run,
        "checkpoint": sorted({c.plans[run].checkpoint_hash for c in clips}),
        "overall": summarize(rows),
        "baselines": baseline_metrics(clips, no_camera),
        "leaderboard": leaderboard(rows),
        "sweep": sweep_report(clips, run),
        "groups": {name: grouped(rows, name) for name in by},
    }
    if has_decision_clips(clips):
        plans = [c.plans[run] for c in clips]
        report["pair_accuracy"] = pair_report(
            clips, [p.trajectory for p in plans], [_decoded_index(p) for p in plans]
        )
    return rows, report
