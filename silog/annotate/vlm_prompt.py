"""The user turn of the ``vlm`` annotator: the paper's Stage-3 intent prompt.

The prompt (appendix "VLM Intent Annotation Prompt") is the task, three hard constraints, the
evidence blocks (kinematic facts, rule pre-classification, the 20-class taxonomy) and a
single-JSON-object answer. The paper decodes the 4-step chain-of-thought and the auxiliary VQA
pairs in the same stage; silog makes exactly one call per clip, so the same answer also carries
``cot`` and ``vqa``. Clips without kinematics (too little future) or without camera images are
still asked; the prompt says what is missing.
"""

from __future__ import annotations

from silog.annotate.intents import RuleIntent
from silog.annotate.meta_actions import MetaActions
from silog.annotate.proposal import VQA_CATEGORIES
from silog.logformat.clips import FRONT_CAMERAS, ClipInput
from silog.logformat.taxonomy import INTENT_GROUPS, INTENTS

INTENT_DESCRIPTIONS: dict[str, str] = {
    "cruising": "steady travel at road speed (about 8 m/s or more) in the current lane",
    "lane_keeping": "staying centred in the lane at a steady, lower (urban) speed",
    "following": "keeping a gap to a lead vehicle and matching its speed",
    "starting": "pulling away from a standstill",
    "stopping": "slowing down to come to a stop within the window",
    "waiting": "stationary, waiting for a light, a queue or right of way",
    "accelerating": "clearly speeding up, no lateral manoeuvre",
    "decelerating": "easing off to a lower speed without stopping",
    "braking": "firm deceleration (about 2.5 m/s^2 or more on average)",
    "lane_change_left": "moving into the adjacent lane on the left",
    "lane_change_right": "moving into the adjacent lane on the right",
    "turning_left": "turning left at an intersection or into a road or driveway",
    "turning_right": "turning right at an intersection or into a road or driveway",
    "u_turn": "reversing the direction of travel (heading change of about 135 deg or more)",
    "yielding": "slowing or holding to give way to a road user with priority",
    "overtaking": "passing a slower or stopped vehicle through the adjacent lane",
    "merging": "joining a traffic flow: on-ramp, ending lane, lanes combining",
    "avoiding_obstacle": "steering around an obstacle (parked car, debris, works) in the lane",
    "parking": "slow manoeuvring into or out of a parking spot",
    "reversing": "driving backwards",
}
assert set(INTENT_DESCRIPTIONS) == set(INTENTS)
assert sorted(i for group in INTENT_GROUPS.values() for i in group) == sorted(INTENTS)

SYSTEM_PROMPT = (
    "You are an expert annotator of autonomous-driving scenes. You answer with exactly one "
    "JSON object and nothing else."
)

HARD_CONSTRAINTS = """\
HARD CONSTRAINTS (violations are rejected):
1. Your intent MUST be logically coherent with the Plan step of your chain-of-thought. If Plan
   says "slow down and yield", do not output accelerating or turning_left.
2. Your intent MUST NOT contradict the kinematic facts. E.g. if lateral_action = steer_left, do
   not output turning_right / lane_change_right; if longitudinal_action = stop, do not output
   cruising.
3. Use the IMAGE only to disambiguate what the kinematics cannot decide, e.g. steer_left at an
   intersection => turning_left; nudge_right around a parked car => avoiding_obstacle, not
   lane_change_right."""

COT_BLOCK = """\
4-STEP CHAIN-OF-THOUGHT (write it yourself, one or two sentences per step):
- Perceive: the scene: road layout, lanes, agents, signals, obstacles.
- Predict: how the scene and its agents evolve over the next few seconds.
- Judge: risks, and what the kinematics together with the scene imply.
- Plan: the ego's manoeuvre for the next 3 s."""

