"""Scripts that move the ego sideways: lane changes, overtaking, merging, avoiding obstacles."""

from __future__ import annotations

import numpy as np

from silog.synth import props
from silog.synth.kinematics import (
    Timeline,
    profile_track,
    simulate,
    track_speed,
)
from silog.synth.paths import combined, smoothstep_shift
from silog.synth.scenarios.base import (
    X0_S,
    Scenario,
    Tag,
    constant_speed,
    cruise,
    lanes_phrase,
    road_length,
    time_at,
)
from silog.synth.scene_builder import SceneBuilder
from silog.synth.world import (
    EGO_FRONT_M,
    EGO_REAR_OVERHANG_M,
    LANE_WIDTH_M,
)

# A quintic lane change of length D peaks at a heading of 1.875 * 3.5 m / D. Over 80 m that stays
# under 5 degrees, so the counter-steer that settles the car in its new lane reads as a nudge,
# never as a steer the other way (which would contradict the lane change it completes).
LANE_CHANGE_MIN_M = 80.0


def _lane_change(rng: np.random.Generator, tl: Timeline, left: bool) -> Scenario:
    b = SceneBuilder(rng, tl, road_length(tl))
    road = b.straight_road(2)
    start_lane = 1 if left else 0
    base = b.lane_path(road, road.lane_offset(start_lane))
    v = float(rng.uniform(13.0, 15.5))
    t_start = float(rng.uniform(0.6, 1.2))
    length = float(rng.uniform(LANE_CHANGE_MIN_M, LANE_CHANGE_MIN_M + 10.0))
    duration = length / v
    s_start = X0_S + v * t_start
    amount = LANE_WIDTH_M if left else -LANE_WIDTH_M
    path = base.shifted(smoothstep_shift(s_start, length, amount))
    ego = simulate(path, X0_S + v * tl.times[0], v, cruise(v), tl)
    b.oncoming(road, X0_S, int(rng.integers(2, 5)))
    if rng.random() < 0.6:
        # Someone far ahead in the lane the ego leaves (left) or joins (right), never close.
        lane = b.lane_path(road, road.lane_offset(start_lane if left else 1 - start_lane))
        s_car = X0_S + float(rng.uniform(70, 110)) + v * tl.times[0]
        b.agent("car", profile_track(lane, s_car, constant_speed(v - 0.5, tl), tl), "ahead")
    side = "left" if left else "right"
    tag = Tag(f"lane_change_{side}", t_start - 0.5, t_start + duration + 0.5)
    return Scenario(
        f"lane_change_{side}",
        "Multi-Lane Maneuvers",
        b.build(),
        ego,
        (tag,),
        f"{lanes_phrase(road)}, in the {'right' if left else 'left'} lane",
    )


def lane_change_left(rng: np.random.Generator, tl: Timeline) -> Scenario:
    return _lane_change(rng, tl, left=True)


def lane_change_right(rng: np.random.Generator, tl: Timeline) -> Scenario:
    return _lane_change(rng, tl, left=False)


def overtake_slow(rng: np.random.Generator, tl: Timeline) -> Scenario:
    b = SceneBuilder(rng, tl, road_length(tl))
    road = b.straight_road(2)
    base = b.lane_path(road, road.lane_offset(1))
    v0 = float(rng.uniform(10.0, 12.0))
    v_pass = v0 + float(rng.uniform(1.5, 2.5))
    v_truck = float(rng.uniform(4.0, 6.0))
    t0 = float(tl.times[0])
    t_out = float(rng.uniform(0.3, 0.8))
    gap0 = float(rng.uniform(28.0, 34.0))
    truck_len = 9.0
    truck = b.agent(
        "truck",
        profile_track(
            base,
            X0_S + EGO_FRONT_M + gap0 + truck_len / 2 + v_truck * t0,
            constant_speed(v_truck, tl),
            tl,
        ),
        "slow",
    )

    def plan(t: float, _s: float, v: float) -> tuple[float, int]:
        return track_speed(v, v0 if t < t_out else v_pass, 1.0, 2.0), 1

    s_out = X0_S + v0 * t_out
    out = smoothstep_shift(s_out, v0 * 3.5, LANE_WIDTH_M)
    probe = simulate(base.shifted(out), X0_S + v0 * t0, v0, plan, tl)
    # Return once the ego's rear is 12 m clear of the truck's front.
    clear = probe.x - EGO_REAR_OVERHANG_M - (truck.track.x + truck_len / 2) > 12.0
    i_back = int(np.argmax(clear)) if clear.any() else len(clear) - 1
    t_back = float(tl.times[i_back])
    s_back = float(probe.s[i_back])
    path = base.shifted(combined(out, smoothstep_shift(s_back, v_pass * 4.0, -LANE_WIDTH_M)))
    ego = simulate(path, X0_S + v0 * t0, v0, plan, tl)
    b.oncoming(road, X0_S, int(rng.integers(1, 4)))
    tag = Tag("overtake", t_out - 0.5, t_back + 4.5)
    return Scenario(
        "overtake_slow",
        "Multi-Lane Maneuvers",
        b.build(),
        ego,
        (tag,),
        f"{lanes_phrase(road)} behind a slow truck",
    )


