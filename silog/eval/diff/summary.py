"""A diff summarised: means over all clips and per group, the intent agreement matrix, the
clips where the runs differ most, and what each run was planned with."""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from silog.eval.diff.errors import NoClipsError
from silog.eval.diff.metrics import GROUPINGS, METRICS, ClipDiff
from silog.eval.diff.pairing import PairedClip
from silog.logformat.taxonomy import INTENT_INDEX


@dataclass(frozen=True)
class MetricDelta:
    """Means of a metric over the clips that have it; None when none has."""

    metric: str
    a: float | None
    b: float | None
    clips: int

    @property
    def delta(self) -> float | None:
        return None if self.a is None or self.b is None else self.b - self.a

    def to_dict(self) -> dict[str, Any]:
        return {"a": self.a, "b": self.b, "delta": self.delta, "clips": self.clips}


@dataclass(frozen=True)
class GroupSummary:
    key: str
    clips: int
    mean_distance: float
    endpoint_distance: float
    intent_agreement: float
    metrics: dict[str, MetricDelta]

    def to_dict(self) -> dict[str, Any]:
        return {
            "clips": self.clips,
            "mean_distance": self.mean_distance,
            "endpoint_distance": self.endpoint_distance,
            "intent_agreement": self.intent_agreement,
            "metrics": {m: d.to_dict() for m, d in self.metrics.items()},
        }


@dataclass(frozen=True)
class IntentMatrix:
    """Clip counts of (intent of a, intent of b): rows a, columns b, over the intents that occur
    in either run (taxonomy order), so agreement is the diagonal."""

    intents: tuple[str, ...]
    counts: tuple[tuple[int, ...], ...]

    @property
    def disagreements(self) -> int:
        return sum(n for i, row in enumerate(self.counts) for j, n in enumerate(row) if i != j)

    def count(self, intent_a: str, intent_b: str) -> int:
        return self.counts[self.intents.index(intent_a)][self.intents.index(intent_b)]

    def to_dict(self) -> dict[str, Any]:
        return {
            "intents": list(self.intents),
            "counts": [list(row) for row in self.counts],
            "disagreements": self.disagreements,
        }


@dataclass(frozen=True)
class RunInfo:
    run: str
    logs: tuple[str, ...]
    checkpoint_hash: str
    distilled: bool
    guidance_scale: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "run": self.run,
            "logs": list(self.logs),
            "checkpoint_hash": self.checkpoint_hash,
            "distilled": self.distilled,
            "guidance_scale": self.guidance_scale,
        }


@dataclass(frozen=True)
class DiffSummary:
    mode: str  # "runs": two runs in the same logs; "logs": one run in each of two logs
    a: RunInfo
    b: RunInfo
    clips: int
    logs: int
    mean_distance: float  # mean over clips of the per-clip mean waypoint distance
    endpoint_distance: float
    max_distance: float
    intent_agree: int
    matrix: IntentMatrix
    metrics: dict[str, MetricDelta]
    groups: dict[str, dict[str, GroupSummary]]  # grouping -> group -> summary
    worst: tuple[ClipDiff, ...]
    per_clip: tuple[ClipDiff, ...]
    rfs_available: bool

    @property
    def intent_agreement(self) -> float:
        return self.intent_agree / self.clips

    def to_dict(self) -> dict[str, Any]:
        return {
            "mode": self.mode,
            "a": self.a.to_dict(),
            "b": self.b.to_dict(),
            "clips": self.clips,
            "logs": self.logs,
            "mean_distance": self.mean_distance,
            "endpoint_distance": self.endpoint_distance,
            "max_distance": self.max_distance,
            "intent_agreement": {
                "rate": self.intent_agreement,
                "agree": self.intent_agree,
                "clips": self.clips,
            },
            "intent_matrix": self.matrix.to_dict(),
            "metrics": {m: d.to_dict() for m, d in self.metrics.items()},
            "rfs_available": self.rfs_available,
            "groups": {
                by: {key: g.to_dict() for key, g in groups.items()}
                for by, groups in self.groups.items()
            },
            "worst": [d.to_dict() for d in self.worst],
            "per_clip": [d.to_dict() for d in self.per_clip],
        }


