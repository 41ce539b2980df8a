"""WOD-E2E Rater Feedback Score (RFS), trust-region rates and the leaderboard tie-breaker ADE.

Written from the published description of the algorithm of WOD-E2E's official
``rater_feedback_utils.get_rater_feedback_score``, not from its code. Everything runs in
float64: the official code computes in its inputs' dtype, and float32 proto values would put
~1e-7 noise into a score whose trust-region test is an inclusive ``<= 1``.

Shapes: B frames, I candidates per frame, P raters per frame (3 after normalisation), T
waypoints (20 at 4 Hz over 5 s, origin excluded), H horizons (3 s and 5 s).

The score does not filter invalid labels (score -1 placeholders); select rated frames first
with :func:`is_rated_frame`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

# Speed scaling of the trust region: half size at walking pace, full size from 11 m/s.
MIN_SPEED_SCALE = 0.5
LOW_SPEED_MPS = 1.4
HIGH_SPEED_MPS = 11.0
INVALID_LABEL = -1.0


class RfsInputError(ValueError):
    """Predictions, weights or speeds that do not fit the RFS contract."""


class RaterSetError(RfsInputError):
    """Rater trajectories and labels that cannot be normalised into a (P, T, 2) set."""


@dataclass(frozen=True)
class RfsConfig:
    """The official defaults; ``lat_lng_multipliers`` is (lateral, longitudinal)."""

    horizons_s: tuple[int, ...] = (3, 5)
    base_thresholds: tuple[float, ...] = (1.0, 1.8)
    lat_lng_multipliers: tuple[float, float] = (1.0, 4.0)
    decay: float = 0.1
    floor: float = 4.0
    frequency_hz: int = 4
    length_s: int = 5
    raters: int = 3

    def __post_init__(self) -> None:
        if len(self.horizons_s) == 0 or len(self.horizons_s) != len(self.base_thresholds):
            raise ValueError("horizons_s and base_thresholds must be non-empty and of equal length")
        if self.frequency_hz <= 0 or self.length_s <= 0 or self.raters <= 0:
            raise ValueError("frequency_hz, length_s and raters must be positive")
        for horizon in self.horizons_s:
            step = horizon * self.frequency_hz
            if step != round(step) or not 1 <= step <= self.num_points:
                raise ValueError(
                    f"horizon {horizon} s does not land on a waypoint of the "
                    f"{self.frequency_hz} Hz x {self.length_s} s grid"
                )

    @property
    def num_points(self) -> int:
        return int(self.length_s * self.frequency_hz)

    @property
    def step_indices(self) -> tuple[int, ...]:
        """0-based waypoint index of each horizon: waypoint k sits at t = (k + 1) / f."""
        return tuple(round(h * self.frequency_hz) - 1 for h in self.horizons_s)


DEFAULT_CONFIG = RfsConfig()


def is_rated_frame(labels: Sequence[float] | np.ndarray) -> bool:
    """WOD-E2E's rule for a rated frame: at least one preference trajectory, and the first is
    not a -1 placeholder."""
    values = np.asarray(labels, dtype=np.float64).reshape(-1)
    return values.size > 0 and bool(values[0] != INVALID_LABEL)


def speed_scale(init_speed: float | np.ndarray) -> np.ndarray:
    """Trust-region scale in [0.5, 1]: linear in speed between 1.4 and 11 m/s."""
    v = np.asarray(init_speed, dtype=np.float64)
    scale = MIN_SPEED_SCALE + (1.0 - MIN_SPEED_SCALE) * (v - LOW_SPEED_MPS) / (
        HIGH_SPEED_MPS - LOW_SPEED_MPS
    )
    return np.clip(scale, MIN_SPEED_SCALE, 1.0)


def thresholds(
    init_speed: float | np.ndarray, config: RfsConfig = DEFAULT_CONFIG
) -> tuple[np.ndarray, np.ndarray]:
    """(lateral, longitudinal) half-widths of the trust region, each (B, H) in metres.

    base x multiplier is formed before the speed scale, in the official order, so the float
    rounding matches.
    """
    scale = np.atleast_1d(speed_scale(init_speed))[:, None]
    base = np.asarray(config.base_thresholds, dtype=np.float64)
    lat_mult, lng_mult = config.lat_lng_multipliers
    return scale * (base * lat_mult), scale * (base * lng_mult)


def _fit_length(trajectory: np.ndarray, length: int) -> np.ndarray:
    if len(trajectory) >= length:
        return trajectory[:length]
    pad = np.repeat(trajectory[-1:], length - len(trajectory), axis=0)
    return np.concatenate([trajectory, pad], axis=0)


def normalize_rater_sets(
    trajectories: Sequence[Sequence[np.ndarray]],
    labels: Sequence[Sequence[float] | np.ndarray],
    config: RfsConfig = DEFAULT_CONFIG,
) -> tuple[np.ndarray, np.ndarray]:
    """Ragged rater sets -> (B, P, T, 2) trajectories and (B, P) labels.

    Per frame: keep the first P raters, or repeat the last rater (trajectory and label) up to
    P; then keep each trajectory's first T points, or repeat its last point up to T.
    """
    if len(trajectories) != len(labels):
        raise RaterSetError(
            f"{len(trajectories)} frames of rater trajectories but {len(labels)} of labels"
        )
    p, t = config.raters, config.num_points
    out_traj = np.empty((len(trajectories), p, t, 2), dtype=np.float64)
    out_labels = np.empty((len(trajectories), p), dtype=np.float64)
    for b, (frame_traj, frame_labels) in enumerate(zip(trajectories, labels, strict=True)):
        frame_labels = np.asarray(frame_labels, dtype=np.float64)
        if frame_labels.ndim != 1:
            raise RaterSetError(f"frame {b}: labels must be 1-D, got shape {frame_labels.shape}")
        if len(frame_traj) != len(frame_labels):
            raise RaterSetError(
                f"frame {b}: {len(frame_traj)} rater trajectories but {len(frame_labels)} labels"
            )
        if len(frame_traj) == 0:
            raise RaterSetError(f"frame {b}: no rater trajectories (select rated frames first)")
        for q in range(p):
            # q >= count repeats the last rater, which is what padding by copies amounts to.
            src = min(q, len(frame_traj) - 1)
            traj = np.asarray(frame_traj[src], dtype=np.float64)
            if traj.ndim != 2 or traj.shape[1] != 2 or len(traj) == 0:
                raise RaterSetError(
                    f"frame {b}, rater {src}: expected a non-empty (T, 2) array, "
                    f"got shape {traj.shape}"
                )
            out_traj[b, q] = _fit_length(traj, t)
            out_labels[b, q] = frame_labels[src]
    return out_traj, out_labels


def rater_directions(raters: np.ndarray) -> np.ndarray:
    """Unit heading of each rater step, (..., T, 2), from the displacement to the previous
    point (the origin before the first).

    A zero step (exact, no epsilon) takes the previous step's direction, (1, 0) at the start,
    so padding and stops inherit the last real heading. Zero-ness is judged on the original
    magnitudes; replacement runs forward in time so runs of zeros chain.
    """
    raters = np.asarray(raters, dtype=np.float64)
    steps = np.diff(raters, axis=-2, prepend=np.zeros_like(raters[..., :1, :]))
    still = np.linalg.norm(steps, axis=-1) == 0.0
    steps[..., 0, :] = np.where(still[..., 0, None], np.array([1.0, 0.0]), steps[..., 0, :])
    for k in range(1, steps.shape[-2]):
        steps[..., k, :] = np.where(still[..., k, None], steps[..., k - 1, :], steps[..., k, :])
    return steps / np.linalg.norm(steps, axis=-1, keepdims=True)


@dataclass(frozen=True)
class RfsResult:
    """score (B,) frame RFS; inside (B, I) within one rater's region at every horizon;
    per_candidate (B, I) after the floor; best_per_horizon (B, I, H) before averaging and the
    floor; normalized_distance (B, P, I, H); the normalised rater set (B, P, T, 2) and (B, P);
    lat/lng thresholds (B, H)."""

    score: np.ndarray
    inside: np.ndarray
    per_candidate: np.ndarray
    best_per_horizon: np.ndarray
    normalized_distance: np.ndarray
    rater_trajectories: np.ndarray
    rater_labels: np.ndarray
    lat_threshold: np.ndarray
    lng_threshold: np.ndarray


def rater_feedback_score(
    predictions: np.ndarray,
    weights: np.ndarray | Sequence[Sequence[float]],
    rater_trajectories: Sequence[Sequence[np.ndarray]],
    rater_labels: Sequence[Sequence[float] | np.ndarray],
    init_speed: np.ndarray | Sequence[float],
    config: RfsConfig = DEFAULT_CONFIG,
) -> RfsResult:
    """RFS of (B, I, T, 2) candidates with (B, I) weights against ragged rater sets.

    The frame score is the weighted sum of candidate scores; weights are not normalised (the
    challenge submits one candidate with weight 1).
    """
    preds = np.asarray(predictions, dtype=np.float64)
    if preds.ndim != 4 or preds.shape[-1] != 2:
        raise RfsInputError(f"predictions must be (B, I, T, 2), got {preds.shape}")
    n_frames, n_cand, n_points, _ = preds.shape
    if n_points != config.num_points:
        raise RfsInputError(
            f"predictions have {n_points} waypoints, the rater sets {config.num_points}"
        )
    probs = np.asarray(weights, dtype=np.float64)
    if probs.shape != (n_frames, n_cand):
        raise RfsInputError(f"weights must be {(n_frames, n_cand)}, got {probs.shape}")
    speed = np.asarray(init_speed, dtype=np.float64)
    if speed.shape != (n_frames,):
        raise RfsInputError(f"init_speed must be ({n_frames},), got {speed.shape}")
    if len(rater_trajectories) != n_frames:
        raise RaterSetError(f"{len(rater_trajectories)} rater sets for {n_frames} frames")

    raters, labels = normalize_rater_sets(rater_trajectories, rater_labels, config)
    steps = list(config.step_indices)
    heading = rater_directions(raters)[:, :, None, steps, :]  # (B, P, 1, H, 2)
    normal = np.stack([-heading[..., 1], heading[..., 0]], axis=-1)  # left of the heading
    error = preds[:, None, :, steps, :] - raters[:, :, None, steps, :]  # (B, P, I, H, 2)
    lng = np.abs(np.sum(error * heading, axis=-1))
    lat = np.abs(np.sum(error * normal, axis=-1))

    lat_thr, lng_thr = thresholds(speed, config)
    dist = np.maximum(lng / lng_thr[:, None, None, :], lat / lat_thr[:, None, None, :])
    inside = np.any(np.all(dist <= 1.0, axis=-1), axis=1)  # one rater at every horizon
    per_rater = labels[:, :, None, None] * config.decay ** np.maximum(dist - 1.0, 0.0)
    best = per_rater.max(axis=1)  # each horizon picks its own best rater
    mean = best.mean(axis=-1)
    per_candidate = np.where(inside, mean, np.maximum(config.floor, mean))
    return RfsResult(
        score=np.sum(per_candidate * probs, axis=-1),
        inside=inside,
        per_candidate=per_candidate,
        best_per_horizon=best,
        normalized_distance=dist,
        rater_trajectories=raters,
        rater_labels=labels,
        lat_threshold=lat_thr,
        lng_threshold=lng_thr,
    )


def frame_rfs(
    prediction: np.ndarray,
    raters: Sequence[np.ndarray],
    labels: Sequence[float] | np.ndarray,
    init_speed: float,
    config: RfsConfig = DEFAULT_CONFIG,
) -> tuple[float, bool]:
    """(RFS, inside) of one (T, 2) prediction with weight 1 against one frame's raters."""
    pred = np.asarray(prediction, dtype=np.float64)
    if pred.ndim != 2:
        raise RfsInputError(f"prediction must be (T, 2), got {pred.shape}")
    result = rater_feedback_score(
        pred[None, None], np.ones((1, 1)), [raters], [labels], [init_speed], config
    )
    return float(result.score[0]), bool(result.inside[0, 0])


