"""Stage 3 rules: a pre-classification of the intent from the meta-actions and the WOD routing
command, and the kinematic consistency validator every annotator's intent goes through.

The paper's hard constraints are the model: an intent must not contradict either meta-action
axis ("if lateral_action = steer_left, do not output turning_right / lane_change_right; if
longitudinal_action = stop, do not output cruising"). Each intent therefore lists the
longitudinal and lateral actions it is compatible with; anything else is a contradiction.
"""

from __future__ import annotations

from dataclasses import dataclass

from silog.annotate.meta_actions import MetaActions
from silog.logformat.taxonomy import INTENTS

MOVING = frozenset({"stopping", "starting", "accelerate", "decelerate", "maintain_speed"})
FORWARD_LATERAL = frozenset({"steer_left", "steer_right", "nudge_left", "nudge_right", "maintain"})
STRAIGHTISH = frozenset({"maintain", "nudge_left", "nudge_right"})
# Keeping to a lane that curves yaws steadily: steer, with neither a lane change nor a turn.
ALONG_THE_LANE = FORWARD_LATERAL
ANY_LON = MOVING | {"stop", "reverse"}
ANY_LAT = FORWARD_LATERAL | {"reverse_left", "reverse_right"}

# intent -> (compatible longitudinal actions, compatible lateral actions)
COMPATIBLE: dict[str, tuple[frozenset[str], frozenset[str]]] = {
    "cruising": (frozenset({"maintain_speed", "accelerate", "decelerate"}), ALONG_THE_LANE),
    "lane_keeping": (frozenset({"maintain_speed", "accelerate", "decelerate"}), ALONG_THE_LANE),
    "following": (MOVING, ALONG_THE_LANE),
    "lane_change_left": (MOVING, frozenset({"nudge_left", "steer_left"})),
    "lane_change_right": (MOVING, frozenset({"nudge_right", "steer_right"})),
    "turning_left": (MOVING, frozenset({"steer_left"})),
    "turning_right": (MOVING, frozenset({"steer_right"})),
    "u_turn": (MOVING, frozenset({"steer_left", "steer_right"})),
    "starting": (frozenset({"starting", "accelerate"}), FORWARD_LATERAL),
    "stopping": (frozenset({"stopping", "decelerate"}), FORWARD_LATERAL),
    "waiting": (frozenset({"stop"}), FORWARD_LATERAL),  # creeping at a standstill may yaw
    "accelerating": (frozenset({"accelerate", "starting"}), FORWARD_LATERAL),
    "decelerating": (frozenset({"decelerate", "stopping"}), FORWARD_LATERAL),
    "braking": (frozenset({"decelerate", "stopping"}), FORWARD_LATERAL),
    "yielding": (frozenset({"decelerate", "stopping", "stop", "maintain_speed"}), FORWARD_LATERAL),
    # Passing alongside the overtaken car is straight driving: only the scene shows it.
    "overtaking": (frozenset({"maintain_speed", "accelerate", "decelerate"}), FORWARD_LATERAL),
    "merging": (MOVING, frozenset({"nudge_left", "nudge_right", "steer_left", "steer_right"})),
    "avoiding_obstacle": (
        frozenset({"maintain_speed", "accelerate", "decelerate", "stopping"}),
        frozenset({"nudge_left", "nudge_right", "steer_left", "steer_right"}),
    ),
    "parking": (ANY_LON, ANY_LAT),
    "reversing": (frozenset({"reverse"}), frozenset({"reverse_left", "reverse_right", "maintain"})),
}
assert set(COMPATIBLE) == set(INTENTS)

BRAKING_DECEL = 2.5  # m/s^2 mean over the window: harder than ordinary slowing down
CRUISING_SPEED = 8.0  # m/s: below it steady driving is lane keeping, not cruising
U_TURN_HEADING = 135.0  # degrees
TURN_HEADING = 30.0  # degrees


@dataclass(frozen=True)
class RuleIntent:
    intent: str
    reason: str
    needs_llm: bool  # the kinematics fit several intents; only the scene can tell


def rule_intent(actions: MetaActions, route: str) -> RuleIntent:
    """Pre-classify from kinematics and the routing command (GO_STRAIGHT/GO_LEFT/GO_RIGHT)."""
    lon, lat, facts = actions.longitudinal, actions.lateral, actions.facts
    turn = abs(facts.heading_change_deg)
    horizon_turn = abs(facts.horizon_heading_change_deg)
    if lon == "reverse":
        return RuleIntent("reversing", "backwards displacement over the window", True)
    if lon == "stop":
        return RuleIntent("waiting", "stationary for the whole window", True)
    if lat.startswith("steer_"):
        side = lat.removeprefix("steer_")
        if max(turn, horizon_turn) >= U_TURN_HEADING:
            return RuleIntent("u_turn", f"heading change {horizon_turn:.0f} deg over 5 s", False)
        turning = turn >= TURN_HEADING or route == f"GO_{side.upper()}"
        if turning or facts.sustained_yaw is not None:
            # The paper's taxonomy puts lane keeping with the straight-line intents (no
            # sustained yaw) and a turn "requires sustained yaw": a steady yaw is a turn, at an
            # intersection or round a bend. Short of a turn's heading change and of a route
            # turn, only the scene tells which.
            return RuleIntent(
                f"turning_{side}", f"{lat}, heading {turn:.0f} deg, {route}", not turning
            )
        return RuleIntent(f"lane_change_{side}", f"{lat} with a small heading change", True)
    if lat.startswith("nudge_"):
        side = lat.removeprefix("nudge_")
        return RuleIntent(f"lane_change_{side}", f"{lat}: a lane-change-scale offset", True)
    if lon == "stopping":
        return RuleIntent("stopping", "comes to a stop within the window", True)
    if lon == "starting":
        return RuleIntent("starting", "pulls away from standstill", False)
    if lon == "accelerate":
        return RuleIntent("accelerating", "speed rises past the threshold", False)
    if lon == "decelerate":
        decel = (facts.start_speed - facts.end_speed) / 3.0
        if decel >= BRAKING_DECEL:
            return RuleIntent("braking", f"mean deceleration {decel:.1f} m/s^2", True)
        return RuleIntent("decelerating", f"mean deceleration {decel:.1f} m/s^2", True)
    if facts.start_speed >= CRUISING_SPEED:
        return RuleIntent("cruising", f"steady at {facts.start_speed:.1f} m/s", True)
    return RuleIntent("lane_keeping", f"steady at {facts.start_speed:.1f} m/s", True)


def contradiction(intent: str, actions: MetaActions) -> str | None:
    """Why ``intent`` contradicts the meta-actions, or None when it is consistent."""
    if intent not in COMPATIBLE:
        return f"unknown intent {intent!r}"
    lon_ok, lat_ok = COMPATIBLE[intent]
    if actions.longitudinal not in lon_ok:
        return f"{intent} contradicts longitudinal action {actions.longitudinal}"
    if actions.lateral not in lat_ok:
        return f"{intent} contradicts lateral action {actions.lateral}"
    return None


@dataclass(frozen=True)
class ValidatedIntent:
    intent: str
    proposed: str
    overridden: bool
    reason: str | None


def validate_intent(proposed: str, actions: MetaActions, fallback: RuleIntent) -> ValidatedIntent:
    """Keep ``proposed`` unless it contradicts a meta-action axis; then take the rule fallback."""
    why = contradiction(proposed, actions)
    if why is None:
        return ValidatedIntent(proposed, proposed, False, None)
    return ValidatedIntent(fallback.intent, proposed, True, why)
