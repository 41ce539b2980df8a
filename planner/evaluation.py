"""Held-out quality of a checkpoint: displacement against baselines, decoded-intent accuracy,
intent-sweep faithfulness and diversity, and a distilled student against its CFG teacher.

Every figure is computed on the same clips, in streaming order per log, with the planner's own
per-clip noise, so two checkpoints (or settings) evaluated here are directly comparable.

``silog eval`` scores the plan logs that ``silog plan`` wrote; this module runs a checkpoint in
memory over loaded clips instead, which the image ablations, guidance-scale runs and the
student-against-teacher figures of bench/planner.py need. Both take their metrics from
silog.eval.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from silog.eval.baselines import BASELINES
from silog.eval.counterfactual import NO_INTENT, PairContext, score_pairs
from silog.eval.displacement import displacement_metrics, plan_roughness
from silog.eval.diversity import sweep_diversity
from silog.eval.faithfulness import labeler_ceiling, sweep_faithfulness
from silog.eval.no_camera import NoCameraBaseline
from silog.logformat.taxonomy import INTENTS
from silog.planner.checkpoint import Checkpoint
from silog.planner.dataset import ClipArrays
from silog.planner.inference import PlanSettings, StreamingPlanner
from silog.planner.results import ClipPlan


@dataclass
class RunPlans:
    """Plans of one setting for every evaluated clip, in clip order."""

    name: str
    plans: list[ClipPlan] = field(default_factory=list)

    def trajectories(self) -> np.ndarray:
        return np.stack([p.trajectory for p in self.plans])

    def sweeps(self) -> np.ndarray:
        return np.stack([p.sweep for p in self.plans if p.sweep is not None])

    def decoded_intents(self) -> np.ndarray:
        """The intent each plan's CoT decoded, NO_INTENT where it did not parse."""
        return np.array([p.decoded_intent_index if p.parse_ok else NO_INTENT for p in self.plans])


def plan_clips(
    checkpoint: Checkpoint, settings: PlanSettings, clips: ClipArrays, name: str
) -> RunPlans:
    planner = StreamingPlanner(checkpoint, settings)
    run = RunPlans(name)
    for log in np.unique(clips.log_index):
        run.plans.extend(planner.plan_log(clips, int(log)))
    return run


def clip_order(clips: ClipArrays) -> np.ndarray:
    """The order plan_clips visits clips in: by log, then clip index."""
    return np.lexsort((clips.clip_index, clips.log_index))


IMAGE_ABLATIONS = ("zeros", "other_logs")


def ablated_images(clips: ClipArrays, how: str) -> np.ndarray:
    """The clips' images replaced: ``zeros`` (black frames), or ``other_logs`` (each log's
    clips shown the images of another log, clip by clip, cycling when it is shorter). The
    planner then sees everything but its own cameras."""
    if how == "zeros":
        return np.zeros_like(clips.images)
    if how != "other_logs":
        raise ValueError(f"unknown image ablation {how!r}; choose one of {IMAGE_ABLATIONS}")
    logs = np.unique(clips.log_index)
    if len(logs) < 2:
        raise ValueError("images of other logs need at least two logs")
    members = {int(log): np.flatnonzero(clips.log_index == log) for log in logs}
    for rows in members.values():
        rows[:] = rows[np.argsort(clips.clip_index[rows], kind="stable")]
    images = np.empty_like(clips.images)
    shift = len(logs) // 2  # far from the log itself in any order
    for position, log in enumerate(logs):
        rows = members[int(log)]
        donor = members[int(logs[(position + shift) % len(logs)])]
        images[rows] = clips.images[donor[np.arange(len(rows)) % len(donor)]]
    return images


def counterfactual_logs(clips: ClipArrays) -> np.ndarray:
    """Positions of the clips of logs that hold a decision clip of a counterfactual group."""
    logs = np.unique(clips.log_index[clips.counterfactual_decision])
    return np.flatnonzero(np.isin(clips.log_index, logs))


def pair_score(
    clips: ClipArrays, order: np.ndarray, trajectories: np.ndarray, decoded: np.ndarray
) -> dict[str, Any]:
    """Counterfactual pair accuracy of plans/intents given in ``order`` (see
    silog.eval.counterfactual); the labelled intent of a pseudo-labelled clip never counts."""
    trusted = ~clips.pseudo_label[order] & (clips.intent[order] >= 0)
    contexts = [
        PairContext(
            group=clips.counterfactual_group[i],
            variant=clips.counterfactual_variant[i],
            decision=bool(clips.counterfactual_decision[i]),
            moment=int(clips.clip_index[i]),
            label_intent=int(clips.intent[i]) if trusted[row] else -1,
            future=clips.future[i] if clips.has_future[i] else None,
        )
        for row, i in enumerate(order)
    ]
    return score_pairs(contexts, trajectories, decoded)