@dataclass(frozen=True)
class TrustRegionRates:
    """Fractions of frames (one candidate each) inside a trust region.

    ``inside_any``: within one rater's region at every horizon (the RFS flag);
    ``inside_any_per_horizon``: within some rater's region at that horizon;
    ``inside_top`` / ``inside_top_per_horizon``: the same for the top-rated rater only;
    ``at_floor``: outside, with a horizon-mean below or at the floor, so scored ``floor``.
    """

    frames: int
    horizons_s: tuple[int, ...]
    inside_any: float
    inside_any_per_horizon: tuple[float, ...]
    inside_top: float
    inside_top_per_horizon: tuple[float, ...]
    at_floor: float

    def as_dict(self) -> dict[str, float]:
        out = {
            "frames": float(self.frames),
            "inside_any": self.inside_any,
            "inside_top": self.inside_top,
            "at_floor": self.at_floor,
        }
        for h, any_rate, top_rate in zip(
            self.horizons_s, self.inside_any_per_horizon, self.inside_top_per_horizon, strict=True
        ):
            out[f"inside_any_{h}s"] = any_rate
            out[f"inside_top_{h}s"] = top_rate
        return out


def top_rater_index(labels: np.ndarray) -> np.ndarray:
    """Index of the highest label along the last axis, the first on ties."""
    return np.argmax(np.asarray(labels, dtype=np.float64), axis=-1)


