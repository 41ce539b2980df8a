"""Counterfactual families: two variants of one scene whose correct futures differ only by a cue
the cameras show.

A builder takes the variant as ``cue`` (True: the variant with the pedestrian, the red light,
the stalled vehicle, the braking lead, the vehicle in the target lane). Every random number is
drawn the same way in both variants, before anything depends on the variant; the variant then
only decides whether the cue is in the world (or what it does: the light's colour, the lead's
braking) and what the ego does after the decision time ``t_d``. Until ``t_d`` both egos run the
same plan on the same path, so their past states are the same bit for bit at every decision
clip (the 2 Hz anchors in [t_d - 0.5 s, t_d]); after it they part. The cue is already in view
1.5 s before ``t_d``: the planner stacks the clips 0.5 s and 1 s before each decision clip.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from silog.synth.kinematics import (
    DT,
    Plan,
    Timeline,
    idm_accel,
    profile_track,
    simulate,
    stop_accel,
    track_speed,
)
from silog.synth.paths import Path, smoothstep_shift
from silog.synth.props import VEHICLE_SIZES
from silog.synth.scenarios.base import (
    X0_S,
    Scenario,
    Tag,
    agent_at,
    constant_speed,
    lanes_phrase,
    restart_time,
    road_length,
    time_at,
)
from silog.synth.scene_builder import ROAD_START_X, SceneBuilder
from silog.synth.world import EGO_FRONT_M, LANE_WIDTH_M, Agent, World

DECISION_TIMES = (2.0, 2.5, 3.0)  # s, on the 2 Hz clip grid
CUE_LEAD_S = 1.5  # the cue is in view this long before t_d

Builder = Callable[[np.random.Generator, Timeline, bool], Scenario]


@dataclass(frozen=True)
class FamilySpec:
    name: str
    cluster: str  # val_sequence_name_to_scenario_cluster.json spelling
    variants: tuple[str, str]  # (with the cue, without it)
    # The ground-truth intents each variant may have at its decision clips.
    decision_intents: tuple[frozenset[str], frozenset[str]]
    build: Builder

    def scenario_name(self, cue: bool) -> str:
        return f"{self.name}/{self.variant(cue)}"

    def variant(self, cue: bool) -> str:
        return self.variants[0 if cue else 1]


def _decision_time(rng: np.random.Generator) -> float:
    return DECISION_TIMES[int(rng.integers(len(DECISION_TIMES)))]


def _switch(t_d: float, before: Plan, after: Plan) -> Plan:
    """``before`` up to and including the simulation step at ``t_d``, ``after`` from the next."""

    def plan(t: float, s: float, v: float) -> tuple[float, int]:
        return before(t, s, v) if t < t_d + DT / 2 else after(t, s, v)

    return plan


def _hold(v_target: float, accel: float = 1.5, decel: float = 2.0) -> Plan:
    def plan(_t: float, _s: float, v: float) -> tuple[float, int]:
        return track_speed(v, v_target, accel, decel), 1

    return plan


def _without(world: World, *cue: Agent) -> World:
    return dataclasses.replace(world, agents=tuple(a for a in world.agents if a not in cue))


def _no_trees_near(world: World, x: float, y: float, radius: float) -> World:
    """The world without the trees around (x, y): they would hide the cue waiting there."""
    props = tuple(p for p in world.props if p.kind != "tree" or np.hypot(p.x - x, p.y - y) > radius)
    return dataclasses.replace(world, props=props)


# ------------------------------------------------------------------------------ pedestrian
def pedestrian_step_out(rng: np.random.Generator, tl: Timeline, cue: bool) -> Scenario:
    """A parent with a pushchair (and a companion or two) steps off the kerb into the ego's lane
    ahead: the ego stops for them. Without the cue the kerb stays empty and it cruises on."""
    b = SceneBuilder(rng, tl, road_length(tl))
    road = b.straight_road(1)
    path = b.lane_path(road, road.lane_offset(0))
    t_d = _decision_time(rng)
    v0 = float(rng.uniform(7.5, 9.0))
    decel = float(rng.uniform(2.1, 2.5))
    gap = float(rng.uniform(2.0, 3.0))  # the ego's bumper to the walkers' line when stopped
    companions = int(rng.integers(1, 3))
    speed = float(rng.uniform(1.3, 1.6))
    t_kerb = t_d - float(rng.uniform(0.1, 0.4))  # the pushchair reaches the kerb
    t0 = float(tl.times[0])
    s_d = X0_S + v0 * t_d  # the ego's rear axle at t_d (it cruises until then)
    s_stop = s_d + v0 * v0 / (2 * decel) + 0.3
    x_walk, _ = road.center.point(s_stop + EGO_FRONT_M + gap)
    wait_y = road.outer_right - 2.4  # waiting at the back of the sidewalk
    t_go = t_kerb - 0.2 - 2.4 / speed  # so the pushchair's front is at the kerb at t_kerb

    def walk(x: float, y: float) -> Path:
        return Path.straight(x, y, np.pi / 2, 60.0)

    knots = [(t0, 0.0), (t_go, 0.0), (t_go + 0.4, speed), (tl.end_time, speed)]
    walkers: list[Agent] = []
    # The pushchair leads; its parent walks right behind it, the others follow in file.
    walkers.append(
        b.agent("stroller", profile_track(walk(x_walk, wait_y - 0.42), 0.0, knots, tl), "cue")
    )
    for k in range(companions + 1):
        dx = 0.0 if k == 0 else (0.45 if k % 2 else -0.45)
        track = profile_track(walk(x_walk + dx, wait_y - 1.15 - 0.8 * k), 0.0, knots, tl)
        walkers.append(b.agent("pedestrian", track, "stepping_out"))
    clear_y = 1.0  # past the centre line: out of the ego's lane

    def conflict(t: float) -> bool:
        return any(agent_at(w, t, tl)[1] - w.length / 2 < clear_y for w in walkers)

    def yield_plan(t: float, s: float, v: float) -> tuple[float, int]:
        a = track_speed(v, v0)
        if s < s_stop + 0.5 and conflict(t):
            stop = stop_accel(s_stop - s, v, 0.0)
            if stop is not None:
                a = min(a, stop)
        return a, 1

    after = yield_plan if cue else _hold(v0)
    ego = simulate(path, X0_S + v0 * t0, v0, _switch(t_d, _hold(v0), after), tl)
    world = _no_trees_near(b.build(), x_walk, wait_y, 9.0)
    tags: tuple[Tag, ...] = ()
    if cue:
        tags = (Tag("yield", t_d, min(restart_time(ego, tl.times), tl.end_time)),)
    else:
        world = _without(world, *walkers)
    return Scenario(
        "",
        "Pedestrian",
        world,
        ego,
        tags,
        f"{lanes_phrase(road)} lined by sidewalks",
        decision_time=t_d,
    )


# ------------------------------------------------------------------------------ traffic light
def traffic_light(rng: np.random.Generator, tl: Timeline, cue: bool) -> Scenario:
    """Approaching a signalised junction to go straight on: red (stop at the line) or green
    (drive through). The approach has a second, near head over the lanes just past the stop
    line, and both heads are enlarged, so the colour reads at the planner's resolution."""
    b = SceneBuilder(rng, tl, road_length(tl))
    lanes = int(rng.integers(1, 3))
    road = b.straight_road(lanes)
    cross_lanes = int(rng.integers(1, 3))
    path = b.lane_path(road, road.lane_offset(lanes - 1))
    t_d = _decision_time(rng)
    # Slow enough to stop within 2.5 s of t_d without braking hard (under 3 m/s^2): the
    # decision clips' windows (3 s from t_d - 0.5 s) then end at rest, a "stopping".
    v0 = float(rng.uniform(4.8, 5.5))
    decel = float(rng.uniform(2.5, 2.8))
    t_green = t_d + float(rng.uniform(6.0, 8.0))
    t0 = float(tl.times[0])

    def braking(_t: float, _s: float, _v: float) -> tuple[float, int]:
        return -decel, 1

    # Where a stop from t_d comes to rest; the stop line is drawn 1 m ahead of its bumper.
    probe = simulate(path, X0_S + v0 * t0, v0, _switch(t_d, _hold(v0), braking), tl)
    s_line = float(probe.s.max()) + EGO_FRONT_M + 1.0
    reach = cross_lanes * LANE_WIDTH_M + 6.0
    junction, _ = b.intersection(road, s_line + 0.6 + reach, cross_lanes)
    schedule = ((-100.0, "red"), (t_green, "green")) if cue else ((-100.0, "green"),)
    far = b.signal(road, junction, schedule, scale=1.5)
    b.near_signal(road, s_line + 4.0, far, scale=1.8)

    def stop_plan(t: float, s: float, v: float) -> tuple[float, int]:
        if far.state(t) != "green":
            return braking(t, s, v)
        return track_speed(v, v0, 1.8, 2.5), 1

    plan = _switch(t_d, _hold(v0), stop_plan if cue else _hold(v0))
    ego = simulate(path, X0_S + v0 * t0, v0, plan, tl)
    return Scenario(
        "",
        "Interections",
        b.build(),
        ego,
        (),
        f"{lanes_phrase(road)} approaching a signalised intersection",
        decision_time=t_d,
    )


