"""Scene facts at one frame, in the ego's frame: what is where, how far, how fast.

These are the ground truth behind the chain of thought and the VQA answers, and they go into
the ground-truth file as ``scene``. Positions are relative to the ego's rear axle (x forward,
y left); distances ahead are from the ego's front bumper.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from silog.synth.cameras import Camera
from silog.synth.kinematics import Track
from silog.synth.world import EGO_FRONT_M, Agent, Prop, World, point_in_polygon

VEHICLE_KINDS = frozenset({"car", "suv", "van", "truck", "bus", "ambulance"})
STALLED = "stalled_vehicle"  # a vehicle standing in the lane with its hazard lights on
OBSTACLE_KINDS = frozenset({"debris", "cone", "barrier", "parked_truck", STALLED})
SEE_VEHICLES_M = 60.0
SEE_PEOPLE_M = 40.0
LEAD_RANGE_M = 60.0
FOLLOW_RANGE_M = 40.0
LANE_HALF_M = 1.8


@dataclass(frozen=True)
class Thing:
    kind: str
    x: float  # ego frame, centre
    y: float
    heading: float  # relative to the ego's heading
    speed: float
    length: float
    width: float
    height: float
    role: str = ""

    @property
    def ahead_m(self) -> float:
        """Gap from the ego's front bumper to the thing's near end."""
        return self.x - EGO_FRONT_M - self.length / 2

    @property
    def side(self) -> str:
        if abs(self.y) < LANE_HALF_M:
            return "in the ego lane"
        return "to the left" if self.y > 0 else "to the right"

    @property
    def oncoming(self) -> bool:
        return np.cos(self.heading) < -0.5


@dataclass(frozen=True)
class SceneFacts:
    ego_speed: float
    ego_accel: float
    lanes_per_direction: int
    light: dict[str, object] | None
    intersection_m: float | None
    crosswalk_m: float | None
    lead: Thing | None
    vehicles: tuple[Thing, ...]  # moving road users with wheels, cyclists included
    parked: tuple[Thing, ...]
    pedestrians: tuple[Thing, ...]
    crossing: tuple[Thing, ...]  # pedestrians on a crosswalk or the carriageway
    obstacle: Thing | None
    cones: int
    special: Thing | None
    signs: tuple[str, ...]
    route: str
    occlusion: dict[str, float]  # fraction of the FRONT view of the named target that is hidden

    @property
    def lead_close(self) -> bool:
        return self.lead is not None and self.lead.ahead_m < FOLLOW_RANGE_M

    def to_json(self) -> dict[str, object]:
        def r(value: float) -> float:
            return round(float(value), 2)

        return {
            "ego_speed_mps": r(self.ego_speed),
            "lanes_per_direction": self.lanes_per_direction,
            "route": self.route,
            "traffic_light": self.light,
            "intersection_ahead_m": None if self.intersection_m is None else r(self.intersection_m),
            "crosswalk_ahead_m": None if self.crosswalk_m is None else r(self.crosswalk_m),
            "lead_vehicle": None
            if self.lead is None
            else {
                "kind": self.lead.kind,
                "distance_m": r(self.lead.ahead_m),
                "speed_mps": r(self.lead.speed),
            },
            "n_vehicles": len(self.vehicles),
            "n_parked_vehicles": len(self.parked),
            "n_pedestrians": len(self.pedestrians),
            "n_pedestrians_crossing": len(self.crossing),
            "obstacle": None
            if self.obstacle is None
            else {
                "kind": self.obstacle.kind if self.cones == 0 else "cones",
                "distance_m": r(self.obstacle.ahead_m),
                "lateral_m": r(self.obstacle.y),
            },
            "special_vehicle": None
            if self.special is None
            else {
                "kind": self.special.kind,
                "position": _position(self.special),
                "distance_m": r(np.hypot(self.special.x, self.special.y)),
            },
        }


def _position(thing: Thing) -> str:
    if thing.x > EGO_FRONT_M:
        return "ahead"
    if thing.x < -1.0:
        return "behind"
    return "alongside"


class FactFinder:
    """Computes :class:`SceneFacts` frame after frame for one scene."""

    def __init__(self, world: World, front: Camera) -> None:
        self.world = world
        self.front = front
        self._props = [p for p in world.props if p.kind != "building"]
        self._prop_xy = np.array([(p.x, p.y) for p in self._props]).reshape(-1, 2)

    def at(self, ego: Track, step: int, t: float, route: str) -> SceneFacts:
        world = self.world
        ex, ey, eh = ego.pose(step)
        near = np.hypot(self._prop_xy[:, 0] - ex, self._prop_xy[:, 1] - ey) < 90.0
        statics = [
            _prop_thing(p, ego, step) for p, keep in zip(self._props, near, strict=True) if keep
        ]
        agents = [_agent_thing(a, ego, step) for a in world.agents]
        # A stalled vehicle is an obstacle in the lane, not traffic to follow.
        stalled = [dataclasses.replace(a, kind=STALLED) for a in agents if a.role == "stalled"]
        agents = [a for a in agents if a.role != "stalled"]
        vehicles = tuple(
            a
            for a in agents
            if a.kind in VEHICLE_KINDS | {"cyclist"} and np.hypot(a.x, a.y) < SEE_VEHICLES_M
        )
        parked = tuple(
            p
            for p in statics
            if p.kind in ("parked_car", "parked_truck") and np.hypot(p.x, p.y) < SEE_VEHICLES_M
        )
        pedestrians = tuple(
            a for a in agents if a.kind == "pedestrian" and np.hypot(a.x, a.y) < SEE_PEOPLE_M
        )
        crossing = tuple(p for p in pedestrians if _on_carriageway(world, p, ego, step))
        lead = min(
            (
                v
                for v in (*vehicles, *parked)
                if 0.0 < v.ahead_m < LEAD_RANGE_M and abs(v.y) < LANE_HALF_M and not v.oncoming
            ),
            key=lambda v: v.ahead_m,
            default=None,
        )
        obstacles = [
            p
            for p in (*statics, *stalled)
            if p.kind in OBSTACLE_KINDS and -2.0 < p.ahead_m < LEAD_RANGE_M and abs(p.y) < 2.6
        ]
        obstacle = min(obstacles, key=lambda p: p.ahead_m, default=None)
        special = next(
            (a for a in agents if a.kind == "ambulance" and np.hypot(a.x, a.y) < 90.0), None
        )
        light, housing = _light(world, ego, step, t)
        blockers = [
            b
            for b in (*agents, *statics, *stalled)
            if b.kind != "tree" and 0.5 < b.x < 90.0 and abs(b.y) < b.x + 5.0
        ]
        targets = {
            "lead": lead,
            "obstacle": obstacle,
            "pedestrian": crossing[0] if crossing else None,
            "traffic_light": housing,
        }
        occlusion = {
            name: _hidden_fraction(self.front, target, blockers)
            for name, target in targets.items()
            if target is not None
        }
        return SceneFacts(
            ego_speed=abs(float(ego.v[step])),
            ego_accel=float(ego.a[step]) * (1.0 if ego.v[step] >= 0 else -1.0),
            lanes_per_direction=_lanes(world, ex, ey, eh),
            light=light,
            intersection_m=_nearest_ahead(
                [(j.x, j.y) for j in world.intersections], ego, step, 100.0
            ),
            crosswalk_m=_nearest_ahead(
                [tuple(c.corners.mean(axis=0)) for c in world.crosswalks], ego, step, 60.0
            ),
            lead=lead,
            vehicles=vehicles,
            parked=parked,
            pedestrians=pedestrians,
            crossing=crossing,
            obstacle=obstacle,
            cones=sum(1 for p in obstacles if p.kind == "cone"),
            special=special,
            signs=tuple(
                p.role
                for p in statics
                if p.kind == "sign" and 0.0 < p.ahead_m < 70.0 and abs(p.y) < 12.0
            ),
            route=route,
            occlusion=occlusion,
        )


def _agent_thing(agent: Agent, ego: Track, step: int) -> Thing:
    x, y, heading = agent.track.pose(step)
    local = ego.to_local(step, np.array([x, y]))
    return Thing(
        agent.kind,
        float(local[0]),
        float(local[1]),
        heading - float(ego.heading[step]),
        abs(float(agent.track.v[step])),
        agent.length,
        agent.width,
        agent.height,
        agent.role,
    )


def _prop_thing(prop: Prop, ego: Track, step: int) -> Thing:
    local = ego.to_local(step, np.array([prop.x, prop.y]))
    return Thing(
        prop.kind,
        float(local[0]),
        float(local[1]),
        prop.heading - float(ego.heading[step]),
        0.0,
        prop.length,
        prop.width,
        prop.height,
        prop.label,
    )


def _on_carriageway(world: World, person: Thing, ego: Track, step: int) -> bool:
    x, y, heading = ego.pose(step)
    wx = x + person.x * np.cos(heading) - person.y * np.sin(heading)
    wy = y + person.x * np.sin(heading) + person.y * np.cos(heading)
    if any(point_in_polygon(wx, wy, c.corners) for c in world.crosswalks):
        return True
    for road in world.roads:
        s, lateral = road.center.project(wx, wy)
        if road.center.s[0] < s < road.center.s[-1] and road.outer_right < lateral < road.left_edge:
            return True
    return False


def _nearest_ahead(
    points: list[tuple[float, float]], ego: Track, step: int, limit: float
) -> float | None:
    best = None
    for point in points:
        local = ego.to_local(step, np.array(point, dtype=np.float64))
        ahead = float(local[0]) - EGO_FRONT_M
        if 0.0 < ahead < limit and abs(float(local[1])) < 15.0 and (best is None or ahead < best):
            best = ahead
    return best


def _lanes(world: World, x: float, y: float, heading: float) -> int:
    """Lanes per direction of the road the ego is on (the nearest aligned one)."""
    best, lanes = np.inf, 1
    for road in world.roads:
        s, lateral = road.center.project(x, y)
        _, _, road_heading = road.center.pose(s)
        if abs(np.cos(float(road_heading) - heading)) > 0.7 and abs(lateral) < best:
            best, lanes = abs(lateral), road.lanes
    return lanes


def _light(
    world: World, ego: Track, step: int, t: float
) -> tuple[dict[str, object] | None, Thing | None]:
    """The light governing the ego's approach, while its stop line is still ahead."""
    heading = float(ego.heading[step])
    for light in world.lights:
        if np.cos(light.facing - (heading + np.pi)) < 0.9:
            continue
        stop = ego.to_local(step, np.array([light.stop_x, light.stop_y]))
        ahead = float(stop[0]) - EGO_FRONT_M
        if -1.0 < ahead < 80.0 and abs(float(stop[1])) < 8.0:
            change = light.next_change(t)
            local = ego.to_local(step, np.array([light.x, light.y]))
            housing = Thing(
                "traffic_light", float(local[0]), float(local[1]), 0.0, 0.0, 0.4, 0.55, 1.5
            )
            return {
                "state": light.state(t),
                "distance_m": round(max(ahead, 0.0), 2),
                "changes_in_s": None if change is None else round(change[0] - t, 1),
            }, housing
    return None, None


