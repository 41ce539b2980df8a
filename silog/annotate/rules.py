"""The ``rules`` annotator: deterministic, from the kinematics alone; it writes no VQA."""

from __future__ import annotations

from silog.annotate.cot import ChainOfThought
from silog.annotate.intents import RuleIntent
from silog.annotate.meta_actions import MetaActions
from silog.annotate.proposal import Proposal
from silog.logformat.clips import ClipInput

PLANS: dict[str, str] = {
    "cruising": "Hold the lane and the current speed.",
    "lane_keeping": "Stay centred in the lane at a steady speed.",
    "following": "Keep a safe gap to the vehicle ahead and match its speed.",
    "lane_change_left": "Check the left lane, signal and move one lane to the left.",
    "lane_change_right": "Check the right lane, signal and move one lane to the right.",
    "turning_left": "Slow for the turn and turn left as the route asks.",
    "turning_right": "Slow for the turn and turn right as the route asks.",
    "u_turn": "Slow down and make a U-turn.",
    "starting": "Pull away smoothly from standstill.",
    "stopping": "Slow down smoothly and come to a stop.",
    "waiting": "Stay stopped until the way is clear.",
    "accelerating": "Speed up smoothly.",
    "decelerating": "Ease off and reduce speed.",
    "braking": "Brake firmly.",
    "yielding": "Slow down and give way.",
    "overtaking": "Pass the slower vehicle and return to the lane.",
    "merging": "Match the traffic speed and merge into the lane.",
    "avoiding_obstacle": "Steer around the obstacle while keeping clearance.",
    "parking": "Manoeuvre slowly into the parking spot.",
    "reversing": "Reverse slowly while watching behind.",
}


class RulesAnnotator:
    name = "rules"
    version = "1"
    needs_images = False

    def annotate(
        self, clip: ClipInput, actions: MetaActions | None, rule: RuleIntent | None
    ) -> Proposal:
        if actions is None or rule is None:
            return Proposal(None, 0.0)
        facts = actions.facts
        side = "left" if facts.lateral_displacement >= 0 else "right"
        cot = ChainOfThought(
            perceive=(
                f"Ego moves at {facts.start_speed:.1f} m/s; the route command is "
                f"{clip.route_command}."
            ),
            predict=(
                f"Over the next 3 s the ego reaches {facts.end_speed:.1f} m/s, covering "
                f"{facts.forward_displacement:.1f} m forward and "
                f"{abs(facts.lateral_displacement):.1f} m to the {side}, heading change "
                f"{facts.heading_change_deg:+.0f} deg."
            ),
            judge=(f"Kinematics say {actions.longitudinal} and {actions.lateral}: {rule.reason}."),
            plan=PLANS[rule.intent],
        )
        return Proposal(rule.intent, 0.5 if rule.needs_llm else 0.9, cot)
