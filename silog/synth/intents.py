"""The ground-truth intent of a frame: the scripted maneuver phase its next 3 s contain.

A lateral move is named by the maneuver tag it belongs to (turn, U-turn, lane change, merge,
overtake, avoidance, parking); everything else by its longitudinal motion and the scene (a
lead car makes it following, a pedestrian or an ambulance makes a slow-down yielding). Each
rule only fires when the window's kinematics agree with it, so an intent never contradicts
the motion it labels.
"""

from __future__ import annotations

from silog.annotate.meta_actions import MetaActions

MOVING = frozenset({"maintain_speed", "accelerate", "decelerate"})
NOT_STILL = MOVING | {"starting", "stopping"}
LEFT = frozenset({"nudge_left", "steer_left"})
RIGHT = frozenset({"nudge_right", "steer_right"})
NUDGE_OR_STEER = LEFT | RIGHT
GENTLE = frozenset({"maintain", "nudge_left", "nudge_right"})

# (tag, intent, allowed lateral actions, allowed longitudinal actions), in priority order.
LATERAL_RULES: tuple[tuple[str, str, frozenset[str], frozenset[str]], ...] = (
    ("u_turn", "u_turn", frozenset({"steer_left"}), NOT_STILL),
    ("turn_left", "turning_left", frozenset({"steer_left"}), NOT_STILL),
    ("turn_right", "turning_right", frozenset({"steer_right"}), NOT_STILL),
    ("park", "parking", NUDGE_OR_STEER, NOT_STILL),
    ("merge", "merging", LEFT, MOVING),
    ("overtake", "overtaking", NUDGE_OR_STEER, frozenset({"maintain_speed", "accelerate"})),
    ("avoid", "avoiding_obstacle", NUDGE_OR_STEER, MOVING),
    ("lane_change_left", "lane_change_left", LEFT, MOVING),
    ("lane_change_right", "lane_change_right", RIGHT, MOVING),
)

HARD_BRAKE_MPS2 = 3.0


def frame_intent(motion: MetaActions, tags: set[str], lead_close: bool, peak_decel: float) -> str:
    lon, lat = motion.longitudinal, motion.lateral
    if lon == "reverse":
        return "reversing"
    for tag, intent, lateral, longitudinal in LATERAL_RULES:
        if tag in tags and lat in lateral and lon in longitudinal:
            return intent
    if (
        lat in GENTLE
        and lon in MOVING
        and tags & {"lane_change_left", "lane_change_right", "merge"}
    ):
        # The counter-steer that ends a lane change: the car settles into its new lane.
        return "lane_keeping"
    if lat not in GENTLE:
        # Untagged lateral motion: name it by its kinematics alone.
        side = lat.split("_")[1]
        return f"turning_{side}" if lat.startswith("steer") else f"lane_change_{side}"
    if "park" in tags and lon in {"decelerate", "stopping", "stop", "maintain_speed"}:
        return "parking"
    if "yield" in tags and lon in {"decelerate", "stopping", "stop"}:
        return "yielding"
    if "overtake" in tags and lon in {"maintain_speed", "accelerate"}:
        return "overtaking"
    hard = peak_decel >= HARD_BRAKE_MPS2
    if lon == "stop":
        return "waiting"
    if lon == "stopping":
        return "braking" if hard else "stopping"
    if lon == "starting":
        return "starting"
    if lon == "decelerate" and hard:
        return "braking"
    if lead_close:
        return "following"
    if lon == "accelerate":
        return "accelerating"
    if lon == "decelerate":
        return "decelerating"
    if "curve" in tags:
        return "lane_keeping"
    return "cruising" if lat == "maintain" else "lane_keeping"
