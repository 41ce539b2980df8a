"""Scripts on a straight or gently curved road: cruising, lane keeping, following, speed
changes and the hard brake for a cut-in.
"""

from __future__ import annotations

import numpy as np

from silog.synth.kinematics import (
    Timeline,
    Track,
    idm_accel,
    profile_track,
    simulate,
    track_speed,
)
from silog.synth.paths import Path, smoothstep_shift
from silog.synth.scenarios.base import (
    X0_S,
    Scenario,
    Tag,
    agent_at,
    constant_speed,
    cruise,
    lanes_phrase,
    road_length,
)
from silog.synth.scene_builder import ROAD_START_X, SceneBuilder
from silog.synth.world import (
    EGO_FRONT_M,
    Agent,
    Road,
)


def cruise_straight(rng: np.random.Generator, tl: Timeline) -> Scenario:
    b = SceneBuilder(rng, tl, road_length(tl))
    lanes = int(rng.integers(1, 3))
    road = b.straight_road(lanes, parking_right=bool(rng.random() < 0.4))
    if road.parking_right:
        b.parked_cars(road, X0_S - 80, X0_S + 18 * tl.end_time + 150)
    lane = int(rng.integers(lanes))
    path = b.lane_path(road, road.lane_offset(lane))
    v = float(rng.uniform(10.0, 15.0))
    ego = simulate(path, X0_S + v * tl.times[0], v, cruise(v), tl)
    b.oncoming(road, X0_S, int(rng.integers(2, 6)))
    if lanes == 2:
        other = b.lane_path(road, road.lane_offset(1 - lane))
        v_other = v + float(rng.uniform(-0.8, 0.8))
        s_other = X0_S + float(rng.uniform(-15, 40)) + v_other * tl.times[0]
        b.agent("car", profile_track(other, s_other, constant_speed(v_other, tl), tl), "adjacent")
    return Scenario("cruise_straight", "Others", b.build(), ego, (), lanes_phrase(road))


def curve_keep(rng: np.random.Generator, tl: Timeline) -> Scenario:
    b = SceneBuilder(rng, tl, road_length(tl))
    v = float(rng.uniform(10.0, 13.0))
    radius = float(rng.uniform(max(600.0, 46.0 * v), 900.0))
    bend = 1.0 if rng.random() < 0.5 else -1.0
    length = road_length(tl)
    center = Path.from_curvature(
        ROAD_START_X,
        0.0,
        0.0,
        [
            (180.0, 0.0, 0.0),
            (60.0, 0.0, bend / radius),
            (length - 240.0, bend / radius, bend / radius),
        ],
    )
    lanes = int(rng.integers(1, 3))
    road = b.road(Road(center, lanes))
    path = center.offset(road.lane_offset(lanes - 1))
    s_start = 260.0
    ego = simulate(path, s_start, v, cruise(v), tl)
    b.oncoming(road, s_start + 4 * v, int(rng.integers(2, 5)))
    side = "left" if bend > 0 else "right"
    tags = (Tag("curve", tl.times[0], tl.end_time),)
    return Scenario(
        "curve_keep",
        "Single-Lane Maneuvers",
        b.build(),
        ego,
        tags,
        f"{lanes_phrase(road)} that bends gently to the {side}",
    )