def _accuracy(decoded: np.ndarray, labels: np.ndarray, labelled: np.ndarray) -> float | None:
    """Share of the labelled clips whose decoded intent is their label; None with none."""
    return float((decoded[labelled] == labels[labelled]).mean()) if labelled.any() else None


def evaluate(
    teacher: Checkpoint,
    clips: ClipArrays,
    *,
    student: Checkpoint | None = None,
    sweep: bool = True,
    guidance_scales: tuple[float, ...] = (1.0,),
    no_camera: NoCameraBaseline | None = None,
    image_ablations: tuple[str, ...] = (),
) -> dict[str, Any]:
    """The figures the planner issue asks to be shown, as one JSON-able dict.

    ``no_camera``: a fitted learned baseline (ego history + route, no images) shown beside the
    kinematic ones. ``image_ablations``: the teacher re-run with its images replaced (see
    ``ablated_images``), on the logs that hold counterfactual decision clips (all logs when
    none do), beside the unablated teacher on the same clips.
    """
    order = clip_order(clips)
    truth = clips.future[order]
    past = clips.past[order]
    routes = clips.route[order]
    has_future = clips.has_future[order]
    labelled = (clips.intent[order] >= 0) & ~clips.pseudo_label[order]
    report: dict[str, Any] = {
        "clips": len(order),
        "logs": len(np.unique(clips.log_index)),
        "decision_clips": int(clips.counterfactual_decision.sum()),
    }

    base = PlanSettings.from_checkpoint(teacher, sweep=sweep)
    runs = {"teacher_cfg": plan_clips(teacher, base, clips, "teacher_cfg")}
    for scale in guidance_scales:
        runs[f"teacher_w{scale:g}"] = plan_clips(
            teacher, replace(base, guidance_scale=scale), clips, f"teacher_w{scale:g}"
        )
    if student is not None:
        runs["student"] = plan_clips(
            student,
            PlanSettings.from_checkpoint(student, sweep=sweep, distilled=True),
            clips,
            "student",
        )

    predictions: dict[str, tuple[np.ndarray, np.ndarray]] = {}  # name -> (plans, intents)
    no_intent = np.full(len(order), -1)
    for name, baseline in BASELINES.items():
        predictions[name] = (baseline(past), no_intent)
    if no_camera is not None:
        predictions["no_camera"] = (
            no_camera.predict_trajectory(past, routes),
            no_camera.predict_intent(past, routes),
        )
    for name, run in runs.items():
        predictions[name] = (run.trajectories(), run.decoded_intents())
    report["displacement"] = {
        name: displacement_metrics(plans[has_future], truth[has_future])
        for name, (plans, _) in predictions.items()
    }
    labels = clips.intent[order]
    with_intents = [*runs, "no_camera"]  # the kinematic baselines name no intent
    report["intent_accuracy"] = {
        name: _accuracy(intents, labels, labelled)
        for name, (_, intents) in predictions.items()
        if name in with_intents
    }
    report["pairs"] = {
        name: pair_score(clips, order, plans, intents)
        for name, (plans, intents) in predictions.items()
    }

    decoded = np.array([p.decoded_intent_index for p in runs["teacher_cfg"].plans])
    report["intent"] = {
        "accuracy": _accuracy(decoded, labels, labelled),
        "labelled_clips": int(labelled.sum()),
        "parse_failure_rate": float(np.mean([not p.parse_ok for p in runs["teacher_cfg"].plans])),
        # Where the decoding constraint had to force the span's form: not learned there.
        "constrained_rate": float(np.mean([p.constrained for p in runs["teacher_cfg"].plans])),
        "per_intent": _per_intent_accuracy(decoded[labelled], labels[labelled]),
    }
    report["roughness"] = {
        name: plan_roughness(run.trajectories()[has_future]) for name, run in runs.items()
    }
    report["roughness"]["logged_future"] = plan_roughness(truth[has_future])
    if image_ablations:
        report["image_ablations"] = _image_ablations(
            teacher, base, clips, image_ablations, predictions
        )
    if sweep:
        report["sweep"] = {name: _sweep_report(run, past) for name, run in runs.items()}
        gt_records = [
            (INTENTS[int(labels[i])], past[i], truth[i])
            for i in np.flatnonzero(labelled & has_future)
        ]
        report["sweep"]["labeler_ceiling"] = (
            labeler_ceiling(gt_records).to_dict() if gt_records else None
        )
    if student is not None:
        gap = np.linalg.norm(
            runs["student"].trajectories() - runs["teacher_cfg"].trajectories(), axis=-1
        )
        report["student_vs_teacher"] = {
            "mean_waypoint_distance_m": float(gap.mean()),
            "endpoint_distance_m": float(gap[:, -1].mean()),
        }
        if sweep:
            sweep_gap = np.linalg.norm(
                runs["student"].sweeps() - runs["teacher_cfg"].sweeps(), axis=-1
            )
            report["student_vs_teacher"]["sweep_mean_waypoint_distance_m"] = float(sweep_gap.mean())
    report["latency_ms"] = {
        name: {
            "cot": float(np.mean([p.cot_latency_ms for p in run.plans])),
            "action": float(np.mean([p.action_latency_ms for p in run.plans])),
        }
        for name, run in runs.items()
    }
    return report


