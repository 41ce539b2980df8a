import math
from dataclasses import replace

import numpy as np
import pytest

from silog.annotate.intents import COMPATIBLE, contradiction, rule_intent, validate_intent
from silog.annotate.meta_actions import KinematicFacts, MetaActions, label_meta_actions
from silog.logformat.taxonomy import INTENT_INDEX, INTENTS, LATERAL_ACTIONS, LONGITUDINAL_ACTIONS

FACTS = KinematicFacts(8.0, 8.0, 8.0, 24.0, 0.0, 0.0, 24.0, None)


def actions(lon: str, lat: str, **facts) -> MetaActions:
    return MetaActions(lon, lat, replace(FACTS, **facts))


def test_taxonomy_indices_follow_the_paper() -> None:
    assert len(INTENTS) == 20
    expected = {
        "cruising": 0,
        "lane_keeping": 1,
        "following": 2,
        "lane_change_left": 3,
        "lane_change_right": 4,
        "turning_left": 5,
        "turning_right": 6,
        "u_turn": 7,
        "starting": 8,
        "stopping": 9,
        "waiting": 10,
        "accelerating": 11,
        "decelerating": 12,
        "braking": 13,
        "yielding": 14,
        "overtaking": 15,
        "merging": 16,
        "avoiding_obstacle": 17,
        "parking": 18,
        "reversing": 19,
    }
    assert dict(INTENT_INDEX) == expected


def test_compatibility_tables_use_only_known_actions() -> None:
    for lon_ok, lat_ok in COMPATIBLE.values():
        assert lon_ok <= set(LONGITUDINAL_ACTIONS) and lat_ok <= set(LATERAL_ACTIONS)


# reverse_* lateral actions come only with the reverse longitudinal one, and vice versa.
LABELER_PAIRS = [
    (lon, lat)
    for lon in LONGITUDINAL_ACTIONS
    for lat in LATERAL_ACTIONS
    if lat == "maintain" or (lon == "reverse") == lat.startswith("reverse_")
]


@pytest.mark.parametrize(("lon", "lat"), LABELER_PAIRS)
@pytest.mark.parametrize("route", ["GO_STRAIGHT", "GO_LEFT", "GO_RIGHT", "UNKNOWN"])
def test_rule_intent_never_contradicts_its_own_meta_actions(lon: str, lat: str, route: str) -> None:
    for heading in (0.0, 10.0, 60.0, 170.0):
        meta = actions(lon, lat, heading_change_deg=heading, start_speed=9.0, end_speed=1.0)
        assert contradiction(rule_intent(meta, route).intent, meta) is None


def test_the_papers_hard_constraint_examples() -> None:
    assert contradiction("turning_right", actions("maintain_speed", "steer_left"))
    assert contradiction("lane_change_right", actions("maintain_speed", "steer_left"))
    assert contradiction("cruising", actions("stop", "maintain"))
    assert contradiction("turning_left", actions("maintain_speed", "steer_left")) is None
    # nudge_right around a parked car is avoiding_obstacle, not a contradiction.
    assert contradiction("avoiding_obstacle", actions("maintain_speed", "nudge_right")) is None


def test_validator_replaces_a_contradicting_intent_with_the_rule_fallback() -> None:
    meta = actions("maintain_speed", "steer_left", heading_change_deg=80.0)
    fallback = rule_intent(meta, "GO_LEFT")
    assert fallback.intent == "turning_left" and not fallback.needs_llm
    rejected = validate_intent("turning_right", meta, fallback)
    assert rejected.overridden and rejected.intent == "turning_left"
    assert rejected.proposed == "turning_right" and "steer_left" in rejected.reason
    kept = validate_intent("u_turn", meta, fallback)
    assert not kept.overridden and kept.intent == "u_turn"
    unknown = validate_intent("flying", meta, fallback)
    assert unknown.overridden and "unknown intent" in unknown.reason


def test_rule_intents_of_typical_trajectories() -> None:
    past_x, past_y = (np.arange(16) - 15) * 0.25 * 8.0, np.zeros(16)
    xs, ys, yaw, x, y = [], [], 0.0, 0.0, 0.0
    for _ in range(20):
        yaw += math.radians(4.5)  # 90 degrees over the 5 s future
        x, y = x + 1.5 * math.cos(yaw), y + 1.5 * math.sin(yaw)
        xs.append(x)
        ys.append(y)
    turn = label_meta_actions(past_x, past_y, np.array(xs), np.array(ys))
    assert rule_intent(turn, "GO_LEFT").intent == "turning_left"
    straight = label_meta_actions(past_x, past_y, np.arange(1, 21) * 2.0, np.zeros(20))
    assert rule_intent(straight, "GO_STRAIGHT").intent == "cruising"


def test_a_tight_curve_short_of_a_turns_heading_is_a_turn_not_lane_keeping() -> None:
    """4.5 m/s on a 30 m-radius curve, the route straight on: the ego yaws left 2.1 deg every
    step (sustained), 25 deg over the window. Lane keeping is for driving without sustained
    yaw, so the rules say turning_left, and leave it to the scene (a bend or an intersection)."""
    radius, speed = 30.0, 4.5

    def arc(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        angle = speed * t / radius
        return radius * np.sin(angle), radius * (1 - np.cos(angle))

    past_x, past_y = arc((np.arange(16) - 15) * 0.25)
    future_x, future_y = arc(np.arange(1, 21) * 0.25)
    curve = label_meta_actions(past_x, past_y, future_x, future_y)
    assert curve.lateral == "steer_left" and curve.facts.sustained_yaw == "left"
    assert 23.0 < curve.facts.heading_change_deg < 29.0
    proposal = rule_intent(curve, "GO_STRAIGHT")
    assert proposal.intent == "turning_left" and proposal.needs_llm
    asked = rule_intent(curve, "GO_LEFT")  # the route asks for it: no doubt left
    assert asked.intent == "turning_left" and not asked.needs_llm