def _following(
    rng: np.random.Generator, tl: Timeline, cyclist: bool
) -> tuple[SceneBuilder, Road, Track, Agent]:
    b = SceneBuilder(rng, tl, road_length(tl))
    lanes = 1 if cyclist else int(rng.integers(1, 3))
    road = b.straight_road(lanes, parking_right=cyclist and bool(rng.random() < 0.5))
    lane = lanes - 1
    path = b.lane_path(road, road.lane_offset(lane))
    t0 = float(tl.times[0])
    if cyclist:
        v_lead = float(rng.uniform(4.5, 6.0))
        knots = [(t0, v_lead), (tl.end_time, v_lead)]
        lead_path = b.lane_path(road, road.lane_offset(lane) - 0.7)
        kind, length = "cyclist", 1.8
    else:
        v_lead = float(rng.uniform(8.0, 11.0))
        knots = [(t0, v_lead)]
        t = 0.5
        while t + 2.5 < tl.end_time:
            v_lead = float(np.clip(v_lead + rng.uniform(-2.0, 2.0), 6.0, 13.0))
            knots.append((t + float(rng.uniform(1.5, 2.5)), v_lead))
            t += float(rng.uniform(3.5, 5.0))
        knots.append((tl.end_time, v_lead))
        lead_path = path
        kind, length = ("suv" if rng.random() < 0.3 else "car"), 4.6
    v0 = knots[0][1]
    gap0 = 2.5 + 1.4 * v0 + float(rng.uniform(0.0, 3.0))
    s_ego0 = X0_S + v0 * t0
    lead = b.agent(
        kind, profile_track(lead_path, s_ego0 + EGO_FRONT_M + gap0 + length / 2, knots, tl), "lead"
    )
    desired = v0 + 4.0

    def plan(t: float, s: float, v: float) -> tuple[float, int]:
        lx, _, lv = agent_at(lead, t, tl)
        ex = float(path.pose(s)[0])
        gap = lx - lead.length / 2 - (ex + EGO_FRONT_M)
        return max(idm_accel(v, gap, lv, desired), -6.0), 1

    ego = simulate(path, s_ego0, v0, plan, tl)
    b.oncoming(road, X0_S, int(rng.integers(3, 7)), spacing=(30, 60) if cyclist else (45, 80))
    if road.parking_right:
        b.parked_cars(road, X0_S - 60, X0_S + 14 * tl.end_time + 120)
    return b, road, ego, lead


def follow_lead(rng: np.random.Generator, tl: Timeline) -> Scenario:
    b, road, ego, _ = _following(rng, tl, cyclist=False)
    return Scenario(
        "follow_lead",
        "Single-Lane Maneuvers",
        b.build(),
        ego,
        (),
        f"{lanes_phrase(road)} in moderate traffic",
    )


def follow_cyclist(rng: np.random.Generator, tl: Timeline) -> Scenario:
    b, road, ego, _ = _following(rng, tl, cyclist=True)
    return Scenario(
        "follow_cyclist",
        "Cyclist",
        b.build(),
        ego,
        (),
        f"{lanes_phrase(road)} with steady oncoming traffic",
    )


def accelerate_open(rng: np.random.Generator, tl: Timeline) -> Scenario:
    b = SceneBuilder(rng, tl, road_length(tl))
    road = b.straight_road(int(rng.integers(1, 3)))
    path = b.lane_path(road, road.lane_offset(road.lanes - 1))
    v0 = float(rng.uniform(3.0, 5.0))
    v1 = float(rng.uniform(12.5, 15.0))
    accel = float(rng.uniform(1.5, 2.0))
    t_go = float(rng.uniform(-0.8, -0.3))

    def plan(t: float, _s: float, v: float) -> tuple[float, int]:
        return track_speed(v, v0 if t < t_go else v1, accel, 2.0), 1

    ego = simulate(path, X0_S + v0 * tl.times[0], v0, plan, tl)
    b.roadside_sign(road, X0_S + v0 * t_go + 2.0, (236, 236, 230), "END SCHOOL ZONE")
    b.oncoming(road, X0_S, int(rng.integers(1, 4)))
    return Scenario(
        "accelerate_open",
        "Others",
        b.build(),
        ego,
        (),
        f"{lanes_phrase(road)} leaving a school zone onto an open stretch",
    )