# ------------------------------------------------------------------------------ stalled vehicle
# Body colours that stand out from the asphalt, so the vehicle reads from 40 m at 80 px wide.
STALLED_COLORS = ((214, 214, 210), (230, 120, 30), (210, 170, 60), (190, 190, 196))


def stalled_vehicle(rng: np.random.Generator, tl: Timeline, cue: bool) -> Scenario:
    """A vehicle stands in the ego's lane with its hazard lights on: the ego slows and moves
    round it into the free left lane. Without it the ego keeps its lane and speed."""
    b = SceneBuilder(rng, tl, road_length(tl))
    road = b.straight_road(2)
    lane_y = road.lane_offset(1)
    base = b.lane_path(road, lane_y)
    t_d = _decision_time(rng)
    v0 = float(rng.uniform(7.5, 9.0))
    # The move to the left lane lasts 3.4-3.8 s: still under way 3 s after t_d, so the
    # decision clips' 3 s windows end on a nudge.
    move = v0 * float(rng.uniform(3.4, 3.8))
    # Its rear, ahead of the ego's bumper at t_d: the ego is 60 % through the move (2.4 m
    # over, clear of the vehicle) before its bumper gets there.
    gap_d = 0.62 * move + float(rng.uniform(2.0, 5.0))
    kind = ("suv", "van")[int(rng.integers(2))]
    color = STALLED_COLORS[int(rng.integers(len(STALLED_COLORS)))]
    v_pass = v0 - float(rng.uniform(2.0, 3.0))
    t0 = float(tl.times[0])
    s_d = X0_S + v0 * t_d
    length = VEHICLE_SIZES[kind][0]
    s_car = s_d + EGO_FRONT_M + gap_d + length / 2
    stalled = b.agent(
        kind,
        profile_track(base, s_car, constant_speed(0.0, tl), tl),
        "stalled",
        color,
        hazard=True,
    )
    b.oncoming(road, X0_S, int(rng.integers(1, 4)))
    s_move = s_d + 0.5
    path = base.shifted(smoothstep_shift(s_move, move, LANE_WIDTH_M if cue else 0.0))

    def pass_plan(_t: float, s: float, v: float) -> tuple[float, int]:
        past = s > s_car + length / 2 + 4.0
        return track_speed(v, v0 if past else v_pass, 1.2, 1.5), 1

    plan = _switch(t_d, _hold(v0), pass_plan if cue else _hold(v0))
    ego = simulate(path, X0_S + v0 * t0, v0, plan, tl)
    world = b.build()
    tags: tuple[Tag, ...] = ()
    if cue:
        t_moved = time_at(ego, s_move + move, tl.times)
        tags = (Tag("avoid", t_d, min(t_moved, tl.end_time) + 0.5),)
    else:
        world = _without(world, stalled)
    return Scenario(
        "",
        "Others",
        world,
        ego,
        tags,
        f"{lanes_phrase(road)}, in the right lane",
        decision_time=t_d,
    )


