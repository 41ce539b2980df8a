"""Spread of an intent sweep: K plans for one scene, (..., K, 20, 2).

A sweep that ignores its intent collapses to one plan and scores 0 everywhere; label classes
then say whether the spread is the kind the intents ask for (distinct manoeuvres) or only
geometric noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from silog.eval.displacement import ade, horizon_points
from silog.eval.faithfulness import trajectory_meta_actions


def _pairs(plans: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    plans = np.asarray(plans, dtype=np.float64)
    if plans.ndim < 3 or plans.shape[-1] != 2:
        raise ValueError(f"a sweep is (..., K, T, 2), got {plans.shape}")
    i, j = np.triu_indices(plans.shape[-3], k=1)
    return plans, i, j


def _mean_over_pairs(values: np.ndarray) -> np.ndarray:
    # One plan has no pair: its spread is 0, not undefined, so sweeps of any K average cleanly.
    if values.shape[-1] == 0:
        return np.zeros(values.shape[:-1])
    return np.asarray(values.mean(axis=-1))


def pairwise_endpoint_distance(plans: np.ndarray, horizon_s: float = 5.0) -> np.ndarray:
    """MPED: mean over plan pairs i < j of the distance between their points at ``horizon_s``."""
    plans, i, j = _pairs(plans)
    end = plans[..., horizon_points(horizon_s, plans.shape[-2]) - 1, :]
    return _mean_over_pairs(np.linalg.norm(end[..., i, :] - end[..., j, :], axis=-1))


def pairwise_ade(plans: np.ndarray, horizon_s: float = 5.0) -> np.ndarray:
    """Mean over plan pairs i < j of the ADE between them."""
    plans, i, j = _pairs(plans)
    return _mean_over_pairs(ade(plans[..., i, :, :], plans[..., j, :, :], horizon_s))


def label_classes(past: np.ndarray, plans: np.ndarray) -> int:
    """Distinct (longitudinal, lateral) meta-action labels among one scene's (K, 20, 2) plans."""
    plans = np.asarray(plans)
    if plans.ndim != 3:
        raise ValueError(f"label_classes takes one scene's sweep (K, T, 2), got {plans.shape}")
    return len({trajectory_meta_actions(past, plan) for plan in plans})


@dataclass(frozen=True)
class SweepDiversity:
    mped3: float  # m
    mped5: float  # m
    pairwise_ade5: float  # m
    label_classes: int
    plans: int


def sweep_diversity(past: np.ndarray, plans: np.ndarray) -> SweepDiversity:
    """All diversity measures of one scene's sweep (K, 20, 2) given its past (16, >= 2)."""
    plans = np.asarray(plans, dtype=np.float64)
    return SweepDiversity(
        mped3=float(pairwise_endpoint_distance(plans, 3.0)),
        mped5=float(pairwise_endpoint_distance(plans, 5.0)),
        pairwise_ade5=float(pairwise_ade(plans, 5.0)),
        label_classes=label_classes(past, plans),
        plans=len(plans),
    )
