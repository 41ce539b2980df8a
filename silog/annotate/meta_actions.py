"""Stage 2 of the SI pipeline: the deterministic meta-action labeler.

Exactly the rules of the paper's appendix ("Rule-Based Meta-Action Derivation") over the ego's
future 3 s window: longitudinal first, then lateral, each an ordered list of rules.

WOD-E2E does not populate future velocities, so kinematics come from the 4 Hz positions:

- the window is the origin (t = 0) plus the first 12 future points (t = 0.25 ... 3.0 s);
- speed at each future point is the backward difference ``|p_k - p_(k-1)| * 4 Hz``;
- the start speed ``v_s`` is the same difference over the last two past points (t = -0.25 -> 0),
  since the current instant has no earlier future point; ``v_e`` is the speed at t = 3.0 s and
  ``v_max`` the largest of all 13 speeds;
- a step's heading is the direction of its displacement, or of the opposite when that is more
  than 90 degrees off the current heading (the ego moving backwards), so reversing keeps the
  body heading; headings are unwrapped, and a step shorter than ``MIN_HEADING_STEP_M`` keeps the
  previous heading (standing still has none);
- a "frame" of the sustained-yaw rule is one 4 Hz step: the 12 per-step heading changes must
  share a sign in >= 80 % of steps and average more than 1 degree per step;
- ``Delta x`` / ``Delta y`` are the position at t = 3.0 s in the current ego frame (left positive),
  ``|Delta theta|`` the heading at t = 3.0 s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from silog.logformat.trajectory import STATE_RATE_HZ

SPEED_STOP = 0.3  # m/s: below it the vehicle is stationary
LON_SPEED_RATIO = 0.15  # fractional speed-delta threshold
LON_MIN_DELTA = 0.5  # m/s: absolute speed-delta floor
REVERSE_DIST = 0.5  # m backwards over the window => reverse
LAT_OFFSET_STEER = 1.5  # m
LAT_OFFSET_NUDGE = 0.3  # m
YAW_CHANGE_STEER = 5.0  # degrees over the window
YAW_CHANGE_NUDGE = 1.5  # degrees over the window
SUSTAINED_YAW_RATIO = 0.8  # fraction of steps sharing the yaw sign
SUSTAINED_YAW_MEAN = 1.0  # degrees per step

WINDOW_S = 3.0
WINDOW_STEPS = int(WINDOW_S * STATE_RATE_HZ)  # 12
MIN_HEADING_STEP_M = 0.02  # below this a step's direction is noise


@dataclass(frozen=True)
class KinematicFacts:
    """What the labeler measured; stored with every label and shown to annotators."""

    start_speed: float  # m/s
    end_speed: float
    max_speed: float
    forward_displacement: float  # m, Delta x
    lateral_displacement: float  # m, Delta y, left positive
    heading_change_deg: float  # signed, left positive
    distance: float  # m travelled along the window
    sustained_yaw: str | None  # "left", "right" or None
    # Beyond the paper's window: the heading after the whole 5 s future, which tells a U-turn
    # from a turn while the ego is still in its first half.
    horizon_heading_change_deg: float = 0.0


@dataclass(frozen=True)
class MetaActions:
    longitudinal: str
    lateral: str
    facts: KinematicFacts


def kinematic_facts(
    past_x: np.ndarray, past_y: np.ndarray, future_x: np.ndarray, future_y: np.ndarray
) -> KinematicFacts:
    """Measure the future 3 s window. Needs >= 2 past points and >= 12 future points."""
    if len(future_x) < WINDOW_STEPS or len(past_x) < 2:
        raise ValueError(
            f"meta-actions need >= 2 past and >= {WINDOW_STEPS} future points "
            f"(got {len(past_x)} and {len(future_x)})"
        )
    xs = np.concatenate([[0.0], np.asarray(future_x[:WINDOW_STEPS], dtype=np.float64)])
    ys = np.concatenate([[0.0], np.asarray(future_y[:WINDOW_STEPS], dtype=np.float64)])
    dx, dy = np.diff(xs), np.diff(ys)
    steps = np.hypot(dx, dy)
    start_speed = (
        float(math.hypot(past_x[-1] - past_x[-2], past_y[-1] - past_y[-2])) * STATE_RATE_HZ
    )
    speeds = steps * STATE_RATE_HZ

    headings = _step_headings(dx, dy)
    yaw_rates = np.degrees(np.diff(np.concatenate([[0.0], headings])))
    return KinematicFacts(
        start_speed=start_speed,
        end_speed=float(speeds[-1]),
        max_speed=float(max(start_speed, speeds.max())),
        forward_displacement=float(xs[-1]),
        lateral_displacement=float(ys[-1]),
        heading_change_deg=float(math.degrees(headings[-1])),
        distance=float(steps.sum()),
        sustained_yaw=_sustained_yaw(yaw_rates),
        horizon_heading_change_deg=_horizon_heading_deg(future_x, future_y),
    )


def _step_headings(dx: np.ndarray, dy: np.ndarray) -> np.ndarray:
    """Body heading after each step, unwrapped (a U-turn ends near 180 degrees, not -180).

    A step whose direction is more than 90 degrees off the current heading is the ego moving
    backwards (no car turns that much in a quarter second), so the body faces the other way.
    """
    headings = np.zeros(len(dx))
    heading = 0.0
    for k in range(len(dx)):
        if math.hypot(dx[k], dy[k]) >= MIN_HEADING_STEP_M:
            turn = _wrap(math.atan2(dy[k], dx[k]) - heading)
            if abs(turn) > math.pi / 2:
                turn = _wrap(turn + math.pi)
            heading += turn
        headings[k] = heading
    return headings


def _horizon_heading_deg(future_x: np.ndarray, future_y: np.ndarray) -> float:
    xs = np.concatenate([[0.0], np.asarray(future_x, dtype=np.float64)])
    ys = np.concatenate([[0.0], np.asarray(future_y, dtype=np.float64)])
    return float(math.degrees(_step_headings(np.diff(xs), np.diff(ys))[-1]))


def _wrap(angle: float) -> float:
    return math.atan2(math.sin(angle), math.cos(angle))


def _sustained_yaw(yaw_rates_deg: np.ndarray) -> str | None:
    left = np.count_nonzero(yaw_rates_deg > 0)
    right = np.count_nonzero(yaw_rates_deg < 0)
    mean = float(yaw_rates_deg.mean())
    if abs(mean) <= SUSTAINED_YAW_MEAN:
        return None
    if mean > 0 and left >= SUSTAINED_YAW_RATIO * len(yaw_rates_deg):
        return "left"
    if mean < 0 and right >= SUSTAINED_YAW_RATIO * len(yaw_rates_deg):
        return "right"
    return None


def longitudinal_action(facts: KinematicFacts) -> str:
    v_s, v_e = facts.start_speed, facts.end_speed
    if facts.max_speed <= SPEED_STOP:
        return "stop"
    if facts.forward_displacement < -REVERSE_DIST:
        return "reverse"
    if v_s > SPEED_STOP and v_e <= SPEED_STOP:
        return "stopping"
    if v_s <= SPEED_STOP and v_e > SPEED_STOP:
        return "starting"
    if abs(v_e - v_s) > max(LON_MIN_DELTA, v_s * LON_SPEED_RATIO):
        return "accelerate" if v_e > v_s else "decelerate"
    return "maintain_speed"


def lateral_action(facts: KinematicFacts, longitudinal: str) -> str:
    dy = facts.lateral_displacement
    side = "left" if dy > 0 else "right"
    turn = abs(facts.heading_change_deg)
    if longitudinal == "reverse":
        # The paper's reverse branch: a backwards manoeuvre has no steer/nudge label of its own.
        return f"reverse_{side}" if abs(dy) > LAT_OFFSET_NUDGE else "maintain"
    if facts.sustained_yaw is not None:
        return f"steer_{facts.sustained_yaw}"
    if abs(dy) > LAT_OFFSET_STEER and turn > YAW_CHANGE_STEER:
        return f"steer_{side}"
    if abs(dy) > LAT_OFFSET_NUDGE and turn > YAW_CHANGE_NUDGE:
        return f"nudge_{side}"
    return "maintain"


def label_meta_actions(
    past_x: np.ndarray, past_y: np.ndarray, future_x: np.ndarray, future_y: np.ndarray
) -> MetaActions:
    facts = kinematic_facts(past_x, past_y, future_x, future_y)
    longitudinal = longitudinal_action(facts)
    return MetaActions(longitudinal, lateral_action(facts, longitudinal), facts)