# ------------------------------------------------------------------------------ lead brake
# No red bodies: the brake lamps must stand out from the car they are on.
LEAD_COLORS = ((214, 214, 210), (30, 32, 36), (120, 124, 130), (28, 60, 120), (60, 90, 70))


def lead_brake(rng: np.random.Generator, tl: Timeline, cue: bool) -> Scenario:
    """Following a car at a city gap: it brakes hard (brake lights on) from 1.7 s before t_d,
    and from t_d the ego brakes firmly behind it; or it keeps its speed and the ego follows."""
    b = SceneBuilder(rng, tl, road_length(tl))
    road = b.straight_road(int(rng.integers(1, 3)))
    path = b.lane_path(road, road.lane_offset(road.lanes - 1))
    t_d = _decision_time(rng)
    v0 = float(rng.uniform(8.5, 10.5))
    gap0 = 2.5 + 1.2 * v0 + float(rng.uniform(0.0, 1.5))
    brake = float(rng.uniform(3.3, 3.8))
    v_low = float(rng.uniform(2.5, 3.5))
    kind = "suv" if rng.random() < 0.5 else "car"
    color = LEAD_COLORS[int(rng.integers(len(LEAD_COLORS)))]
    t0 = float(tl.times[0])
    t_brake = t_d - CUE_LEAD_S - 0.2
    if cue:
        knots = [
            (t0, v0),
            (t_brake, v0),
            (t_brake + (v0 - v_low) / brake, v_low),
            (tl.end_time, v_low),
        ]
    else:
        knots = constant_speed(v0, tl)
    length = VEHICLE_SIZES[kind][0]
    s_ego0 = X0_S + v0 * t0
    lead = b.agent(
        kind,
        profile_track(path, s_ego0 + EGO_FRONT_M + gap0 + length / 2, knots, tl),
        "braking_lead",
        color,
        lamp_scale=3.0,  # a full-width lamp bar
    )
    b.oncoming(road, X0_S, int(rng.integers(1, 4)))

    def follow(t: float, s: float, v: float) -> tuple[float, int]:
        lx, _, lv = agent_at(lead, t, tl)
        gap = lx - length / 2 - (float(path.pose(s)[0]) + EGO_FRONT_M)
        a = idm_accel(v, gap, lv, v0 + 1.0, headway_s=1.0)
        return max(min(a, track_speed(v, v0)), -7.5), 1

    # Until t_d the ego holds the speed of a lead that has not braked; the steady lead keeps
    # that speed, so holding it is following at a constant gap.
    ego = simulate(path, s_ego0, v0, _switch(t_d, _hold(v0), follow if cue else _hold(v0)), tl)
    return Scenario(
        "",
        "Single-Lane Maneuvers",
        b.build(),
        ego,
        (),
        f"{lanes_phrase(road)} in city traffic",
        decision_time=t_d,
    )


