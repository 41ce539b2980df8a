"""The three rated trajectories of a validation sequence's rated frame.

Raters score candidate 5 s futures; here the candidates are derived from the logged one: the
logged future with a little noise (scored high), a more cautious variant (slower, so it covers
less ground; mid score) and a worse one (drifting out of the lane and too fast, or moving off
when the ego should stay; low score). Points run t = 0.25 ... 5.25 s, 21 of them, as in the
released files.
"""

from __future__ import annotations

import numpy as np

from silog.logformat.trajectory import TrajectoryStates

PLACEHOLDER_SCORE = -1.0
RATED_COUNT = 3


def placeholders() -> list[TrajectoryStates]:
    """What every unrated validation frame carries: three empty trajectories scored -1."""
    return [TrajectoryStates(preference_score=PLACEHOLDER_SCORE) for _ in range(RATED_COUNT)]


def rated(logged: np.ndarray, rng: np.random.Generator) -> list[TrajectoryStates]:
    """Three distinct candidates from the logged (21, 2) future of the rated frame."""
    t = 0.25 * np.arange(1, len(logged) + 1)
    points = np.vstack([[0.0, 0.0], logged])
    travel = float(np.hypot(*np.diff(points, axis=0).T).sum())
    # A rater's trace wobbles a little around the path; a standing car's does not.
    wobble = (0.04 + 0.015 * t)[:, None] * min(travel / 10.0, 1.0)
    best = logged + rng.normal(0.0, 1.0, logged.shape) * wobble
    if travel < 1.0:
        # Standing still is right; the alternatives creep or drive off.
        cautious = _straight(t, 0.12 + 0.05 * float(rng.random()))
        worse = _straight(t, 3.0 + 1.5 * float(rng.random()))
    else:
        cautious = _retimed(logged, 0.72 + 0.08 * float(rng.random()))
        drift = (1.6 + 0.8 * float(rng.random())) * (1.0 if rng.random() < 0.5 else -1.0)
        worse = _retimed(logged, 1.2 + 0.1 * float(rng.random())) + _lateral(
            logged, drift * (t / t[-1]) ** 1.5
        )
    candidates = [
        (best, round(float(rng.uniform(8.5, 10.0)), 1)),
        (cautious, round(float(rng.uniform(5.5, 7.8)), 1)),
        (worse, round(float(rng.uniform(1.0, 4.0)), 1)),
    ]
    # Nothing in the release says the best comes first, so readers must not rely on it.
    return [
        TrajectoryStates(
            pos_x=xy[:, 0], pos_y=xy[:, 1], pos_z=np.zeros(len(xy)), preference_score=score
        )
        for xy, score in (candidates[i] for i in rng.permutation(len(candidates)).tolist())
    ]


def _straight(t: np.ndarray, speed: float) -> np.ndarray:
    return np.stack([speed * t, np.zeros_like(t)], axis=1)


def _retimed(logged: np.ndarray, factor: float) -> np.ndarray:
    """The logged path driven ``factor`` times as far by each instant (extrapolated straight)."""
    points = np.vstack([[0.0, 0.0], logged])
    along = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(points, axis=0).T))])
    wanted = along[1:] * factor
    x = np.interp(wanted, along, points[:, 0])
    y = np.interp(wanted, along, points[:, 1])
    beyond = np.maximum(wanted - along[-1], 0.0)
    end_dir = points[-1] - points[-2]
    norm = float(np.hypot(*end_dir))
    if norm > 1e-6:
        x = x + beyond * end_dir[0] / norm
        y = y + beyond * end_dir[1] / norm
    return np.stack([x, y], axis=1)


def _lateral(logged: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Offsets to the left of the logged path's direction at each point."""
    points = np.vstack([[0.0, 0.0], logged])
    direction = np.gradient(points, axis=0)[1:]
    norm = np.maximum(np.hypot(direction[:, 0], direction[:, 1]), 1e-9)
    normal = np.stack([-direction[:, 1] / norm, direction[:, 0] / norm], axis=1)
    return normal * offsets[:, None]