ANSWER_FORMAT = """\
Respond with a single JSON object:
{"intent": "<one of the taxonomy keys>",
 "confidence": "<high|medium|low>",
 "rationale": "<one sentence citing your Plan step and the image>",
 "coherent_with_cot": true,
 "cot": {"perceive": "...", "predict": "...", "judge": "...", "plan": "..."},
 "vqa": [{"category": "<VQA_CATEGORY>", "question": "...", "answer": "..."}]}
""".replace("VQA_CATEGORY", "|".join(VQA_CATEGORIES))


def build_prompt(clip: ClipInput, actions: MetaActions | None, rule: RuleIntent | None) -> str:
    """The user-turn text: task, constraints, evidence blocks, taxonomy and answer format."""
    has_image = any(clip.front_images.get(slug) for slug in FRONT_CAMERAS)
    blocks = [
        _task_block(has_image),
        HARD_CONSTRAINTS,
        COT_BLOCK,
        _facts_block(clip, actions),
        _rule_block(rule),
        _taxonomy_block(),
        ANSWER_FORMAT + _vqa_instruction(has_image),
    ]
    return "\n\n".join(blocks)


def _task_block(has_image: bool) -> str:
    view = (
        "the stitched front-3 camera view (front_left | front | front_right, left to right) "
        "at the clip's current instant"
        if has_image
        else "NO camera image (none was recorded for this clip)"
    )
    return (
        "TASK: Driving intent classification (20-class taxonomy).\n\n"
        f"You are given {view}, plus kinematic ground truth of the ego vehicle's next 3 s "
        "measured from its logged trajectory. Reason in a 4-step chain-of-thought, then assign "
        "exactly ONE intent label from the taxonomy below."
    )


def _facts_block(clip: ClipInput, actions: MetaActions | None) -> str:
    head = "KINEMATIC FACTS (ego vehicle, next 3 s; lateral and heading: left positive):"
    if actions is None:
        return (
            f"{head}\n- unavailable: the clip has too little logged future; decide from the "
            f"image and the route command.\n- route_command: {clip.route_command}"
        )
    f = actions.facts
    return "\n".join(
        [
            head,
            f"- longitudinal_action: {actions.longitudinal}",
            f"- lateral_action: {actions.lateral}",
            f"- start_speed: {f.start_speed:.1f} m/s",
            f"- end_speed: {f.end_speed:.1f} m/s",
            f"- max_speed: {f.max_speed:.1f} m/s",
            f"- heading_change: {f.heading_change_deg:+.1f} deg",
            f"- total_distance: {f.distance:.1f} m",
            f"- forward_displacement: {f.forward_displacement:+.1f} m",
            f"- lateral_displacement: {f.lateral_displacement:+.1f} m",
            f"- sustained_yaw: {f.sustained_yaw or 'none'}",
            f"- route_command: {clip.route_command}",
        ]
    )


def _rule_block(rule: RuleIntent | None) -> str:
    if rule is None:
        return "RULE PRE-CLASSIFICATION:\n- unavailable (no kinematic facts)"
    return (
        "RULE PRE-CLASSIFICATION:\n"
        f"- candidate_intent: {rule.intent}\n"
        f"- reason: {rule.reason}\n"
        f"- needs_llm: {'true' if rule.needs_llm else 'false'}"
    )


def _taxonomy_block() -> str:
    lines = ["INTENT TAXONOMY (key: description):"]
    for group, intents in INTENT_GROUPS.items():
        lines.append(f"{group.replace('_', ' ').capitalize()}:")
        lines.extend(f"- {intent}: {INTENT_DESCRIPTIONS[intent]}" for intent in intents)
    return "\n".join(lines)


def _vqa_instruction(has_image: bool) -> str:
    if not has_image:
        return 'There is no image, so return "vqa": [].'
    return (
        '"vqa" holds 3 to 6 question/answer pairs about what the image shows, each with one of '
        f"the categories {', '.join(VQA_CATEGORIES)}; answer only from what is visible."
    )
