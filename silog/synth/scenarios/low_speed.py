"""Low-speed scripts: parallel parking and backing away from a blocked lane."""

from __future__ import annotations

import numpy as np

from silog.synth import props
from silog.synth.kinematics import (
    Plan,
    Timeline,
    simulate,
    stop_accel,
    track_speed,
)
from silog.synth.paths import smoothstep_shift
from silog.synth.scenarios.base import (
    X0_S,
    Scenario,
    Tag,
    lanes_phrase,
    place,
    road_length,
)
from silog.synth.scene_builder import SceneBuilder
from silog.synth.world import (
    EGO_FRONT_M,
    EGO_REAR_OVERHANG_M,
)


def parallel_park(rng: np.random.Generator, tl: Timeline) -> Scenario:
    b = SceneBuilder(rng, tl, road_length(tl))
    road = b.straight_road(1, parking_right=True)
    base = b.lane_path(road, road.lane_offset(0))
    v0 = float(rng.uniform(5.0, 6.0))
    v_creep = float(rng.uniform(2.3, 2.8))
    t_in = float(rng.uniform(0.3, 0.8))
    shift_len = float(rng.uniform(11.0, 12.5))
    s_in = X0_S + v0 * t_in
    shift = road.right_edge + 1.2 - road.lane_offset(0)
    path = base.shifted(smoothstep_shift(s_in, shift_len, shift))
    s_stop = s_in + shift_len + float(rng.uniform(1.5, 2.5))

    def factory() -> Plan:
        def plan(_t: float, s: float, v: float) -> tuple[float, int]:
            target = v_creep if s > s_in - 18.0 else v0
            a = track_speed(v, target, 1.0, 1.5)
            stop = stop_accel(s_stop - s, v, 0.4)
            return (a if stop is None else min(a, stop)), 1

        return plan

    ego = place(path, factory, v0, s_in, t_in, tl)
    gap = (s_in + 2.0 - EGO_REAR_OVERHANG_M, s_stop + EGO_FRONT_M + 1.0)
    b.parked_cars(road, X0_S - 80.0, gap[1] + 60.0, skip=gap)
    b.oncoming(road, X0_S, int(rng.integers(1, 3)))
    tag = Tag("park", t_in - 1.5, tl.end_time)
    return Scenario(
        "parallel_park",
        "Others",
        b.build(),
        ego,
        (tag,),
        f"{lanes_phrase(road)} with a parking lane, looking for a space",
    )


def reverse_blocked(rng: np.random.Generator, tl: Timeline) -> Scenario:
    b = SceneBuilder(rng, tl, road_length(tl))
    road = b.straight_road(1, parking_right=True)
    path = b.lane_path(road, road.lane_offset(0))
    s_start = X0_S
    truck_gap = float(rng.uniform(2.0, 3.0))
    tx, ty = road.center.point(s_start + EGO_FRONT_M + truck_gap + 4.5, road.lane_offset(0))
    b.prop(props.parked_vehicle(tx, ty, 0.0, "truck", (236, 236, 230)))
    distance = float(rng.uniform(6.0, 8.0))
    t_back = float(rng.uniform(-1.0, -0.5))
    v_back = -float(rng.uniform(1.3, 1.8))
    s_target = s_start - distance

    def plan(t: float, s: float, v: float) -> tuple[float, int]:
        if t < t_back:
            return -1.0, 1  # holding still behind the truck
        remaining = s - s_target
        if remaining <= 0.3:
            return 2.0, -1
        needed = v * v / (2.0 * max(remaining - 0.3, 0.05))
        if needed > 0.6:
            return min(needed, 3.0), -1
        return min(max(0.9 * (v_back - v), -0.8), 0.8), -1

    ego = simulate(path, s_start, 0.0, plan, tl)
    b.parked_cars(road, X0_S - 80.0, s_start + 80.0)
    b.oncoming(road, X0_S, int(rng.integers(1, 3)))
    return Scenario(
        "reverse_blocked",
        "Others",
        b.build(),
        ego,
        (),
        f"{lanes_phrase(road)}, blocked by a delivery truck stopped in the lane",
    )
