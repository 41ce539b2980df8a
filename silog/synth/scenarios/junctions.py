"""Scripts at intersections: red-light stops and starts, turns and the U-turn."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from silog.logformat.frames import RouteIntent
from silog.synth.kinematics import (
    Plan,
    Timeline,
    profile_track,
    simulate,
    stop_accel,
    track_speed,
)
from silog.synth.paths import Path
from silog.synth.scenarios.base import (
    X0_S,
    Scenario,
    Tag,
    constant_speed,
    lanes_phrase,
    place,
    road_length,
    time_at,
)
from silog.synth.scene_builder import ROAD_START_X, SceneBuilder
from silog.synth.world import (
    EGO_FRONT_M,
    LANE_WIDTH_M,
    Road,
    TrafficLight,
)


def _light_plan(
    light: TrafficLight, s_stop: float, v_target: float, trigger: float, reaction: float
) -> Plan:
    """Drive at ``v_target``; stop at ``s_stop`` while the perceived light is not green."""

    def plan(t: float, s: float, v: float) -> tuple[float, int]:
        a = track_speed(v, v_target, 1.8, 2.5)
        if s < s_stop + 0.5 and light.state(t - reaction) != "green":
            stop = stop_accel(s_stop - s, v, trigger)
            if stop is not None:
                a = min(a, stop)
        return a, 1

    return plan


def _cross_traffic(b: SceneBuilder, cross: Road, count: int, t_from: float, t_to: float) -> None:
    """Cars crossing the junction on the cross road while the ego's light is red.

    One speed per direction and at least 2.5 s between cars, so no car catches up another.
    """
    rng = b.rng
    times = b.timeline.times
    for forward in (True, False):
        lane_lateral = cross.lane_offset(0) if forward else cross.opposing_offset(0)
        path = b.lane_path(cross, lane_lateral, reverse=not forward)
        v = float(rng.uniform(8.0, 12.0))
        t_pass = t_from + float(rng.uniform(0.0, 2.0))
        for _ in range(count):
            if t_pass > t_to:
                break
            s0 = path.length / 2 - v * (t_pass - times[0])
            b.agent(
                "car",
                profile_track(path, s0, constant_speed(v, b.timeline), b.timeline),
                "crossing",
            )
            t_pass += float(rng.uniform(2.5, 5.0))


def _signalised(
    rng: np.random.Generator,
    tl: Timeline,
    lanes: int,
    s_stop_ego: float,
    schedule: tuple[tuple[float, str], ...],
) -> tuple[SceneBuilder, Road, TrafficLight, Road, Path]:
    """A straight approach to a signalised junction whose stop line puts the ego's rear axle
    at ``s_stop_ego`` (lane arc length) when it stops with its bumper 1 m before the line."""
    b = SceneBuilder(rng, tl, road_length(tl))
    road = b.straight_road(lanes)
    cross_lanes = int(rng.integers(1, 3))
    reach = cross_lanes * LANE_WIDTH_M + 6.0
    s_line = s_stop_ego + EGO_FRONT_M + 1.0
    junction, cross = b.intersection(road, s_line + 0.6 + reach, cross_lanes)
    light = b.signal(road, junction, schedule)
    path = b.lane_path(road, road.lane_offset(int(rng.integers(lanes))))
    return b, road, light, cross, path


def red_light_stop(rng: np.random.Generator, tl: Timeline) -> Scenario:
    v0 = float(rng.uniform(9.0, 12.0))
    trigger = float(rng.uniform(1.6, 2.2))
    t_brake = float(rng.uniform(-2.2, -1.6))
    s_brake = X0_S + v0 * t_brake
    s_stop = s_brake + v0 * v0 / (2 * trigger) + 0.3
    t_stop = t_brake + v0 / trigger
    t_green = t_stop + float(rng.uniform(5.0, 8.0))
    schedule = ((-100.0, "red"), (t_green, "green"))
    b, road, light, cross, path = _signalised(rng, tl, int(rng.integers(1, 3)), s_stop, schedule)
    ego = simulate(
        path, X0_S + v0 * tl.times[0], v0, _light_plan(light, s_stop, v0, trigger, 0.7), tl
    )
    _cross_traffic(b, cross, int(rng.integers(1, 3)), -3.0, t_green - 3.0)
    b.oncoming(road, X0_S + 80, int(rng.integers(0, 3)))
    return Scenario(
        "red_light_stop",
        "Interections",
        b.build(),
        ego,
        (),
        f"{lanes_phrase(road)} approaching a signalised intersection",
    )


def red_light_wait(rng: np.random.Generator, tl: Timeline) -> Scenario:
    s_stop = X0_S
    # Green comes 2.8-3.3 s in, so the first frames wait and, 3 s before the ego moves off,
    # the following ones start: both within the first 2 s of frames.
    t_green = float(rng.uniform(2.8, 3.3))
    schedule = ((-100.0, "red"), (t_green, "green"))
    b, road, light, cross, path = _signalised(rng, tl, int(rng.integers(1, 3)), s_stop, schedule)
    v_target = float(rng.uniform(10.0, 13.0))
    ego = simulate(
        path,
        s_stop,
        0.0,
        _light_plan(light, s_stop, v_target, 1.5, float(rng.uniform(0.4, 0.7))),
        tl,
    )
    _cross_traffic(b, cross, int(rng.integers(1, 3)), -4.0, t_green - 3.0)
    return Scenario(
        "red_light_wait",
        "Interections",
        b.build(),
        ego,
        (),
        f"{lanes_phrase(road)}, stopped at a signalised intersection",
    )


def _turn_plan(s_turn: float, s_done: float, v0: float, v_turn: float) -> Callable[[], Plan]:
    def factory() -> Plan:
        def plan(_t: float, s: float, v: float) -> tuple[float, int]:
            if s < s_done:
                # Reach turning speed 8 m early: the speed controller lags its target.
                limit = float(np.sqrt(v_turn * v_turn + 2.0 * 1.3 * max(s_turn - 8.0 - s, 0.0)))
                target = min(v0, limit)
            else:
                target = v0
            return track_speed(v, target, 1.4, 2.5), 1

        return plan

    return factory


def _turn(rng: np.random.Generator, tl: Timeline, left: bool) -> Scenario:
    b = SceneBuilder(rng, tl, road_length(tl))
    lanes = int(rng.integers(1, 3))
    road = b.straight_road(lanes)
    cross_lanes = int(rng.integers(1, 3))
    lane = 0 if left else lanes - 1
    # Radii keep the turn inside the junction's chamfered box; clothoids keep steering smooth.
    if left:
        clothoid = 5.0
        radius = float(
            rng.uniform(
                7.5 if cross_lanes == 1 else 9.0,
                cross_lanes * LANE_WIDTH_M + 6.0 + 1.75 - clothoid / 2 - 0.5,
            )
        )
    else:
        clothoid = 3.0
        radius = float(rng.uniform(5.6, 5.9))
    k = (1.0 if left else -1.0) / radius
    arc = np.pi / 2 * radius - clothoid
    s_turn = X0_S + 40.0
    tail = road_length(tl)
    lane_y = road.lane_offset(lane)
    path = Path.from_curvature(
        ROAD_START_X,
        lane_y,
        0.0,
        [(s_turn, 0.0, 0.0), (clothoid, 0.0, k), (arc, k, k), (clothoid, k, 0.0), (tail, 0.0, 0.0)],
    )
    s_done = s_turn + 2 * clothoid + arc
    x_end = float(path.pose(s_done)[0])
    # The lane the ego turns into: inner northbound (left) or outer southbound (right) lane.
    x_cross = x_end - 0.5 * LANE_WIDTH_M if left else x_end + (cross_lanes - 0.5) * LANE_WIDTH_M
    junction, _ = b.intersection(road, x_cross - ROAD_START_X, cross_lanes)
    b.signal(road, junction, ((-100.0, "green"),))
    v0 = float(rng.uniform(9.0, 12.0))
    v_turn = float(min(np.sqrt(2.6 * radius), 5.5))
    t_turn = float(rng.uniform(0.6, 1.2))
    ego = place(path, _turn_plan(s_turn, s_done, v0, v_turn), v0, s_turn, t_turn, tl)
    t_done = time_at(ego, s_done, tl.times)
    if not left:
        b.oncoming(road, X0_S, int(rng.integers(1, 4)))
    side = "left" if left else "right"
    tag = Tag(f"turn_{side}", t_turn - 0.5, t_done + 0.5)
    route = (RouteIntent.GO_LEFT if left else RouteIntent.GO_RIGHT, t_done)
    return Scenario(
        f"turn_{side}",
        "Interections",
        b.build(),
        ego,
        (tag,),
        f"{lanes_phrase(road)} at a signalised intersection with a green light",
        route,
    )


def u_turn(rng: np.random.Generator, tl: Timeline) -> Scenario:
    b = SceneBuilder(rng, tl, road_length(tl) + 16.0 * tl.end_time)
    radius = float(rng.uniform(5.5, 6.5))
    clothoid = 4.0
    k = 1.0 / radius
    arc = np.pi * radius - clothoid
    s_turn = X0_S + 30.0
    x0 = ROAD_START_X - 16.0 * tl.end_time
    s_turn += ROAD_START_X - x0
    segments = [
        (s_turn, 0.0, 0.0),
        (clothoid, 0.0, k),
        (arc, k, k),
        (clothoid, k, 0.0),
        (s_turn + 100.0, 0.0, 0.0),
    ]
    probe = Path.from_curvature(x0, 0.0, 0.0, segments)
    s_done = s_turn + 2 * clothoid + arc
    shift = float(probe.pose(s_done)[1])
    # Land in the opposing outer lane: shift = median + 2 lane widths.
    median = shift - 2 * LANE_WIDTH_M
    road = b.straight_road(2, x0=x0, median=median)
    path = Path.from_curvature(x0, road.lane_offset(0), 0.0, segments)
    x_turn = float(path.pose(s_turn)[0])
    junction, _ = b.intersection(road, x_turn + 3.0 - x0, 2)
    b.signal(road, junction, ((-100.0, "green"),))
    v0 = float(rng.uniform(8.0, 10.0))
    t_turn = float(rng.uniform(0.6, 1.1))
    ego = place(path, _turn_plan(s_turn, s_done, v0, 4.0), v0, s_turn, t_turn, tl)
    t_done = time_at(ego, s_done, tl.times)
    tag = Tag("u_turn", t_turn - 0.5, t_done + 0.5)
    return Scenario(
        "u_turn",
        "Interections",
        b.build(),
        ego,
        (tag,),
        f"{lanes_phrase(road)} at an intersection with a median opening",
        (RouteIntent.GO_LEFT, t_done),
    )


def turn_left(rng: np.random.Generator, tl: Timeline) -> Scenario:
    return _turn(rng, tl, left=True)


def turn_right(rng: np.random.Generator, tl: Timeline) -> Scenario:
    return _turn(rng, tl, left=False)
