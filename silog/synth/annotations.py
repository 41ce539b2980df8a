"""Chain of thought (Perceive / Predict / Judge / Plan) and VQA pairs written from scene facts.

Every statement is read off :class:`SceneFacts` or the frame's intent, so an answer is true of
the scene the cameras show. A per-frame rng only picks among equivalent questions.
"""

from __future__ import annotations

import numpy as np

from silog.annotate.cot import ChainOfThought
from silog.synth.facts import SceneFacts, Thing

NAMES = {
    "car": "car",
    "suv": "SUV",
    "van": "van",
    "truck": "truck",
    "bus": "bus",
    "ambulance": "ambulance",
    "cyclist": "cyclist",
    "pedestrian": "pedestrian",
    "parked_car": "parked car",
    "parked_truck": "stopped delivery truck",
    "debris": "debris",
    "cone": "traffic cones",
    "barrier": "barrier",
    "stalled_vehicle": "stalled vehicle",
}
NUMBERS = ("no", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine")


def _name(thing: Thing) -> str:
    if thing.kind == "debris" and thing.role:
        return thing.role  # what the debris is, e.g. "a wooden pallet"
    return NAMES.get(thing.kind, thing.kind)


def _count(n: int, word: str) -> str:
    number = NUMBERS[n] if n < len(NUMBERS) else str(n)
    return f"{number} {word if n == 1 else word + 's'}"


def _where(thing: Thing) -> str:
    if thing.x > 0:
        return f"about {max(thing.ahead_m, 0.0):.0f} m ahead {thing.side}"
    return f"about {abs(thing.x):.0f} m behind {thing.side}"


# ----------------------------------------------------------------------------------------- CoT
def chain_of_thought(facts: SceneFacts, intent: str, setting: str) -> dict[str, str]:
    return {
        "perceive": _perceive(facts, setting),
        "predict": _predict(facts),
        "judge": _judge(facts, intent),
        "plan": "; ".join(f"{i + 1}. {step}" for i, step in enumerate(PLAN[intent])) + ".",
    }


def cot_text(cot: dict[str, str], intent: str) -> str:
    return ChainOfThought(**cot).text(intent)


def _perceive(f: SceneFacts, setting: str) -> str:
    motion = "is stationary" if f.ego_speed < 0.2 else f"travels at {f.ego_speed:.1f} m/s"
    parts = [f"Ego {motion} on {setting}"]
    if f.light is not None:
        parts.append(
            f"the traffic light for its lane is {f.light['state']}, "
            f"stop line {f.light['distance_m']:.0f} m ahead"
        )
    if f.lead is not None:
        parts.append(
            f"a {_name(f.lead)} is {f.lead.ahead_m:.0f} m ahead in the ego lane "
            f"at {f.lead.speed:.1f} m/s"
        )
    elif not _stalled(f):
        parts.append("the ego lane ahead is free of vehicles")
    if f.obstacle is not None:
        distance = max(f.obstacle.ahead_m, 0.0)
        if f.cones:
            parts.append(f"{_count(f.cones, 'cone')} narrow the lane from {distance:.0f} m ahead")
        elif f.obstacle.kind == "stalled_vehicle":
            parts.append(
                f"a stalled vehicle with its hazard lights on stands in the lane about "
                f"{distance:.0f} m ahead"
            )
        else:
            parts.append(f"{_name(f.obstacle)} sits in the lane about {distance:.0f} m ahead")
    if f.crossing and _stepping_out(f):
        parts.append(f"{_count(len(f.crossing), 'pedestrian')} stepping off the kerb into the road")
    elif _stepping_out(f):
        walking = [p for p in f.pedestrians if p.role == "stepping_out"]
        parts.append(
            f"{_count(len(walking), 'pedestrian')} at the kerb, one with a pushchair, "
            "heading into the road"
        )
    elif f.crossing:
        parts.append(f"{_count(len(f.crossing), 'pedestrian')} on or at the crosswalk")
    elif f.pedestrians:
        parts.append(f"{_count(len(f.pedestrians), 'pedestrian')} on the sidewalk")
    if f.special is not None:
        parts.append(f"an ambulance with flashing lights is {_where(f.special)}")
    blocking = [v for v in f.vehicles if v.role == "merge_block"]
    if blocking:
        parts.append(
            f"a {_name(blocking[0])} drives in the lane to merge into, {_where(blocking[0])}"
        )
    others = [v for v in f.vehicles if v is not f.lead and v is not f.special and v not in blocking]
    if others:
        oncoming = sum(1 for v in others if v.oncoming)
        parts.append(f"{_count(len(others), 'other road user')} nearby ({oncoming} oncoming)")
    if f.parked:
        parts.append(f"{_count(len(f.parked), 'parked vehicle')} along the kerb")
    if f.signs:
        parts.append(f"a sign reads '{f.signs[0]}'")
    return "; ".join(parts) + "."


def _predict(f: SceneFacts) -> str:
    parts = []
    if f.light is not None:
        change = f.light["changes_in_s"]
        if f.light["state"] != "green" and isinstance(change, float) and change < 4.0:
            parts.append(f"the light should turn green within about {change:.0f} s")
        else:
            parts.append(f"the light stays {f.light['state']} for now")
    if f.lead is not None:
        parts.append(f"the {_name(f.lead)} ahead keeps roughly {f.lead.speed:.0f} m/s")
    if f.crossing:
        parts.append("the pedestrian keeps crossing and clears the ego lane in a few seconds")
    elif _stepping_out(f):
        parts.append("the pedestrians step off the kerb into the ego lane within a second or two")
    if f.obstacle is not None:
        parts.append(f"the {'work zone' if f.cones else _name(f.obstacle)} stays where it is")
    if f.special is not None:
        ahead = f.special.x > 8.0
        parts.append("the ambulance drives on ahead" if ahead else "the ambulance passes the ego")
    if any(v.oncoming for v in f.vehicles):
        parts.append("oncoming traffic stays in its lanes")
    if not parts:
        parts.append("the road ahead stays clear and no one is expected to enter the ego lane")
    text = "; ".join(parts)
    return text[0].upper() + text[1:] + "."


JUDGE = {
    "cruising": "The lane is clear and the speed suits the road; keeping lane and speed is safe.",
    "lane_keeping": "The lane ahead is clear; tracking its centre at a steady speed is safe.",
    "accelerating": "The road ahead is open; accelerating smoothly to the limit is safe.",
    "decelerating": "The conditions ahead call for a lower speed; easing off gradually is safe.",
    "starting": "The way ahead is free now; moving off smoothly is safe.",
    "parking": "A free space is on the right and the lane is calm; a slow pull-in is safe.",
    "reversing": "The stopped truck blocks the lane and the road behind is clear: back up slowly.",
    "merging": "The ego's lane ends ahead; the gap in the left lane is long enough to merge.",
    "u_turn": "The route reverses here; the median opening and the clear opposing lanes allow it.",
}


def _judge(f: SceneFacts, intent: str) -> str:
    if intent in JUDGE:
        return JUDGE[intent]
    light_red = f.light is not None and f.light["state"] != "green"
    if intent == "following" and f.lead is not None:
        headway = f.lead.ahead_m / max(f.ego_speed, 0.5)
        return (
            f"The {_name(f.lead)} ahead sets the pace; a {f.lead.ahead_m:.0f} m gap "
            f"({headway:.1f} s) is safe to keep; passing is not warranted."
        )
    if intent == "following":
        return "Traffic ahead sets the pace; keeping a safe gap is right."
    if intent == "stopping" and light_red:
        return "The light is red; the ego must stop before the stop line, braking gently now."
    if intent == "stopping":
        return "The ego has to come to a stop ahead; braking gently now keeps it comfortable."
    if intent == "waiting" and light_red:
        return "The light is still red; the ego must stay behind the stop line."
    if intent == "waiting":
        return "The lane ahead is blocked for now; staying stopped is the only safe option."
    if intent == "braking" and f.lead is not None and f.lead.role == "braking_lead":
        return (
            f"The {_name(f.lead)} ahead brakes hard, its brake lights on; brake firmly to keep "
            "a safe gap."
        )
    if intent == "braking":
        what = f"the {_name(f.lead)} ahead" if f.lead is not None else "a vehicle ahead"
        return f"Too little room to {what}, which cut in and slows; brake firmly for a safe gap."
    if intent == "yielding" and f.special is not None:
        return "An emergency vehicle approaches with lights on; ease right and let it pass."
    if intent == "yielding" and any(v.role == "merge_block" for v in f.vehicles):
        return "A vehicle fills the gap in the left lane; slow down and merge in behind it."
    if intent == "yielding" and _stepping_out(f):
        return "A pedestrian steps off the kerb into the ego lane; the ego must stop and yield."
    if intent == "yielding":
        return "A pedestrian is on or about to enter the crosswalk; the ego must stop and yield."
    if intent == "overtaking":
        slow = f"{f.lead.speed:.0f} m/s" if f.lead is not None else "a crawl"
        return f"The vehicle ahead only does {slow}; the left lane is free, so overtaking is safe."
    if intent == "avoiding_obstacle":
        return "An obstacle takes part of the lane; a nudge keeps clearance, the next lane is free."
    side = intent.rsplit("_", 1)[1]
    if intent.startswith("lane_change"):
        return f"The {side} lane is free beside and behind the ego; changing lanes now is safe."
    state = f"the light is {f.light['state']}" if f.light is not None else "the junction is clear"
    return f"The route turns {side} here and {state}; a slow turn keeps clear of crossing traffic."


def _stepping_out(f: SceneFacts) -> bool:
    """Pedestrians about to enter, or entering, the road away from any crossing."""
    return any(p.role == "stepping_out" for p in f.pedestrians)


def _stalled(f: SceneFacts) -> bool:
    return f.obstacle is not None and f.obstacle.kind == "stalled_vehicle"


PLAN = {
    "cruising": ("Maintain speed", "keep the lane centre", "monitor oncoming traffic"),
    "lane_keeping": ("Hold speed", "follow the lane", "keep monitoring the road ahead"),
    "following": ("Match the lead vehicle's speed", "keep a 2 s gap", "watch its brake lights"),
    "lane_change_left": ("Signal left", "check the left lane", "move over smoothly"),
    "lane_change_right": ("Signal right", "check the right lane", "move over smoothly"),
    "turning_left": ("Slow to turning speed", "turn left through the junction", "straighten"),
    "turning_right": ("Slow to turning speed", "turn right into the cross road", "straighten"),
    "u_turn": ("Slow right down", "turn fully left through the median", "settle in the lane"),
    "starting": ("Release the brake", "move off smoothly", "accelerate to traffic speed"),
    "stopping": ("Decelerate smoothly", "stop before the line", "wait until it is clear"),
    "waiting": ("Stay stopped", "keep the brake on", "watch for the way to clear"),
    "accelerating": ("Accelerate smoothly", "keep the lane", "settle at the speed limit"),
    "decelerating": ("Ease off", "slow to the new limit", "keep the lane"),
    "braking": ("Brake firmly", "open the gap to the vehicle ahead", "then follow it"),
    "yielding": ("Slow down", "stop and give way", "continue once the way is clear"),
    "overtaking": ("Move to the left lane", "pass the slow vehicle", "return to the right lane"),
    "merging": ("Match the speed of the left lane", "merge into the gap", "settle in the lane"),
    "avoiding_obstacle": ("Maintain speed", "nudge around the obstacle", "return to the lane"),
    "parking": ("Creep slowly", "steer into the free space on the right", "stop by the kerb"),
    "reversing": ("Check behind", "reverse slowly away from the blockage", "stop with room"),
}


# ----------------------------------------------------------------------------------------- VQA
def vqa(facts: SceneFacts, intent: str, rng: np.random.Generator) -> list[dict[str, str]]:
    pairs = [
        ("existence", *_existence(facts, rng)),
        ("counting", *_counting(facts, rng)),
        ("spatial_ref", *_spatial(facts)),
        ("occlusion", *_occlusion(facts)),
        ("motion", *_motion(facts)),
        ("common_sense", *_common_sense(facts, intent)),
    ]
    return [{"category": c, "question": q, "answer": a} for c, q, a in pairs]


def _existence(f: SceneFacts, rng: np.random.Generator) -> tuple[str, str]:
    options = []
    if f.crosswalk_m is not None or f.pedestrians:
        if f.crossing:
            nearest = _where(f.crossing[0])
            answer = f"Yes - {_count(len(f.crossing), 'pedestrian')}, the nearest {nearest}."
        else:
            answer = "No - nobody is on the crosswalk or the carriageway."
        options.append(("Is there a pedestrian crossing the road ahead?", answer))
    if f.light is not None:
        state, distance = f.light["state"], f.light["distance_m"]
        answer = f"Yes - it is {state}, {distance:.0f} m ahead."
        options.append(("Is there a traffic light for the ego lane?", answer))
    if f.lead is not None:
        answer = f"Yes - a {_name(f.lead)} {_where(f.lead)}."
    elif _stalled(f):
        assert f.obstacle is not None
        answer = f"Yes - a stalled vehicle with its hazard lights on, {_where(f.obstacle)}."
    else:
        answer = "No - the ego lane ahead is clear."
    options.append(("Is there a vehicle in the ego lane ahead?", answer))
    if f.obstacle is not None:
        answer = f"Yes - {_name(f.obstacle)} {_where(f.obstacle)}."
        options.append(("Is anything blocking part of the ego lane?", answer))
    return options[int(rng.integers(len(options)))]


def _counting(f: SceneFacts, rng: np.random.Generator) -> tuple[str, str]:
    if f.pedestrians and rng.random() < 0.5:
        people = _count(len(f.pedestrians), "pedestrian")
        answer = f"{people[0].upper()}{people[1:]} within 40 m, {len(f.crossing)} on the road."
        return "How many pedestrians are near the ego vehicle?", answer
    moving, parked = len(f.vehicles), len(f.parked)
    answer = f"{moving + parked} - {moving} in traffic and {parked} parked."
    return "How many vehicles are within 60 m of the ego vehicle?", answer


def _spatial(f: SceneFacts) -> tuple[str, str]:
    target = f.obstacle or f.lead or (f.crossing[0] if f.crossing else None) or f.special
    if target is None and f.vehicles:
        target = min(f.vehicles, key=lambda v: np.hypot(v.x, v.y))
    if target is None:
        return "Where is the nearest other road user?", "There is none within 60 m."
    where = _where(target)
    side = "left" if target.y > 0 else "right"
    answer = f"{where[0].upper()}{where[1:]}, {abs(target.y):.1f} m {side} of the ego's axis."
    return f"Where is the {_name(target)} relative to the ego vehicle?", answer


OCCLUSION_TARGETS = (
    ("pedestrian", "crossing pedestrian"),
    ("traffic_light", "traffic light"),
    ("obstacle", "obstacle"),
    ("lead", "vehicle ahead"),
)


def _occlusion(f: SceneFacts) -> tuple[str, str]:
    for key, label in OCCLUSION_TARGETS:
        if key not in f.occlusion:
            continue
        hidden = f.occlusion[key]
        if hidden <= 0.05:
            answer = "No - it is clearly visible in the front camera."
        elif hidden < 0.6:
            answer = f"Partially - about {hidden * 100:.0f}% of it is hidden behind nearer objects."
        else:
            answer = "Mostly - nearer objects hide most of it from the front camera."
        return f"Is the {label} occluded in the front view?", answer
    return "Is the view ahead blocked by any nearby vehicle?", "No - the front view is clear."


def _motion(f: SceneFacts) -> tuple[str, str]:
    if f.crossing:
        person = f.crossing[0]
        if person.speed <= 0.2:
            return "Is the pedestrian at the crossing moving?", "No - standing at the kerb."
        direction = "right to left" if np.sin(person.heading) > 0 else "left to right"
        return "Is the pedestrian at the crossing moving?", f"Yes - walking from {direction}."
    if f.lead is not None:
        answer = f"Yes - at about {f.lead.speed:.1f} m/s." if f.lead.speed > 0.2 else "No."
        return f"Is the {_name(f.lead)} ahead moving?", answer
    if f.ego_speed < 0.2:
        state = "stationary"
    elif f.ego_accel > 0.4:
        state = f"speeding up ({f.ego_accel:.1f} m/s^2) at {f.ego_speed:.1f} m/s"
    elif f.ego_accel < -0.4:
        state = f"slowing down ({-f.ego_accel:.1f} m/s^2) at {f.ego_speed:.1f} m/s"
    else:
        state = f"holding a steady {f.ego_speed:.1f} m/s"
    return "Is the ego vehicle speeding up, slowing down or holding its speed?", f"It is {state}."


def _common_sense(f: SceneFacts, intent: str) -> tuple[str, str]:
    if f.light is not None and f.light["state"] == "red":
        return "What should the ego do at this light?", "Stop before the line and wait for green."
    if f.crossing and _stepping_out(f):
        return "What should a driver do when pedestrians step into the road ahead?", (
            "Yield: slow down and stop short of them until they have crossed the ego lane."
        )
    if f.crossing:
        return "What should a driver do when someone is on the crosswalk?", (
            "Yield: slow down and stop before the crossing until the pedestrian is clear."
        )
    if _stepping_out(f):
        return "What should a driver do when pedestrians are about to step into the road?", (
            "Slow down and be ready to stop: they have right of way once they are on the road."
        )
    if f.special is not None:
        return "How should the ego react to the ambulance?", (
            "Ease to the right, slow or stop, and let it pass before continuing."
        )
    if f.obstacle is not None:
        return "How should the ego handle the object in its lane?", (
            "Keep a safe lateral clearance by nudging into free space, then return to the lane."
        )
    if f.lead is not None and f.lead.speed < 0.5 * max(f.ego_speed, 1.0):
        return "Why keep a larger gap to the vehicle ahead?", (
            "It is much slower than the ego; the extra distance leaves time to react."
        )
    first, second, third = PLAN[intent]
    return "What is the safest behaviour for the ego now?", f"{first}, {second} and {third}."