# ------------------------------------------------------------------------------ merge gap
MERGE_GAP_M = 14.0  # what the ego waits for behind the vehicle in the target lane


def merge_gap(rng: np.random.Generator, tl: Timeline, cue: bool) -> Scenario:
    """The on-ramp lane ends; a vehicle drives in the target lane just ahead-left: the ego
    slows, lets it pull ahead and merges behind it. With the lane free the ego merges now."""
    b = SceneBuilder(rng, tl, road_length(tl))
    t_d = _decision_time(rng)
    v0 = float(rng.uniform(11.5, 13.0))
    v1 = v0 + float(rng.uniform(0.5, 1.5))
    v_slow = v0 - float(rng.uniform(3.0, 4.0))
    length_merge = float(rng.uniform(80.0, 88.0))
    kind = ("suv", "van", "truck")[int(rng.integers(3))]
    ahead = float(rng.uniform(3.0, 6.0))  # its rear ahead of the ego's bumper at t_d
    v_block = v0 + float(rng.uniform(0.3, 0.8))
    far_ahead = float(rng.uniform(55.0, 70.0))
    t0 = float(tl.times[0])
    s_d = X0_S + v0 * t_d
    length = VEHICLE_SIZES[kind][0]
    s_block = s_d + EGO_FRONT_M + ahead + length / 2 - v_block * (t_d - t0)  # at t0
    # When the ego may merge: probe its slow-down (the plan does not look at the path).
    probe = simulate(
        Path.straight(ROAD_START_X, 0.0, 0.0, b.length),
        X0_S + v0 * t0,
        v0,
        _switch(t_d, _hold(v0), _hold(v_slow, 1.0, 1.6)),
        tl,
    )
    block_rear = s_block + v_block * (tl.times - t0) - length / 2
    room = block_rear - (probe.s + EGO_FRONT_M)
    # Not before t_d + 3.5 s: the decision clips' 3 s windows hold no merge.
    ready = np.nonzero((tl.times >= t_d + 3.5) & (room >= MERGE_GAP_M))[0]
    i_late = int(ready[0]) if len(ready) else tl.steps - 1
    t_late, s_late = float(tl.times[i_late]), float(probe.s[i_late])
    s_now = s_d + 0.5
    ramp_end = max(s_now, s_late) + length_merge + 10.0
    road = b.straight_road(2, ramp_end_s=ramp_end)
    base = b.lane_path(road, road.ramp_offset)
    lane1 = b.lane_path(road, road.lane_offset(1))
    blocker = b.agent(
        kind, profile_track(lane1, s_block, constant_speed(v_block, tl), tl), "merge_block"
    )
    b.agent(
        "car",
        profile_track(
            lane1, s_d + far_ahead - v_block * (t_d - t0), constant_speed(v_block, tl), tl
        ),
        "ahead",
    )
    b.roadside_sign(road, s_d - 20.0, (236, 214, 40), "LANE ENDS MERGE LEFT")
    b.oncoming(road, X0_S, int(rng.integers(1, 4)))
    if cue:
        path = base.shifted(smoothstep_shift(s_late, length_merge, LANE_WIDTH_M))

        def wait_plan(t: float, s: float, v: float) -> tuple[float, int]:
            if t < t_late:
                return track_speed(v, v_slow, 1.0, 1.6), 1
            return track_speed(v, v1, 1.2, 2.0), 1

        after = wait_plan
    else:
        path = base.shifted(smoothstep_shift(s_now, length_merge, LANE_WIDTH_M))
        after = _hold(v1, 1.0, 2.0)
    ego = simulate(path, X0_S + v0 * t0, v0, _switch(t_d, _hold(v0), after), tl)
    world = b.build()
    if cue:
        t_done = time_at(ego, s_late + length_merge, tl.times)
        tags = (
            Tag("yield", t_d, t_late),
            # From when a 3 s window first sees the move (about 20 m into it).
            Tag("merge", t_late + 1.5, min(t_done, tl.end_time) + 1.5),
        )
    else:
        t_done = time_at(ego, s_now + length_merge, tl.times)
        tags = (Tag("merge", t_d, min(t_done, tl.end_time) + 1.5),)
        world = _without(world, blocker)
    return Scenario(
        "",
        "Multi-Lane Maneuvers",
        world,
        ego,
        tags,
        "an on-ramp lane that ends, joining a four-lane road",
        decision_time=t_d,
    )