def merge_ramp(rng: np.random.Generator, tl: Timeline) -> Scenario:
    b = SceneBuilder(rng, tl, road_length(tl))
    v0 = float(rng.uniform(12.0, 13.5))
    v1 = float(rng.uniform(14.0, 15.5))
    t_merge = float(rng.uniform(0.6, 1.1))
    length = float(rng.uniform(LANE_CHANGE_MIN_M, LANE_CHANGE_MIN_M + 8.0))
    duration = length / v1
    s_merge = X0_S + v0 * t_merge
    ramp_end = s_merge + length + 10.0
    road = b.straight_road(2, ramp_end_s=ramp_end)
    base = b.lane_path(road, road.ramp_offset)
    path = base.shifted(smoothstep_shift(s_merge, length, LANE_WIDTH_M))
    ego = simulate(path, X0_S + v0 * tl.times[0], v0, cruise(v1, 1.0, 2.0), tl)
    lane1 = b.lane_path(road, road.lane_offset(1))
    t0 = float(tl.times[0])
    v_traffic = float(rng.uniform(14.0, 15.5))
    b.agent(
        "car",
        profile_track(
            lane1,
            X0_S + float(rng.uniform(30, 40)) + v_traffic * t0,
            constant_speed(v_traffic, tl),
            tl,
        ),
        "ahead",
    )
    b.agent(
        "car",
        profile_track(
            lane1,
            X0_S - float(rng.uniform(28, 36)) + v_traffic * t0,
            constant_speed(v_traffic, tl),
            tl,
        ),
        "behind",
    )
    b.roadside_sign(road, s_merge + 10.0, (236, 214, 40), "LANE ENDS MERGE LEFT")
    b.oncoming(road, X0_S, int(rng.integers(1, 4)))
    tag = Tag("merge", t_merge - 0.5, t_merge + duration + 1.5)
    return Scenario(
        "merge_ramp",
        "Multi-Lane Maneuvers",
        b.build(),
        ego,
        (tag,),
        "an on-ramp lane that ends, joining a four-lane road",
    )


def _avoid(rng: np.random.Generator, tl: Timeline, construction: bool) -> Scenario:
    b = SceneBuilder(rng, tl, road_length(tl))
    road = b.straight_road(2)
    lane_y = road.lane_offset(1)
    base = b.lane_path(road, lane_y)
    v = float(rng.uniform(8.0, 11.0))
    t_out = float(rng.uniform(0.6, 1.0))
    s_out = X0_S + v * t_out
    out_len = v * float(rng.uniform(2.3, 2.7))
    amount = float(rng.uniform(1.8, 2.2))
    s_obstacle = s_out + out_len + 6.0
    zone = 3.0 if not construction else 26.0
    s_back = s_obstacle + zone + 6.0
    back_len = v * float(rng.uniform(2.5, 2.9))
    path = base.shifted(
        combined(
            smoothstep_shift(s_out, out_len, amount), smoothstep_shift(s_back, back_len, -amount)
        )
    )
    ego = simulate(path, X0_S + v * tl.times[0], v, cruise(v), tl)
    if construction:
        # Cones taper in from the kerb to 0.6 m short of the shifted ego's right side.
        outer = road.right_edge + 0.3
        inner = lane_y + amount - 0.98 - 0.6
        for i in range(9):
            frac = min(i / 3, 1.0)
            x, y = road.center.point(s_obstacle - 3.0 + i * 3.4, outer + frac * (inner - outer))
            b.prop(props.cone(x, y))
        bx, by = road.center.point(s_obstacle + 6.0, road.right_edge + 1.2)
        b.prop(props.barrier(bx, by, 0.0))
        b.roadside_sign(road, s_obstacle - 25.0, (255, 130, 20), "ROAD WORK AHEAD")
    else:
        x, y = road.center.point(s_obstacle + 1.5, lane_y - float(rng.uniform(0.2, 0.5)))
        b.prop(props.debris(x, y, float(rng.uniform(0, np.pi)), rng))
    b.oncoming(road, X0_S, int(rng.integers(1, 4)))
    t_end = time_at(ego, s_back + back_len, tl.times)
    tag = Tag("avoid", t_out - 0.5, t_end + 0.5)
    name = "construction_shift" if construction else "avoid_debris"
    cluster = "Construction" if construction else "Foreign Object Debris"
    what = "cones closing part of its lane" if construction else "debris lying in its lane"
    return Scenario(name, cluster, b.build(), ego, (tag,), f"{lanes_phrase(road)} with {what}")


def avoid_debris(rng: np.random.Generator, tl: Timeline) -> Scenario:
    return _avoid(rng, tl, construction=False)


def construction_shift(rng: np.random.Generator, tl: Timeline) -> Scenario:
    return _avoid(rng, tl, construction=True)