def _corners(thing: Thing, z0: float = 0.0) -> np.ndarray:
    c, s = np.cos(thing.heading), np.sin(thing.heading)
    hl, hw = thing.length / 2, thing.width / 2
    corners = []
    for dx, dy in ((-hl, -hw), (hl, -hw), (hl, hw), (-hl, hw)):
        for z in (z0, z0 + thing.height):
            corners.append((thing.x + dx * c - dy * s, thing.y + dx * s + dy * c, z))
    return np.array(corners)


def _image_box(camera: Camera, thing: Thing) -> tuple[np.ndarray, float] | None:
    z0 = 4.65 if thing.kind == "traffic_light" else 0.0  # the housing hangs from the mast arm
    cam = camera.to_camera(_corners(thing, z0))
    if np.any(cam[:, 0] <= 0.3):
        return None
    uv = camera.project(cam)
    return np.array([uv[:, 0].min(), uv[:, 1].min(), uv[:, 0].max(), uv[:, 1].max()]), float(
        cam[:, 0].mean()
    )


def _hidden_fraction(camera: Camera, target: Thing, blockers: list[Thing]) -> float:
    """Share of the target's image box covered by nearer objects' boxes (5 x 5 samples)."""
    placed = _image_box(camera, target)
    if placed is None:
        return 1.0
    box, depth = placed
    width, height = camera.size
    if box[2] < 0 or box[0] > width or box[3] < 0 or box[1] > height:
        return 1.0
    us = np.linspace(box[0], box[2], 5)
    vs = np.linspace(box[1], box[3], 5)
    grid = np.array([(u, v) for u in us for v in vs])
    hidden = np.zeros(len(grid), dtype=bool)
    for other in blockers:
        if other is target or other.x >= target.x:
            continue
        placed_other = _image_box(camera, other)
        if placed_other is None or placed_other[1] >= depth:
            continue
        ob = placed_other[0]
        hidden |= (
            (grid[:, 0] >= ob[0])
            & (grid[:, 0] <= ob[2])
            & (grid[:, 1] >= ob[1])
            & (grid[:, 1] <= ob[3])
        )
    return float(hidden.mean())
