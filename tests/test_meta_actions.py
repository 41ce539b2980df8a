"""Every meta-action class, at and just past each threshold of the paper's table."""

import math
from dataclasses import replace

import numpy as np
import pytest

from silog.annotate import meta_actions as ma
from silog.annotate.meta_actions import (
    KinematicFacts,
    kinematic_facts,
    label_meta_actions,
    lateral_action,
    longitudinal_action,
)
from silog.logformat.taxonomy import LATERAL_ACTIONS, LONGITUDINAL_ACTIONS

EPS = 1e-6
BASE = KinematicFacts(
    start_speed=8.0,
    end_speed=8.0,
    max_speed=8.0,
    forward_displacement=24.0,
    lateral_displacement=0.0,
    heading_change_deg=0.0,
    distance=24.0,
    sustained_yaw=None,
)


def lon(**changes) -> str:
    return longitudinal_action(replace(BASE, **changes))


def lat(longitudinal: str = "maintain_speed", **changes) -> str:
    return lateral_action(replace(BASE, **changes), longitudinal)


def test_label_spaces_are_seven_plus_seven() -> None:
    assert len(LONGITUDINAL_ACTIONS) == 7 and len(LATERAL_ACTIONS) == 7


# ---------------------------------------------------------------- longitudinal, in rule order
def test_stop_at_and_past_speed_stop() -> None:
    s = ma.SPEED_STOP
    assert lon(start_speed=s, end_speed=s, max_speed=s, forward_displacement=0.1) == "stop"
    assert lon(start_speed=s, end_speed=s, max_speed=s + EPS, forward_displacement=0.1) != "stop"


def test_stop_wins_over_reverse() -> None:
    assert lon(max_speed=0.2, start_speed=0.1, end_speed=0.1, forward_displacement=-0.6) == "stop"


def test_reverse_at_and_past_reverse_dist() -> None:
    moving = {"start_speed": 1.0, "end_speed": 1.0, "max_speed": 1.0}
    assert lon(forward_displacement=-ma.REVERSE_DIST - EPS, **moving) == "reverse"
    assert lon(forward_displacement=-ma.REVERSE_DIST, **moving) == "maintain_speed"


def test_stopping_at_and_past_speed_stop() -> None:
    s = ma.SPEED_STOP
    assert lon(start_speed=s + EPS, end_speed=s, max_speed=5.0) == "stopping"
    assert lon(start_speed=s + EPS, end_speed=s + EPS, max_speed=5.0) != "stopping"
    assert lon(start_speed=s, end_speed=s, max_speed=5.0) != "stopping"


def test_starting_at_and_past_speed_stop() -> None:
    s = ma.SPEED_STOP
    assert lon(start_speed=s, end_speed=s + EPS, max_speed=5.0) == "starting"
    assert lon(start_speed=s + EPS, end_speed=3.0, max_speed=5.0) == "accelerate"
    assert lon(start_speed=s, end_speed=s, max_speed=5.0) == "maintain_speed"


def test_accelerate_and_decelerate_use_the_absolute_floor_at_low_speed() -> None:
    v = 2.0  # 0.15 * 2 = 0.3 < 0.5: the floor decides
    assert lon(start_speed=v, end_speed=v + ma.LON_MIN_DELTA) == "maintain_speed"
    assert lon(start_speed=v, end_speed=v + ma.LON_MIN_DELTA + EPS) == "accelerate"
    assert lon(start_speed=v, end_speed=v - ma.LON_MIN_DELTA) == "maintain_speed"
    assert lon(start_speed=v, end_speed=v - ma.LON_MIN_DELTA - EPS) == "decelerate"


def test_accelerate_and_decelerate_use_the_ratio_at_high_speed() -> None:
    v = 10.0  # 0.15 * 10 = 1.5 > 0.5: the ratio decides
    delta = v * ma.LON_SPEED_RATIO
    assert lon(start_speed=v, end_speed=v + delta) == "maintain_speed"
    assert lon(start_speed=v, end_speed=v + delta + EPS, max_speed=12.0) == "accelerate"
    assert lon(start_speed=v, end_speed=v - delta) == "maintain_speed"
    assert lon(start_speed=v, end_speed=v - delta - EPS) == "decelerate"


# ---------------------------------------------------------------------- lateral, in rule order
def test_sustained_yaw_gives_steer_whatever_the_offset() -> None:
    assert lat(sustained_yaw="left") == "steer_left"
    assert lat(sustained_yaw="right", lateral_displacement=0.1) == "steer_right"


def test_steer_by_offset_and_heading_at_and_past_thresholds() -> None:
    y, h = ma.LAT_OFFSET_STEER, ma.YAW_CHANGE_STEER
    assert lat(lateral_displacement=y + EPS, heading_change_deg=h + EPS) == "steer_left"
    assert lat(lateral_displacement=-y - EPS, heading_change_deg=-h - EPS) == "steer_right"
    # At either threshold it falls through to the nudge rule.
    assert lat(lateral_displacement=y, heading_change_deg=h + EPS) == "nudge_left"
    assert lat(lateral_displacement=y + EPS, heading_change_deg=h) == "nudge_left"


def test_nudge_at_and_past_thresholds() -> None:
    y, h = ma.LAT_OFFSET_NUDGE, ma.YAW_CHANGE_NUDGE
    assert lat(lateral_displacement=y + EPS, heading_change_deg=h + EPS) == "nudge_left"
    assert lat(lateral_displacement=-y - EPS, heading_change_deg=h + EPS) == "nudge_right"
    assert lat(lateral_displacement=y, heading_change_deg=h + EPS) == "maintain"
    assert lat(lateral_displacement=y + EPS, heading_change_deg=h) == "maintain"