def trust_region_rates(
    result: RfsResult, candidate: int = 0, config: RfsConfig = DEFAULT_CONFIG
) -> TrustRegionRates:
    """Trust-region rates of one candidate per frame (the challenge has exactly one)."""
    n_frames = result.score.shape[0]
    if n_frames == 0:
        raise RfsInputError("trust_region_rates needs at least one frame")
    if not 0 <= candidate < result.inside.shape[1]:
        raise RfsInputError(f"candidate {candidate} out of range {result.inside.shape[1]}")
    within = result.normalized_distance[:, :, candidate, :] <= 1.0  # (B, P, H)
    top = top_rater_index(result.rater_labels)
    top_within = within[np.arange(n_frames), top]  # (B, H)
    raw = result.best_per_horizon[:, candidate].mean(axis=-1)
    floored = ~result.inside[:, candidate] & (raw <= config.floor)
    return TrustRegionRates(
        frames=n_frames,
        horizons_s=config.horizons_s,
        inside_any=float(result.inside[:, candidate].mean()),
        inside_any_per_horizon=tuple(float(r) for r in within.any(axis=1).mean(axis=0)),
        inside_top=float(top_within.all(axis=-1).mean()),
        inside_top_per_horizon=tuple(float(r) for r in top_within.mean(axis=0)),
        at_floor=float(floored.mean()),
    )


