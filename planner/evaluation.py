"""Held-out quality of a checkpoint: displacement against baselines, decoded-intent accuracy,
intent-sweep faithfulness and diversity, and a distilled student against its CFG teacher.

Every figure is computed on the same clips, in streaming order per log, with the planner's own
per-clip noise, so two checkpoints (or settings) evaluated here are directly comparable.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from planner.checkpoint import Checkpoint
from planner.dataset import ClipArrays
from planner.inference import PlanSettings, StreamingPlanner
from planner.results import ClipPlan
from silog.annotate.taxonomy import INTENTS
from silog.eval.baselines import BASELINES
from silog.eval.displacement import displacement_metrics
from silog.eval.diversity import sweep_diversity
from silog.eval.faithfulness import faithfulness, labeler_ceiling


@dataclass
class RunPlans:
    """Plans of one setting for every evaluated clip, in clip order."""

    name: str
    plans: list[ClipPlan] = field(default_factory=list)

    def trajectories(self) -> np.ndarray:
        return np.stack([p.trajectory for p in self.plans])

    def sweeps(self) -> np.ndarray:
        return np.stack([p.sweep for p in self.plans if p.sweep is not None])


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


def evaluate(
    teacher: Checkpoint,
    clips: ClipArrays,
    *,
    student: Checkpoint | None = None,
    sweep: bool = True,
    guidance_scales: tuple[float, ...] = (1.0,),
) -> dict[str, Any]:
    """The figures the planner issue asks to be shown, as one JSON-able dict."""
    order = clip_order(clips)
    truth = clips.future[order]
    past = clips.past[order]
    has_future = clips.has_future[order]
    labelled = (clips.intent[order] >= 0) & ~clips.pseudo_label[order]
    report: dict[str, Any] = {
        "clips": len(order),
        "logs": len(np.unique(clips.log_index)),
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

    displacement: dict[str, dict[str, float]] = {}
    for name, baseline in BASELINES.items():
        displacement[name] = displacement_metrics(baseline(past)[has_future], truth[has_future])
    for name, run in runs.items():
        displacement[name] = displacement_metrics(run.trajectories()[has_future], truth[has_future])
    report["displacement"] = displacement

    decoded = np.array([p.decoded_intent_index for p in runs["teacher_cfg"].plans])
    labels = clips.intent[order]
    report["intent"] = {
        "accuracy": float((decoded[labelled] == labels[labelled]).mean())
        if labelled.any()
        else None,
        "labelled_clips": int(labelled.sum()),
        "parse_failure_rate": float(np.mean([not p.parse_ok for p in runs["teacher_cfg"].plans])),
        "per_intent": _per_intent_accuracy(decoded[labelled], labels[labelled]),
    }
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
    records = [
        (INTENTS[k], past[i], sweeps[i, k]) for i in range(len(sweeps)) for k in range(len(INTENTS))
    ]
    diversity = [sweep_diversity(past[i], sweeps[i]) for i in range(len(sweeps))]
    return {
        "faithfulness": faithfulness(records).to_dict(),
        "mped5_m": float(np.mean([d.mped5 for d in diversity])),
        "mped3_m": float(np.mean([d.mped3 for d in diversity])),
        "label_classes": float(np.mean([d.label_classes for d in diversity])),
    }
