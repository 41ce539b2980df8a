"""A toolkit the scenario scripts share: streets, intersections, crossings, lights and traffic.

The main road runs along +x with its centre line on y = 0; the ego drives on it in the +x
direction. Geometry is registered here and frozen into a :class:`World` by :meth:`build`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from silog.synth import props
from silog.synth.kinematics import Timeline, Track, profile_track
from silog.synth.paths import Path
from silog.synth.world import (
    LANE_WIDTH_M,
    SIDEWALK_M,
    Agent,
    Crosswalk,
    Intersection,
    Palette,
    Prop,
    Road,
    TrafficLight,
    World,
    rectangle,
)

ROAD_START_X = -300.0
CHAMFER_M = 6.0
LIGHT_Z = 5.4


def palette(rng: np.random.Generator) -> Palette:
    """Weather and surface colours of one sequence (never saturated red: red means a lamp)."""
    skies = (
        ((92, 140, 210), (190, 214, 236)),
        ((120, 160, 205), (214, 226, 236)),
        ((150, 158, 168), (205, 208, 212)),
        ((70, 110, 180), (170, 196, 226)),
        ((170, 180, 196), (226, 222, 214)),
    )
    sky_top, sky_horizon = skies[int(rng.integers(len(skies)))]
    terrains = ((86, 118, 66), (120, 128, 84), (132, 124, 104), (104, 108, 100))
    grey = int(rng.integers(58, 92))
    paving = int(rng.integers(150, 176))
    return Palette(
        sky_top=sky_top,
        sky_horizon=sky_horizon,
        terrain=terrains[int(rng.integers(len(terrains)))],
        asphalt=(grey, grey + 2, grey + 6),
        sidewalk=(paving, paving, paving),
        marking=(234, 234, 228),
        centre_line=(226, 186, 52),
    )


@dataclasses.dataclass
class _RoadSpec:
    road: Road
    gaps: list[tuple[float, float]]


class SceneBuilder:
    def __init__(self, rng: np.random.Generator, timeline: Timeline, length: float) -> None:
        self.rng = rng
        self.timeline = timeline
        self.length = length  # of the main road, from ROAD_START_X
        self.palette = palette(rng)
        self._roads: list[_RoadSpec] = []
        self.intersections: list[Intersection] = []
        self.crosswalks: list[Crosswalk] = []
        self.lights: list[TrafficLight] = []
        self.props: list[Prop] = []
        self.stop_lines: list[np.ndarray] = []
        self.agents: list[Agent] = []

    # ----------------------------------------------------------------------------- roads
    def road(self, road: Road) -> Road:
        """Register a road; it gets sidewalks, buildings and trees, and junction gaps."""
        self._roads.append(_RoadSpec(road, []))
        return road

    def straight_road(
        self,
        lanes: int,
        x0: float = ROAD_START_X,
        median: float = 0.0,
        parking_right: bool = False,
        ramp_end_s: float | None = None,
    ) -> Road:
        """The main road along +x, from ``x0`` to the builder's length."""
        center = Path.straight(x0, 0.0, 0.0, self.length - (x0 - ROAD_START_X))
        return self.road(Road(center, lanes, median, parking_right, ramp_end_s))

    def _spec(self, road: Road) -> _RoadSpec:
        return next(spec for spec in self._roads if spec.road is road)

    def intersection(self, road: Road, s: float, cross_lanes: int) -> tuple[Intersection, Road]:
        """A perpendicular crossing road at arc length ``s`` of ``road``, with zebra crossings."""
        x, y, heading = (float(v) for v in road.center.pose(s))
        half_main = max(road.left_edge, -road.outer_right)
        half_cross = cross_lanes * LANE_WIDTH_M
        cross_len = 2 * self.length
        cross_heading = heading + np.pi / 2
        start = (
            x - np.cos(cross_heading) * cross_len / 2,
            y - np.sin(cross_heading) * cross_len / 2,
        )
        cross = Road(Path.straight(start[0], start[1], cross_heading, cross_len), cross_lanes)
        self.road(cross)
        reach_main = half_cross + CHAMFER_M
        reach_cross = half_main + CHAMFER_M
        self._spec(road).gaps.append((s - reach_main, s + reach_main))
        self._spec(cross).gaps.append((cross_len / 2 - reach_cross, cross_len / 2 + reach_cross))
        junction = Intersection(x, y, heading, half_main, half_cross, CHAMFER_M)
        self.intersections.append(junction)
        for r, at, reach in ((road, s, reach_main), (cross, cross_len / 2, reach_cross)):
            for side in (-1, 1):
                self.crosswalk(r, at + side * (reach - 1.9))
        return junction, cross

    def crosswalk(self, road: Road, s: float, width: float = 3.2) -> Crosswalk:
        heading = float(road.center.pose(s)[2])
        lateral = (road.left_edge + road.right_edge) / 2
        cx, cy = road.center.point(s, lateral)
        corners = rectangle(cx, cy, heading, width, road.left_edge - road.right_edge)
        crosswalk = Crosswalk(corners, heading)
        self.crosswalks.append(crosswalk)
        return crosswalk

    def stop_line(self, road: Road, s: float) -> tuple[float, float]:
        """Paint a stop line across the approach lanes at ``s``; returns its middle."""
        _, _, heading = road.center.pose(s)
        inner, outer = -road.median / 2, -(road.median / 2 + road.lanes * LANE_WIDTH_M)
        x, y = road.center.point(s, (inner + outer) / 2)
        self.stop_lines.append(rectangle(x, y, float(heading), 0.45, inner - outer))
        return x, y

    def signal(
        self,
        road: Road,
        junction: Intersection,
        schedule: tuple[tuple[float, str], ...],
        scale: float = 1.0,
    ) -> TrafficLight:
        """The mast-arm light over the approach lanes at the far side, and its stop line.

        ``scale`` enlarges the heads (hung higher, so they keep their clearance)."""
        s_center, _ = road.center.project(junction.x, junction.y)
        reach = junction.half_cross + junction.chamfer
        _, _, heading = road.center.pose(s_center)
        z = LIGHT_Z + 0.75 * (scale - 1.0)
        approach_mid = -(road.median / 2 + road.lanes * LANE_WIDTH_M / 2)
        lx, ly = road.center.point(s_center + reach + 1.0, approach_mid)
        px, py = road.center.point(s_center + reach + 1.0, road.outer_right - 0.8)
        sx, sy = self.stop_line(road, s_center - reach - 0.6)
        light = TrafficLight(lx, ly, z, float(heading) + np.pi, px, py, sx, sy, schedule, scale)
        self.lights.append(light)
        # The opposing approach's light: seen from behind, it tells the junction is signalised.
        ox, oy = road.center.point(s_center - reach - 1.0, -approach_mid)
        qx, qy = road.center.point(s_center - reach - 1.0, road.left_edge + 0.8)
        tx, ty = road.center.point(s_center + reach + 0.6, -approach_mid)
        self.lights.append(TrafficLight(ox, oy, z, float(heading), qx, qy, tx, ty, schedule, scale))
        return light

    def near_signal(
        self,
        road: Road,
        s: float,
        governs: TrafficLight,
        scale: float,
    ) -> TrafficLight:
        """A second head for the approach ``governs`` controls, on a mast arm from the right kerb
        over the approach lanes at arc length ``s`` (just past the stop line), with its
        schedule and stop line: close enough to read from where the ego has to decide."""
        _, _, heading = road.center.pose(s)
        approach_mid = -(road.median / 2 + road.lanes * LANE_WIDTH_M / 2)
        lx, ly = road.center.point(s, approach_mid)
        px, py = road.center.point(s, road.outer_right - 0.8)
        z = LIGHT_Z + 0.75 * (scale - 1.0)
        light = TrafficLight(
            lx,
            ly,
            z,
            float(heading) + np.pi,
            px,
            py,
            governs.stop_x,
            governs.stop_y,
            governs.schedule,
            scale,
        )
        self.lights.append(light)
        return light

    # ----------------------------------------------------------------------------- props
    def prop(self, prop: Prop) -> Prop:
        self.props.append(prop)
        return prop

    def roadside_sign(self, road: Road, s: float, color: tuple[int, int, int], label: str) -> Prop:
        x, y = road.center.point(s, road.outer_right - 1.2)
        _, _, heading = road.center.pose(s)
        return self.prop(props.sign(x, y, float(heading) + np.pi, color, label))

    def parked_cars(
        self, road: Road, s0: float, s1: float, skip: tuple[float, float] | None = None
    ) -> None:
        """Cars along the parking lane over [s0, s1], leaving ``skip`` free."""
        lateral = road.right_edge + 1.2
        s = s0
        while s < s1:
            kind = (
                "van" if self.rng.random() < 0.15 else ("suv" if self.rng.random() < 0.3 else "car")
            )
            length = props.VEHICLE_SIZES[kind][0]
            centre = s + length / 2
            if (
                skip is None or not skip[0] - length / 2 < centre < skip[1] + length / 2
            ) and self.rng.random() < 0.85:
                x, y = road.center.point(centre, lateral)
                _, _, heading = road.center.pose(centre)
                self.prop(
                    props.parked_vehicle(
                        x, y, float(heading), kind, props.pick(self.rng, props.CAR_COLORS)
                    )
                )
            s += length + float(self.rng.uniform(1.2, 3.0))

    def _scenery(self, road: Road, gaps: list[tuple[float, float]]) -> None:
        """Buildings set back from both sidewalks and trees on them, away from junctions."""
        rng = self.rng
        path = road.center
        for side in (1, -1):
            edge = road.left_edge if side > 0 else road.outer_right
            s = float(path.s[0]) + float(rng.uniform(0, 20))
            while s < path.s[-1]:
                length = float(rng.uniform(10, 26))
                if not any(a - length < s < b + length for a, b in gaps):
                    depth = float(rng.uniform(8, 16))
                    setback = SIDEWALK_M + float(rng.uniform(1.5, 7.0)) + depth / 2
                    x, y = path.point(s, edge + side * setback)
                    _, _, heading = path.pose(s)
                    height = float(rng.choice([6.0, 9.0, 12.0, 16.0, 24.0])) + float(
                        rng.uniform(0, 3)
                    )
                    self.prop(
                        props.building(
                            x,
                            y,
                            float(heading),
                            length,
                            depth,
                            height,
                            props.pick(rng, props.FACADES),
                        )
                    )
                    if rng.random() < 0.5 and not any(a - 6 < s < b + 6 for a, b in gaps):
                        tx, ty = path.point(s + length / 2 + 2, edge + side * 2.1)
                        self.prop(props.tree(tx, ty, rng))
                s += length + float(rng.uniform(2, 14))

    # ----------------------------------------------------------------------------- traffic
    def agent(
        self,
        kind: str,
        track: Track,
        role: str = "",
        color: tuple[int, int, int] | None = None,
        *,
        hazard: bool = False,
        lamp_scale: float = 1.0,
    ) -> Agent:
        rng = self.rng
        if kind == "pedestrian":
            size = (0.5, 0.5, float(rng.uniform(1.55, 1.9)))
            color = color or props.pick(rng, props.SHIRTS)
        elif kind == "cyclist":
            size = (1.8, 0.6, 1.75)
            color = color or props.pick(rng, props.SHIRTS)
        elif kind == "stroller":  # pushed by a pedestrian just behind it
            size = (0.85, 0.55, 1.05)
            color = color or props.pick(rng, props.SHIRTS)
        else:
            size = props.VEHICLE_SIZES[kind]
            color = color or props.pick(rng, props.CAR_COLORS)
        agent = Agent(kind, *size, color, track, role, hazard, lamp_scale)
        self.agents.append(agent)
        return agent

    def lane_path(self, road: Road, lateral: float, reverse: bool = False) -> Path:
        path = road.center.offset(lateral)
        if not reverse:
            return path
        return Path(
            path.s,
            path.x[::-1].copy(),
            path.y[::-1].copy(),
            path.heading[::-1] + np.pi,
            -path.curvature[::-1],
        )

    def oncoming(
        self, road: Road, s_at_zero: float, count: int, spacing: tuple[float, float] = (45, 80)
    ) -> None:
        """Cars in the opposing lanes, from 25 m ahead of road position ``s_at_zero`` at t = 0."""
        if road.lanes == 0:
            return
        rng = self.rng
        lane_paths = [
            self.lane_path(road, road.opposing_offset(k), reverse=True) for k in range(road.lanes)
        ]
        t0, t1 = float(self.timeline.times[0]), self.timeline.end_time
        s_center = s_at_zero + 25.0
        # One speed per lane: spaced cars never catch up with each other.
        speeds = [float(rng.uniform(9.0, 14.0)) for _ in lane_paths]
        for _ in range(count):
            lane = int(rng.integers(road.lanes))
            path = lane_paths[lane]
            v = speeds[lane]
            s_on_path, _ = path.project(*road.center.point(s_center, road.opposing_offset(lane)))
            kind = "bus" if rng.random() < 0.08 else ("truck" if rng.random() < 0.1 else "car")
            self.agent(
                kind,
                profile_track(path, s_on_path + v * t0, [(t0, v), (t1, v)], self.timeline),
                "oncoming",
            )
            s_center += float(rng.uniform(*spacing))

    def build(self) -> World:
        roads = []
        for spec in self._roads:
            road = dataclasses.replace(spec.road, gaps=tuple(sorted(spec.gaps)))
            self._scenery(road, spec.gaps)
            roads.append(road)
        return World(
            palette=self.palette,
            roads=tuple(roads),
            intersections=tuple(self.intersections),
            crosswalks=tuple(self.crosswalks),
            lights=tuple(self.lights),
            props=tuple(self.props),
            stop_lines=tuple(self.stop_lines),
            agents=tuple(self.agents),
        )
