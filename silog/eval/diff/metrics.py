"""One clip's comparison: the mean and 5 s endpoint distance between the two trajectories,
each run's ADE@3s, ADE@5s and FDE@5s against the logged future (where there is one), the RFS of
each on rated frames (when ``silog.eval.rfs`` is installed), and the intent each run was
conditioned on."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from silog.eval.collect import EvalClip
from silog.eval.diff.pairing import PairedClip
from silog.eval.displacement import ade, fde

METRICS: tuple[str, ...] = ("ade3", "ade5", "fde5", "rfs")
METRIC_LABELS: dict[str, str] = {"ade3": "ADE@3s", "ade5": "ADE@5s", "fde5": "FDE@5s", "rfs": "RFS"}
GROUPINGS: tuple[str, ...] = ("intent", "lon_action", "lat_action", "route")
UNLABELLED = "(none)"

FrameRfs = Callable[..., tuple[float, bool]]


@dataclass(frozen=True)
class ClipDiff:
    """One clip's comparison. A metric is None where the clip cannot have it."""

    log: str
    log_b: str
    log_key: str
    frame_name: str
    time_ns: int
    intent: str  # the label's intent ("" when unlabelled)
    lon_action: str
    lat_action: str
    route: str
    intent_a: str  # what each run's action head was conditioned on
    intent_b: str
    mean_distance: float
    endpoint_distance: float
    metrics_a: dict[str, float | None]
    metrics_b: dict[str, float | None]

    @property
    def intents_agree(self) -> bool:
        return self.intent_a == self.intent_b

    def group(self, by: str) -> str:
        if by not in GROUPINGS:
            raise ValueError(f"unknown grouping {by!r}: one of {', '.join(GROUPINGS)}")
        return str(getattr(self, by)) or UNLABELLED

    def delta(self, metric: str) -> float | None:
        a, b = self.metrics_a[metric], self.metrics_b[metric]
        return None if a is None or b is None else b - a

    def to_dict(self) -> dict[str, Any]:
        return {
            "log": self.log,
            "log_b": self.log_b,
            "log_key": self.log_key,
            "frame_name": self.frame_name,
            "time_ns": self.time_ns,
            "intent": self.intent,
            "lon_action": self.lon_action,
            "lat_action": self.lat_action,
            "route": self.route,
            "intent_a": self.intent_a,
            "intent_b": self.intent_b,
            "intents_agree": self.intents_agree,
            "mean_distance": self.mean_distance,
            "endpoint_distance": self.endpoint_distance,
            "a": dict(self.metrics_a),
            "b": dict(self.metrics_b),
            "delta": {m: self.delta(m) for m in METRICS},
        }


def load_frame_rfs() -> FrameRfs | None:
    """The RFS of ``silog.eval.rfs`` when it is installed; diff works without it."""
    try:
        from silog.eval.rfs import frame_rfs
    except ImportError:
        return None
    return frame_rfs


def clip_diff(pair: PairedClip, frame_rfs: FrameRfs | None = None) -> ClipDiff:
    clip = pair.clip
    a, b = pair.a.trajectory, pair.b.trajectory
    gaps = np.linalg.norm(b - a, axis=-1)
    return ClipDiff(
        log=str(clip.log),
        log_b=str(pair.log_b),
        log_key=clip.log_key,
        frame_name=clip.frame_name,
        time_ns=clip.time_ns,
        intent=clip.intent,
        lon_action=clip.lon_action,
        lat_action=clip.lat_action,
        route=clip.route,
        intent_a=pair.a.intent,
        intent_b=pair.b.intent,
        mean_distance=float(gaps.mean()),
        endpoint_distance=float(gaps[-1]),
        metrics_a=trajectory_metrics(clip, a, frame_rfs),
        metrics_b=trajectory_metrics(clip, b, frame_rfs),
    )


def compare(pairs: Sequence[PairedClip], frame_rfs: FrameRfs | None = None) -> list[ClipDiff]:
    return [clip_diff(pair, frame_rfs) for pair in pairs]


def trajectory_metrics(
    clip: EvalClip, trajectory: np.ndarray, frame_rfs: FrameRfs | None = None
) -> dict[str, float | None]:
    """ADE@3s, ADE@5s, FDE@5s against the logged future and RFS against the raters."""
    found: dict[str, float | None] = dict.fromkeys(METRICS)
    if clip.future is not None:
        found["ade3"] = float(ade(trajectory, clip.future, 3.0))
        found["ade5"] = float(ade(trajectory, clip.future, 5.0))
        found["fde5"] = float(fde(trajectory, clip.future, 5.0))
    if frame_rfs is not None and is_rated(clip):
        score, _inside = frame_rfs(
            trajectory, list(clip.rated), np.asarray(clip.rated_scores), clip.init_speed
        )
        # A non-finite score would poison every mean it enters; count it as not measured.
        found["rfs"] = float(score) if math.isfinite(score) else None
    return found


def is_rated(clip: EvalClip) -> bool:
    return bool(clip.rated) and clip.rated_scores is not None and len(clip.rated_scores) > 0
