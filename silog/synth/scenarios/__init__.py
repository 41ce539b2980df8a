"""The scripted driving scenarios and the registry the deck draws from."""

from __future__ import annotations

from silog.synth.scenarios.base import Scenario, ScenarioSpec, Tag
from silog.synth.scenarios.junctions import (
    red_light_stop,
    red_light_wait,
    turn_left,
    turn_right,
    u_turn,
)
from silog.synth.scenarios.lateral import (
    avoid_debris,
    construction_shift,
    lane_change_left,
    lane_change_right,
    merge_ramp,
    overtake_slow,
)
from silog.synth.scenarios.longitudinal import (
    accelerate_open,
    cruise_straight,
    curve_keep,
    cut_in_brake,
    decelerate_zone,
    follow_cyclist,
    follow_lead,
)
from silog.synth.scenarios.low_speed import parallel_park, reverse_blocked
from silog.synth.scenarios.yielding import emergency_yield, ped_yield

SCENARIOS: tuple[ScenarioSpec, ...] = (
    ScenarioSpec("cruise_straight", "Others", 3, ("cruising",), cruise_straight),
    ScenarioSpec("curve_keep", "Single-Lane Maneuvers", 3, ("lane_keeping",), curve_keep),
    ScenarioSpec("follow_lead", "Single-Lane Maneuvers", 3, ("following",), follow_lead),
    ScenarioSpec("follow_cyclist", "Cyclist", 2, ("following",), follow_cyclist),
    ScenarioSpec("red_light_stop", "Interections", 3, ("stopping",), red_light_stop),
    ScenarioSpec("red_light_wait", "Interections", 3, ("waiting", "starting"), red_light_wait),
    ScenarioSpec("accelerate_open", "Others", 2, ("accelerating",), accelerate_open),
    ScenarioSpec("decelerate_zone", "Others", 2, ("decelerating",), decelerate_zone),
    ScenarioSpec("cut_in_brake", "Cut_ins", 2, ("braking",), cut_in_brake),
    ScenarioSpec(
        "lane_change_left", "Multi-Lane Maneuvers", 3, ("lane_change_left",), lane_change_left
    ),
    ScenarioSpec(
        "lane_change_right", "Multi-Lane Maneuvers", 3, ("lane_change_right",), lane_change_right
    ),
    ScenarioSpec("turn_left", "Interections", 3, ("turning_left",), turn_left),
    ScenarioSpec("turn_right", "Interections", 3, ("turning_right",), turn_right),
    ScenarioSpec("u_turn", "Interections", 1, ("u_turn",), u_turn),
    ScenarioSpec("ped_yield", "Pedestrian", 1, ("yielding",), ped_yield),
    ScenarioSpec("emergency_yield", "Special Vehicles", 1, ("yielding",), emergency_yield),
    ScenarioSpec("overtake_slow", "Multi-Lane Maneuvers", 1, ("overtaking",), overtake_slow),
    ScenarioSpec("merge_ramp", "Multi-Lane Maneuvers", 1, ("merging",), merge_ramp),
    ScenarioSpec("avoid_debris", "Foreign Object Debris", 1, ("avoiding_obstacle",), avoid_debris),
    ScenarioSpec(
        "construction_shift", "Construction", 1, ("avoiding_obstacle",), construction_shift
    ),
    ScenarioSpec("parallel_park", "Others", 1, ("parking",), parallel_park),
    ScenarioSpec("reverse_blocked", "Others", 1, ("reversing",), reverse_blocked),
)

__all__ = ["SCENARIOS", "Scenario", "ScenarioSpec", "Tag"]
