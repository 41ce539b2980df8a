"""What a scenario is, and the helpers the scripts share.

Each script places its key event a second or so after the first frame, so even a short
sequence shows the maneuver it is named after; the scene then carries on naturally for as long
as the sequence lasts. Tags mark when the ego performs a maneuver that kinematics alone cannot
name (a lateral move is a lane change, an overtake, a merge, an avoidance or a parking move
depending on the scene); the per-frame intent comes from the tags together with what the next
3 s of motion actually contain (:mod:`silog.synth.intents`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from silog.logformat.frames import RouteIntent
from silog.synth.kinematics import (
    Plan,
    Timeline,
    Track,
    simulate,
    track_speed,
)
from silog.synth.paths import Path
from silog.synth.scene_builder import ROAD_START_X
from silog.synth.world import (
    Agent,
    Road,
    World,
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

X0_S = -ROAD_START_X  # arc length of x = 0 on a straight road or lane that starts at ROAD_START_X


@dataclass(frozen=True)
class Tag:
    label: str  # turn_left, turn_right, u_turn, lane_change_left, lane_change_right, overtake,
    # merge, avoid, park, yield, curve
    start: float
    end: float


@dataclass(frozen=True, eq=False)
class Scenario:
    name: str
    cluster: str
    world: World
    ego: Track
    tags: tuple[Tag, ...]
    setting: str  # where the ego is, for the chain of thought
    turn: tuple[RouteIntent, float] | None = None  # routing command and when the turn is done
    decision_time: float | None = None  # counterfactual scenes: when the ego reacts to the cue

    def tags_between(self, t0: float, t1: float) -> set[str]:
        return {tag.label for tag in self.tags if tag.start <= t1 and tag.end >= t0}

    def route_at(self, t: float) -> RouteIntent:
        if self.turn is not None and t < self.turn[1]:
            return self.turn[0]
        return RouteIntent.GO_STRAIGHT


Builder = Callable[[np.random.Generator, Timeline], Scenario]


@dataclass(frozen=True)
class ScenarioSpec:
    name: str
    cluster: str  # val_sequence_name_to_scenario_cluster.json spelling
    weight: int  # relative frequency in the deck; 1 for long-tail maneuvers
    key_intents: tuple[str, ...]  # what the script exists to show, within its first 2 s
    build: Builder


def road_length(timeline: Timeline) -> float:
    return 700.0 + 16.0 * (timeline.end_time + 4.0)


def cruise(v_target: float, accel: float = 1.5, decel: float = 2.0) -> Plan:
    def plan(_t: float, _s: float, v: float) -> tuple[float, int]:
        return track_speed(v, v_target, accel, decel), 1

    return plan


def time_at(track: Track, s: float, times: np.ndarray) -> float:
    """First time the track reaches arc length ``s`` (inf if never)."""
    hit = np.nonzero(track.s >= s)[0]
    return float(times[hit[0]]) if len(hit) else float("inf")


def place(
    path: Path,
    factory: Callable[[], Plan],
    v0: float,
    s_mark: float,
    t_mark: float,
    timeline: Timeline,
) -> Track:
    """Simulate from a start chosen so the ego passes ``s_mark`` at ``t_mark``.

    Plans here depend on arc length, not time, until the mark, and the ego cruises at ``v0``
    at the start, so shifting the start by ``v0 * error`` fixes the arrival time exactly.
    """
    times = timeline.times
    s0 = s_mark - v0 * (t_mark - times[0])
    for _ in range(8):
        track = simulate(path, s0, v0, factory(), timeline)
        error = time_at(track, s_mark, times) - t_mark
        if abs(error) < 1e-6:
            break
        # Never reaching the mark within the timeline: start closer and measure again.
        s0 += v0 * error if np.isfinite(error) else 10.0
    return track


def agent_at(agent: Agent, t: float, timeline: Timeline) -> tuple[float, float, float]:
    step = timeline.step_at(t)
    return float(agent.track.x[step]), float(agent.track.y[step]), float(agent.track.v[step])


def restart_time(track: Track, times: np.ndarray) -> float:
    """When the ego moves off again after its first stop; inf if it never stops or restarts."""
    stopped = np.nonzero(np.abs(track.v) < 0.05)[0]
    if not len(stopped):
        return float("inf")
    moving = np.nonzero(track.v[stopped[0] :] > 0.3)[0]
    return float(times[stopped[0] + moving[0]]) if len(moving) else float("inf")


def constant_speed(v: float, timeline: Timeline) -> list[tuple[float, float]]:
    """Speed knots for an agent that keeps ``v`` all along."""
    return [(float(timeline.times[0]), v), (timeline.end_time, v)]


def lanes_phrase(road: Road) -> str:
    if road.lanes == 1:
        return "a two-lane street with one lane per direction"
    return f"a {2 * road.lanes}-lane road with {road.lanes} lanes per direction" + (
        " and a median" if road.median > 0 else ""
    )