def top_rated_ade(
    prediction: np.ndarray,
    raters: Sequence[np.ndarray],
    labels: Sequence[float] | np.ndarray,
    horizon_s: float,
    config: RfsConfig = DEFAULT_CONFIG,
) -> float:
    """Leaderboard tie-breaker: ADE over the first ``horizon_s`` of a (T, 2) prediction against
    the highest-labelled rater (first on ties), normalised like the RFS rater set."""
    pred = np.asarray(prediction, dtype=np.float64)
    if pred.shape != (config.num_points, 2):
        raise RfsInputError(f"prediction must be ({config.num_points}, 2), got {pred.shape}")
    n = horizon_s * config.frequency_hz
    if abs(n - round(n)) > 1e-9 or not 1 <= round(n) <= config.num_points:
        raise RfsInputError(f"horizon {horizon_s} s is not on the {config.frequency_hz} Hz grid")
    rater_set, rater_labels = normalize_rater_sets([raters], [labels], config)
    truth = rater_set[0, top_rater_index(rater_labels[0])]
    n = round(n)
    return float(np.linalg.norm(pred[:n] - truth[:n], axis=-1).mean())


def leaderboard_aggregate(
    frame_scores: Sequence[float] | np.ndarray, clusters: Sequence[str]
) -> dict[str, Any]:
    """Mean RFS per scenario cluster, then the unweighted mean over the clusters present.

    Keys: ``average_score`` (E2EDMetrics.average_score as third parties read it: the mean of
    the cluster means), ``frame_mean``, ``frames``, ``per_cluster`` and ``cluster_frames``
    (both keyed by cluster name in first-seen order).
    """
    scores = np.asarray(frame_scores, dtype=np.float64)
    if scores.ndim != 1 or len(scores) != len(clusters):
        raise RfsInputError(f"{scores.shape} frame scores for {len(clusters)} cluster names")
    if len(scores) == 0:
        raise RfsInputError("leaderboard_aggregate needs at least one frame")
    tags = np.asarray(clusters, dtype=object)
    names = list(dict.fromkeys(clusters))
    per_cluster = {name: float(scores[tags == name].mean()) for name in names}
    return {
        "average_score": float(np.mean(list(per_cluster.values()))),
        "frame_mean": float(scores.mean()),
        "frames": len(scores),
        "per_cluster": per_cluster,
        "cluster_frames": {name: int(np.sum(tags == name)) for name in names},
    }
