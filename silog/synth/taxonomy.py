"""The 20-class driving-intent taxonomy and the scenario clusters of the WOD-E2E side files.

Intent names and indices follow the paper's taxonomy table; the index is what a classifier
head and the ground-truth file use, so the order here must never change.
"""

from __future__ import annotations

INTENTS: tuple[str, ...] = (
    "cruising",
    "lane_keeping",
    "following",
    "lane_change_left",
    "lane_change_right",
    "turning_left",
    "turning_right",
    "u_turn",
    "starting",
    "stopping",
    "waiting",
    "accelerating",
    "decelerating",
    "braking",
    "yielding",
    "overtaking",
    "merging",
    "avoiding_obstacle",
    "parking",
    "reversing",
)

INTENT_INDEX: dict[str, int] = {name: index for index, name in enumerate(INTENTS)}

# Maneuvers that are rare in real driving logs; the scenario deck schedules them least often.
LONG_TAIL_INTENTS: frozenset[str] = frozenset(
    {
        "u_turn",
        "reversing",
        "parking",
        "yielding",
        "avoiding_obstacle",
        "overtaking",
        "merging",
    }
)

# Spelled exactly as in val_sequence_name_to_scenario_cluster.json ("Interections" sic).
SCENARIO_CLUSTERS: tuple[str, ...] = (
    "Construction",
    "Interections",
    "Pedestrian",
    "Cyclist",
    "Multi-Lane Maneuvers",
    "Single-Lane Maneuvers",
    "Cut_ins",
    "Foreign Object Debris",
    "Special Vehicles",
    "Spotlight",
    "Others",
)