FAMILIES: tuple[FamilySpec, ...] = (
    FamilySpec(
        "pedestrian_step_out",
        "Pedestrian",
        ("pedestrian", "clear"),
        (frozenset({"yielding", "stopping"}), frozenset({"cruising"})),
        pedestrian_step_out,
    ),
    FamilySpec(
        "traffic_light",
        "Interections",
        ("red", "green"),
        (frozenset({"stopping"}), frozenset({"cruising"})),
        traffic_light,
    ),
    FamilySpec(
        "stalled_vehicle",
        "Others",
        ("stalled", "clear"),
        (frozenset({"avoiding_obstacle"}), frozenset({"cruising", "lane_keeping"})),
        stalled_vehicle,
    ),
    FamilySpec(
        "lead_brake",
        "Single-Lane Maneuvers",
        ("brake", "steady"),
        (frozenset({"braking", "decelerating"}), frozenset({"following"})),
        lead_brake,
    ),
    FamilySpec(
        "merge_gap",
        "Multi-Lane Maneuvers",
        ("vehicle", "gap"),
        (frozenset({"yielding", "decelerating"}), frozenset({"merging"})),
        merge_gap,
    ),
)


def build_variant(
    family: FamilySpec, cue: bool, rng: np.random.Generator, tl: Timeline
) -> Scenario:
    """The family's scene for one variant, named ``<family>/<variant>``."""
    scenario = family.build(rng, tl, cue)
    return dataclasses.replace(scenario, name=family.scenario_name(cue), cluster=family.cluster)