def test_reverse_branch() -> None:
    y = ma.LAT_OFFSET_NUDGE
    assert lat("reverse", lateral_displacement=y + EPS) == "reverse_left"
    assert lat("reverse", lateral_displacement=-y - EPS) == "reverse_right"
    assert lat("reverse", lateral_displacement=y) == "maintain"
    assert lat("reverse", lateral_displacement=2.0, sustained_yaw="left") == "reverse_left"


# ------------------------------------------------------------ measurements from 4 Hz positions
def _arc(speed: float, yaw_rate_deg_per_step: float, steps: int, start_yaw: float = 0.0):
    x = y = 0.0
    yaw = start_yaw
    xs, ys = [], []
    for _ in range(steps):
        yaw += math.radians(yaw_rate_deg_per_step)
        x += speed / 4 * math.cos(yaw)
        y += speed / 4 * math.sin(yaw)
        xs.append(x)
        ys.append(y)
    return np.array(xs), np.array(ys)


def _straight_past(speed: float) -> tuple[np.ndarray, np.ndarray]:
    t = (np.arange(16) - 15) * 0.25
    return t * speed, np.zeros(16)


@pytest.mark.parametrize(
    ("rate", "expected"), [(1.0 - 1e-3, None), (1.0 + 1e-3, "left"), (-1.0 - 1e-3, "right")]
)
def test_sustained_yaw_mean_threshold(rate: float, expected: str | None) -> None:
    fx, fy = _arc(8.0, rate, 20)
    assert kinematic_facts(*_straight_past(8.0), fx, fy).sustained_yaw == expected


def test_sustained_yaw_exactly_at_the_thresholds() -> None:
    at = np.full(12, ma.SUSTAINED_YAW_MEAN)
    assert ma._sustained_yaw(at) is None
    assert ma._sustained_yaw(at + 1e-9) == "left"
    assert ma._sustained_yaw(-at - 1e-9) == "right"
    # Exactly 80 % of the steps sharing the sign is enough (>=): 8 of 10.
    mixed = np.array([3.0] * 8 + [-0.5] * 2)
    assert ma._sustained_yaw(mixed) == "left"
    assert ma._sustained_yaw(np.array([3.0] * 7 + [-0.5] * 3)) is None


def test_sustained_yaw_needs_eighty_percent_of_steps_sharing_the_sign() -> None:
    # 12 steps: 10 left (83 %) vs 9 left (75 %), mean well above 1 deg/step either way.
    def window(left_steps: int):
        x = y = yaw = 0.0
        xs, ys = [], []
        for k in range(20):
            yaw += math.radians(4.0 if k < left_steps else (-0.5 if k < 12 else 0.0))
            x += 2.0 * math.cos(yaw)
            y += 2.0 * math.sin(yaw)
            xs.append(x)
            ys.append(y)
        return np.array(xs), np.array(ys)

    past = _straight_past(8.0)
    assert kinematic_facts(*past, *window(10)).sustained_yaw == "left"
    assert kinematic_facts(*past, *window(9)).sustained_yaw is None


def test_speeds_come_from_position_differences() -> None:
    past = _straight_past(6.0)
    fx = np.cumsum(np.linspace(6.0, 12.0, 20) / 4)
    facts = kinematic_facts(*past, fx, np.zeros(20))
    assert facts.start_speed == pytest.approx(6.0)
    assert facts.end_speed == pytest.approx(np.linspace(6.0, 12.0, 20)[11])
    assert facts.forward_displacement == pytest.approx(fx[11])
    assert label_meta_actions(*past, fx, np.zeros(20)).longitudinal == "accelerate"


def test_full_labels_of_typical_windows() -> None:
    past = _straight_past(8.0)
    left_turn = label_meta_actions(*past, *_arc(6.0, 5.0, 20))
    assert (left_turn.longitudinal, left_turn.lateral) == ("decelerate", "steer_left")
    standing = label_meta_actions(np.zeros(16), np.zeros(16), np.zeros(20), np.zeros(20))
    assert (standing.longitudinal, standing.lateral) == ("stop", "maintain")
    back_x, back_y = -np.arange(1, 21) * 0.4, -np.arange(1, 21) * 0.05
    reversing = label_meta_actions(np.zeros(16), np.zeros(16), back_x, back_y)
    assert (reversing.longitudinal, reversing.lateral) == ("reverse", "reverse_right")
    assert abs(reversing.facts.heading_change_deg) < 10  # body heading kept while backing up


def test_window_too_short_is_an_error() -> None:
    with pytest.raises(ValueError, match="future points"):
        kinematic_facts(np.zeros(16), np.zeros(16), np.zeros(5), np.zeros(5))


def test_u_turn_heading_is_unwrapped_and_not_mistaken_for_reversing() -> None:
    fx, fy = _arc(5.0, 9.5, 20)  # 190 degrees in 5 s
    facts = kinematic_facts(*_straight_past(5.0), fx, fy)
    assert facts.heading_change_deg == pytest.approx(9.5 * 12, abs=0.5)
    assert facts.horizon_heading_change_deg == pytest.approx(190.0, abs=0.5)
    assert facts.sustained_yaw == "left"
