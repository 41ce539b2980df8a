"""Scripts where the ego gives way: to a pedestrian on a zebra crossing, to an ambulance."""

from __future__ import annotations

import numpy as np

from silog.synth.kinematics import (
    Timeline,
    profile_track,
    simulate,
    stop_accel,
    track_speed,
)
from silog.synth.paths import Path, smoothstep_shift
from silog.synth.scenarios.base import (
    X0_S,
    Scenario,
    Tag,
    agent_at,
    constant_speed,
    lanes_phrase,
    restart_time,
    road_length,
)
from silog.synth.scene_builder import SceneBuilder
from silog.synth.world import (
    EGO_FRONT_M,
    EGO_REAR_OVERHANG_M,
)


def ped_yield(rng: np.random.Generator, tl: Timeline) -> Scenario:
    b = SceneBuilder(rng, tl, road_length(tl))
    road = b.straight_road(1, parking_right=bool(rng.random() < 0.4))
    path = b.lane_path(road, road.lane_offset(0))
    v0 = float(rng.uniform(8.0, 10.0))
    trigger = float(rng.uniform(1.6, 2.0))
    t_brake = float(rng.uniform(-2.2, -1.6))
    s_stop = X0_S + v0 * t_brake + v0 * v0 / (2 * trigger) + 0.3
    s_line = s_stop + EGO_FRONT_M + 1.5
    s_cross = s_line + 1.5 + 1.6
    crosswalk = b.crosswalk(road, s_cross)
    b.stop_line(road, s_line)
    b.roadside_sign(road, s_line - 4.0, (250, 250, 250), "PEDESTRIAN CROSSING")
    # The pedestrian waits at the right kerb, then walks to the far side and along it.
    start_y = road.outer_right - 1.0
    across = road.left_edge + 1.2 - start_y
    crossing_x = float(crosswalk.corners[:, 0].mean()) + float(rng.uniform(-0.8, 0.8))
    walk = Path.from_curvature(
        crossing_x,
        start_y,
        np.pi / 2,
        [(across, 0.0, 0.0), (np.pi / 2, 1.0, 1.0), (200.0, 0.0, 0.0)],
    )
    speed = float(rng.uniform(1.0, 1.25))
    t_walk = float(rng.uniform(-0.6, 0.2))
    t0 = float(tl.times[0])
    walker = b.agent(
        "pedestrian",
        profile_track(
            walk, 0.0, [(t0, 0.0), (t_walk, 0.0), (t_walk + 0.6, speed), (tl.end_time, speed)], tl
        ),
        "crossing",
    )
    clear_y = 1.2  # past the centre line: out of the ego's lane

    def conflict(t: float) -> bool:
        _, py, _ = agent_at(walker, t, tl)
        return py < clear_y

    def plan(t: float, s: float, v: float) -> tuple[float, int]:
        a = track_speed(v, v0)
        if s < s_stop + 0.5 and conflict(t - 0.5):
            stop = stop_accel(s_stop - s, v, trigger)
            if stop is not None:
                a = min(a, stop)
        return a, 1

    ego = simulate(path, X0_S + v0 * t0, v0, plan, tl)
    t_restart = restart_time(ego, tl.times)
    for k in range(int(rng.integers(1, 3))):
        lateral = road.left_edge + float(rng.uniform(0.8, 2.4))
        strolling = b.lane_path(road, lateral, reverse=rng.random() < 0.5)
        s_on, _ = strolling.project(*road.center.point(s_cross + 10.0 + 12.0 * k, lateral))
        v_walk = float(rng.uniform(0.9, 1.4))
        b.agent(
            "pedestrian",
            profile_track(strolling, s_on + v_walk * (-t0 - 2.0), constant_speed(v_walk, tl), tl),
            "sidewalk",
        )
    if road.parking_right:
        b.parked_cars(road, X0_S - 80, s_line - 12.0)
        b.parked_cars(road, s_cross + 6.0, s_cross + 120.0)
    tag = Tag("yield", t_brake, min(t_restart, tl.end_time))
    return Scenario(
        "ped_yield",
        "Pedestrian",
        b.build(),
        ego,
        (tag,),
        f"{lanes_phrase(road)} approaching a zebra crossing",
    )


def emergency_yield(rng: np.random.Generator, tl: Timeline) -> Scenario:
    b = SceneBuilder(rng, tl, road_length(tl))
    road = b.straight_road(2)
    base = b.lane_path(road, road.lane_offset(1))
    v0 = float(rng.uniform(9.0, 12.0))
    t0 = float(tl.times[0])
    t_yield = float(rng.uniform(-1.8, -1.2))
    decel = float(rng.uniform(2.2, 2.7))
    pull = -float(rng.uniform(0.4, 0.7))
    s_yield = X0_S + v0 * t_yield
    path = base.shifted(smoothstep_shift(s_yield, 22.0, pull))
    v_amb = float(rng.uniform(16.5, 19.0))
    lane0 = b.lane_path(road, road.lane_offset(0))
    # The ambulance draws level with the ego around the time the ego comes to rest.
    t_level = t_yield + v0 / decel
    ego_s_level = s_yield + v0 * v0 / (2 * decel)
    s_amb = ego_s_level + (EGO_FRONT_M - EGO_REAR_OVERHANG_M) / 2 - v_amb * (t_level - t0)
    ambulance = b.agent(
        "ambulance",
        profile_track(lane0, s_amb, constant_speed(v_amb, tl), tl),
        "emergency",
        (240, 240, 236),
    )

    def plan(t: float, s: float, v: float) -> tuple[float, int]:
        ax, _, _ = agent_at(ambulance, t, tl)
        ahead = ax - float(path.pose(s)[0]) > 25.0
        if t >= t_yield and not ahead:
            return track_speed(v, 0.0, 1.5, decel), 1
        return track_speed(v, v0, 1.6, 2.0), 1

    ego = simulate(path, X0_S + v0 * t0, v0, plan, tl)
    t_restart = restart_time(ego, tl.times)
    tag = Tag("yield", t_yield, min(t_restart, tl.end_time))
    b.oncoming(road, X0_S, int(rng.integers(1, 3)))
    return Scenario(
        "emergency_yield",
        "Special Vehicles",
        b.build(),
        ego,
        (tag,),
        f"{lanes_phrase(road)} with an ambulance approaching from behind",
    )