def _image_ablations(
    teacher: Checkpoint,
    settings: PlanSettings,
    clips: ClipArrays,
    ablations: tuple[str, ...],
    predictions: dict[str, tuple[np.ndarray, np.ndarray]],
) -> dict[str, Any]:
    """Teacher runs with replaced images on the counterfactual logs, and every other row's
    figures on the same clips."""
    chosen = counterfactual_logs(clips)
    subset = clips.subset(chosen) if len(chosen) else clips
    order = clip_order(subset)
    # A subset keeps its clips' relative order, so its evaluation order is the full one
    # restricted to the chosen positions.
    rows = (
        np.flatnonzero(np.isin(clip_order(clips), chosen)) if len(chosen) else np.arange(len(clips))
    )
    truth, has_future = subset.future[order], subset.has_future[order]
    labelled = (subset.intent[order] >= 0) & ~subset.pseudo_label[order]
    labels = subset.intent[order]
    figures: dict[str, Any] = {"clips": len(order), "logs": len(np.unique(subset.log_index))}
    rows_of: dict[str, tuple[np.ndarray, np.ndarray]] = {
        name: (plans[rows], intents[rows]) for name, (plans, intents) in predictions.items()
    }
    no_sweep = replace(settings, sweep=False)
    for how in ablations:
        ablated = dataclasses.replace(subset, images=ablated_images(subset, how))
        run = plan_clips(teacher, no_sweep, ablated, f"images_{how}")
        rows_of[f"teacher_cfg_images_{how}"] = (run.trajectories(), run.decoded_intents())
    for name, (plans, intents) in rows_of.items():
        figures[name] = {
            "displacement": displacement_metrics(plans[has_future], truth[has_future]),
            "intent_accuracy": None
            if name.startswith("constant_")
            else _accuracy(intents, labels, labelled),
            "pairs": pair_score(subset, order, plans, intents),
        }
    return figures


def _per_intent_accuracy(decoded: np.ndarray, labels: np.ndarray) -> dict[str, dict[str, float]]:
    result = {}
    for k in np.unique(labels):
        rows = labels == k
        result[INTENTS[int(k)]] = {
            "clips": int(rows.sum()),
            "accuracy": float((decoded[rows] == k).mean()),
        }
    return result


def _sweep_report(run: RunPlans, past: np.ndarray) -> dict[str, Any]:
    sweeps = run.sweeps()
    swept = sweep_faithfulness(zip(past, sweeps, strict=False))
    if swept is None:
        raise ValueError(f"run {run.name!r} has no intent sweep")
    diversity = [sweep_diversity(past[i], sweeps[i]) for i in range(len(sweeps))]
    return {
        "faithfulness": swept.to_dict(),
        "mped5_m": float(np.mean([d.mped5 for d in diversity])),
        "mped3_m": float(np.mean([d.mped3 for d in diversity])),
        "label_classes": float(np.mean([d.label_classes for d in diversity])),
    }


def fit_no_camera(clips: ClipArrays) -> NoCameraBaseline:
    """The learned no-camera baseline fitted on ``clips`` (the planner's own training clips):
    ego history and route to trajectory and intent; pseudo-labels train the trajectory only."""
    intent = np.where(clips.pseudo_label, -1, clips.intent)
    groups = [str(clips.log_paths[i]) for i in clips.log_index]
    return NoCameraBaseline.fit(
        clips.past, clips.route, clips.future, intent, sample_mask=clips.has_future, groups=groups
    )