def summarize(
    pairs: Sequence[PairedClip],
    diffs: Sequence[ClipDiff],
    *,
    mode: str,
    worst: int = 10,
    rfs_available: bool = False,
) -> DiffSummary:
    if not diffs:
        raise NoClipsError("no clips to compare")
    distances = np.array([d.mean_distance for d in diffs])
    ranked = sorted(diffs, key=lambda d: (-d.mean_distance, d.log, d.frame_name))
    return DiffSummary(
        mode=mode,
        a=_run_info(pairs, "a"),
        b=_run_info(pairs, "b"),
        clips=len(diffs),
        logs=len({(d.log, d.log_b) for d in diffs}),
        mean_distance=float(distances.mean()),
        endpoint_distance=float(np.mean([d.endpoint_distance for d in diffs])),
        max_distance=float(distances.max()),
        intent_agree=sum(d.intents_agree for d in diffs),
        matrix=intent_matrix(diffs),
        metrics=metric_deltas(diffs),
        groups={by: group_summaries(diffs, by) for by in GROUPINGS},
        worst=tuple(ranked[:worst]),
        per_clip=tuple(diffs),
        rfs_available=rfs_available,
    )


def metric_deltas(diffs: Sequence[ClipDiff]) -> dict[str, MetricDelta]:
    found = {}
    for metric in METRICS:
        rows = [
            (d.metrics_a[metric], d.metrics_b[metric])
            for d in diffs
            if d.metrics_a[metric] is not None and d.metrics_b[metric] is not None
        ]
        if rows:
            values = np.array(rows, dtype=np.float64)
            found[metric] = MetricDelta(
                metric, float(values[:, 0].mean()), float(values[:, 1].mean()), len(rows)
            )
        else:
            found[metric] = MetricDelta(metric, None, None, 0)
    return found


def group_summaries(diffs: Sequence[ClipDiff], by: str) -> dict[str, GroupSummary]:
    """Per value of ``by`` (the label's intent, meta-actions or route), biggest group first."""
    members: dict[str, list[ClipDiff]] = {}
    for d in diffs:
        members.setdefault(d.group(by), []).append(d)
    order = sorted(members, key=lambda key: (-len(members[key]), key))
    return {
        key: GroupSummary(
            key=key,
            clips=len(members[key]),
            mean_distance=float(np.mean([d.mean_distance for d in members[key]])),
            endpoint_distance=float(np.mean([d.endpoint_distance for d in members[key]])),
            intent_agreement=sum(d.intents_agree for d in members[key]) / len(members[key]),
            metrics=metric_deltas(members[key]),
        )
        for key in order
    }


def intent_matrix(diffs: Sequence[ClipDiff]) -> IntentMatrix:
    seen = {d.intent_a for d in diffs} | {d.intent_b for d in diffs}
    # Taxonomy order first; a name outside it (a newer taxonomy) goes last rather than failing.
    intents = tuple(
        sorted(seen, key=lambda name: (INTENT_INDEX.get(name, len(INTENT_INDEX)), name))
    )
    pairs = Counter((d.intent_a, d.intent_b) for d in diffs)
    return IntentMatrix(
        intents, tuple(tuple(pairs[(row, col)] for col in intents) for row in intents)
    )


def _run_info(pairs: Sequence[PairedClip], side: str) -> RunInfo:
    run = pairs[0].run_a if side == "a" else pairs[0].run_b
    logs = dict.fromkeys(str(p.clip.log if side == "a" else p.log_b) for p in pairs)
    plan = pairs[0].a if side == "a" else pairs[0].b
    return RunInfo(run, tuple(logs), plan.checkpoint_hash, plan.distilled, plan.guidance_scale)
