"""ADE / FDE on the WOD-E2E waypoint grid, and the roughness of a plan.

Waypoint i (1-based) sits at t = 0.25·i s, so a horizon of h seconds covers the first 4·h
points: 3 s is points 1..12 and 5 s all 20. The origin (t = 0) is not part of a trajectory.
"""

from __future__ import annotations

import numpy as np

WAYPOINT_RATE_HZ = 4.0
HORIZONS_S: tuple[float, ...] = (3.0, 5.0)


def horizon_points(horizon_s: float, available: int = 20) -> int:
    """How many leading waypoints a horizon covers; it must land on the 4 Hz grid."""
    n = horizon_s * WAYPOINT_RATE_HZ
    if abs(n - round(n)) > 1e-9 or not 1 <= round(n) <= available:
        raise ValueError(
            f"horizon {horizon_s} s is not a 0.25 s multiple within {available} waypoints"
        )
    return round(n)


def _errors(pred: np.ndarray, truth: np.ndarray, horizon_s: float) -> np.ndarray:
    pred, truth = np.asarray(pred, dtype=np.float64), np.asarray(truth, dtype=np.float64)
    if pred.shape[-1] != 2 or truth.shape[-1] != 2:
        raise ValueError(f"trajectories must end in (T, 2), got {pred.shape} and {truth.shape}")
    n = horizon_points(horizon_s, min(pred.shape[-2], truth.shape[-2]))
    return np.linalg.norm(pred[..., :n, :] - truth[..., :n, :], axis=-1)


def ade(pred: np.ndarray, truth: np.ndarray, horizon_s: float = 5.0) -> np.ndarray:
    """Mean L2 error over the horizon's waypoints; shape = the broadcast leading dims (0-d for
    a single trajectory)."""
    return np.asarray(_errors(pred, truth, horizon_s).mean(axis=-1))


def fde(pred: np.ndarray, truth: np.ndarray, horizon_s: float = 5.0) -> np.ndarray:
    """L2 error at the horizon's last waypoint; shape = the broadcast leading dims."""
    return np.asarray(_errors(pred, truth, horizon_s)[..., -1])


def displacement_metrics(pred: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    """Batch means of ADE/FDE at 3 s and 5 s for (N, 20, 2) predictions and ground truth."""
    if np.ndim(pred) != 3 or np.ndim(truth) != 3:
        raise ValueError("displacement_metrics takes batches shaped (N, 20, 2)")
    if len(pred) == 0:
        raise ValueError("displacement_metrics needs at least one trajectory")
    metrics: dict[str, float] = {}
    for horizon in HORIZONS_S:
        tag = f"{horizon:g}"
        metrics[f"ade{tag}"] = float(ade(pred, truth, horizon).mean())
        metrics[f"fde{tag}"] = float(fde(pred, truth, horizon).mean())
    return metrics


def plan_roughness(trajectories: np.ndarray) -> float:
    """Mean norm (m) of the second difference of consecutive waypoints, the origin included: a
    zig-zag plan scores far above a logged drive. NaN for no trajectory."""
    if len(trajectories) == 0:
        return float("nan")
    points = np.concatenate([np.zeros_like(trajectories[:, :1]), trajectories], axis=1)
    return float(np.linalg.norm(np.diff(points, n=2, axis=1), axis=-1).mean())