def decelerate_zone(rng: np.random.Generator, tl: Timeline) -> Scenario:
    b = SceneBuilder(rng, tl, road_length(tl))
    road = b.straight_road(int(rng.integers(1, 3)))
    path = b.lane_path(road, road.lane_offset(road.lanes - 1))
    v0 = float(rng.uniform(13.0, 15.0))
    v1 = float(rng.uniform(6.5, 8.5))
    decel = float(rng.uniform(1.2, 1.6))
    t_slow = float(rng.uniform(-1.2, -0.6))

    def plan(t: float, _s: float, v: float) -> tuple[float, int]:
        return track_speed(v, v0 if t < t_slow else v1, 1.5, decel), 1

    ego = simulate(path, X0_S + v0 * tl.times[0], v0, plan, tl)
    s_zone = X0_S + v0 * t_slow + (v0 * v0 - v1 * v1) / (2 * decel)
    b.roadside_sign(road, s_zone, (236, 214, 40), "SCHOOL ZONE 25")
    t0 = float(tl.times[0])
    for k in range(int(rng.integers(2, 5))):
        lateral = road.outer_right - float(rng.uniform(0.8, 2.4))
        forward = rng.random() < 0.5
        walk = b.lane_path(road, lateral, reverse=not forward)
        s_mid, _ = walk.project(*road.center.point(s_zone + 8.0 + 9.0 * k, lateral))
        speed = float(rng.uniform(0.9, 1.4))
        b.agent(
            "pedestrian",
            profile_track(walk, s_mid + speed * t0, constant_speed(speed, tl), tl),
            "sidewalk",
        )
    b.oncoming(road, X0_S, int(rng.integers(1, 4)))
    return Scenario(
        "decelerate_zone",
        "Others",
        b.build(),
        ego,
        (),
        f"{lanes_phrase(road)} entering a school zone",
    )


def cut_in_brake(rng: np.random.Generator, tl: Timeline) -> Scenario:
    b = SceneBuilder(rng, tl, road_length(tl))
    road = b.straight_road(2)
    ego_lane = int(rng.integers(2))
    path = b.lane_path(road, road.lane_offset(ego_lane))
    v = float(rng.uniform(12.0, 14.0))
    t0 = float(tl.times[0])
    t_cut = float(rng.uniform(0.0, 0.4))
    v_cut = v - float(rng.uniform(0.5, 1.5))
    v_slow = float(rng.uniform(5.0, 7.0))
    t_brake = t_cut + 1.0
    knots = [
        (t0, v_cut),
        (t_brake, v_cut),
        (t_brake + (v_cut - v_slow) / 2.6, v_slow),
        (tl.end_time, v_slow),
    ]
    lead_gap = float(rng.uniform(5.0, 8.0))
    s_cut_zero = X0_S + EGO_FRONT_M + lead_gap + 2.3
    own = b.lane_path(road, road.lane_offset(1 - ego_lane))
    probe = profile_track(own, s_cut_zero + v_cut * t0, knots, tl)
    s_at_cut = float(probe.s[tl.step_at(t_cut)])
    shift = road.lane_offset(ego_lane) - road.lane_offset(1 - ego_lane)
    cut_path = own.shifted(smoothstep_shift(s_at_cut, v_cut * 2.4, shift))
    cutter = b.agent("car", profile_track(cut_path, s_cut_zero + v_cut * t0, knots, tl), "cut_in")
    ego_y = road.lane_offset(ego_lane)

    def plan(t: float, s: float, v_now: float) -> tuple[float, int]:
        a = track_speed(v_now, v)
        cx, cy, cv = agent_at(cutter, t, tl)
        if abs(cy - ego_y) < 2.3:
            gap = cx - 2.25 - (float(path.pose(s)[0]) + EGO_FRONT_M)
            a = min(a, max(idm_accel(v_now, gap, cv, v, headway_s=1.2), -6.0))
        return a, 1

    ego = simulate(path, X0_S + v * t0, v, plan, tl)
    b.oncoming(road, X0_S, int(rng.integers(1, 4)))
    return Scenario(
        "cut_in_brake", "Cut_ins", b.build(), ego, (), f"{lanes_phrase(road)} in dense traffic"
    )
