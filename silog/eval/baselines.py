"""Kinematic baselines that see only the ego past: constant velocity (CV) and constant turn
rate and velocity (CTRV).

The past is (..., T, 6) with columns x, y, vx, vy, ax, ay at 4 Hz, oldest first, the last row
at t = 0 (the origin of the ego frame). Both baselines return (..., 20, 2) waypoints at
t = 0.25 ... 5 s.

Heading is the direction of the last past velocity, not the +x axis: base_link is the body
frame, and the direction of travel can differ from it by a few degrees (slip, the rear-axle
origin, and WOD-E2E repeating the previous velocity in the last row). Speed is that velocity's
norm, the same v0 the RFS speed scaling uses, so CV and CTRV differ only by the turn.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from silog.eval.displacement import WAYPOINT_RATE_HZ

FUTURE_POINTS = 20
FUTURE_T = np.arange(1, FUTURE_POINTS + 1) / WAYPOINT_RATE_HZ  # 0.25 ... 5.0 s
MIN_TURN_RATE = 1e-3  # rad/s: below it CTRV is CV (v/ω blows up, the arc is a line anyway)
TURN_WINDOW_S = 1.0
MIN_STEP_M = 0.02  # a shorter 4 Hz step's direction is position noise, not a heading


def _check_past(past: np.ndarray, rows: int) -> np.ndarray:
    past = np.asarray(past, dtype=np.float64)
    if past.ndim < 2 or past.shape[-1] < 4 or past.shape[-2] < rows:
        raise ValueError(f"past must be (..., >= {rows}, >= 4) [x, y, vx, vy, ...]: {past.shape}")
    return past


def _speed_heading(past: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    vx, vy = past[..., -1, 2], past[..., -1, 3]
    return np.hypot(vx, vy), np.arctan2(vy, vx)


def _rotate(x: np.ndarray, y: np.ndarray, heading: np.ndarray) -> np.ndarray:
    c, s = np.cos(heading)[..., None], np.sin(heading)[..., None]
    return np.stack([c * x - s * y, s * x + c * y], axis=-1)


def constant_velocity(past: np.ndarray) -> np.ndarray:
    """The current speed held straight along the current direction of travel."""
    past = _check_past(past, 1)
    speed, heading = _speed_heading(past)
    along = speed[..., None] * FUTURE_T
    return _rotate(along, np.zeros_like(along), heading)


def turn_rate(past: np.ndarray, window_s: float = TURN_WINDOW_S) -> np.ndarray:
    """Yaw rate (rad/s, left positive) over the last ``window_s`` of the past.

    Headings are the directions of the 4 Hz position steps; the least-squares slope of the
    unwrapped headings against time smooths the per-step jitter a plain difference would pass
    on. A window with a near-zero step (standing or creeping) has no reliable heading, so its
    rate is 0.
    """
    steps = round(window_s * WAYPOINT_RATE_HZ)
    past = _check_past(past, steps + 1)
    if steps < 2:
        raise ValueError("a turn rate needs a window of at least two steps (0.5 s)")
    d = np.diff(past[..., -(steps + 1) :, :2], axis=-2)
    headings = np.unwrap(np.arctan2(d[..., 1], d[..., 0]), axis=-1)
    t = np.arange(steps) / WAYPOINT_RATE_HZ
    t_centred = t - t.mean()
    slope = (headings * t_centred).sum(axis=-1) / (t_centred**2).sum()
    moving = (np.hypot(d[..., 0], d[..., 1]) >= MIN_STEP_M).all(axis=-1)
    return np.where(moving, slope, 0.0)


def constant_turn_rate(past: np.ndarray, window_s: float = TURN_WINDOW_S) -> np.ndarray:
    """CTRV: the current speed on a circular arc at the recent yaw rate; CV below 1e-3 rad/s."""
    past = _check_past(past, round(window_s * WAYPOINT_RATE_HZ) + 1)
    speed, heading = _speed_heading(past)
    omega = turn_rate(past, window_s)
    turning = np.abs(omega) >= MIN_TURN_RATE
    # The placeholder rate keeps v/ω finite where the arc is replaced by CV below.
    safe = np.where(turning, omega, 1.0)[..., None]
    radius = speed[..., None] / safe
    arc = _rotate(radius * np.sin(safe * FUTURE_T), radius * (1 - np.cos(safe * FUTURE_T)), heading)
    return np.where(turning[..., None, None], arc, constant_velocity(past))


BASELINES: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "constant_velocity": constant_velocity,
    "constant_turn_rate": constant_turn_rate,
}
