"""What a synthetic scene contains: roads, intersections, crosswalks, lights, props and agents.

Everything is in one planar world frame (metres, z up). These are semantic records: the scene
facts read them as they are, and :mod:`silog.synth.meshes` turns them into coloured polygons.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from silog.synth.kinematics import Track
from silog.synth.paths import Path

Color = tuple[int, int, int]

LANE_WIDTH_M = 3.5
PARKING_LANE_M = 2.4
SIDEWALK_M = 3.0
EGO_LENGTH_M = 4.9
EGO_WIDTH_M = 1.95
EGO_REAR_OVERHANG_M = 1.0  # rear bumper behind the rear axle, the ego's reference point
EGO_FRONT_M = EGO_LENGTH_M - EGO_REAR_OVERHANG_M


@dataclass(frozen=True, eq=False)
class Road:
    """A road along ``center``; traffic in the path's direction keeps to the right (y < 0)."""

    center: Path
    lanes: int = 1  # per direction
    median: float = 0.0
    parking_right: bool = False
    # Extra right lane (on-ramp) that ends at ramp_end_s, then tapers over RAMP_TAPER_M.
    ramp_end_s: float | None = None
    # Arc-length intervals inside intersections: no lane markings or sidewalks there.
    gaps: tuple[tuple[float, float], ...] = ()

    RAMP_TAPER_M = 45.0

    def lane_offset(self, lane: int) -> float:
        """Lateral offset of lane ``lane`` of the path's direction (0 = next to the centre)."""
        return -(self.median / 2 + (lane + 0.5) * LANE_WIDTH_M)

    def opposing_offset(self, lane: int) -> float:
        return self.median / 2 + (lane + 0.5) * LANE_WIDTH_M

    @property
    def ramp_offset(self) -> float:
        return self.lane_offset(self.lanes)

    @property
    def right_edge(self) -> float:
        return -(
            self.median / 2
            + self.lanes * LANE_WIDTH_M
            + (PARKING_LANE_M if self.parking_right else 0.0)
        )

    @property
    def left_edge(self) -> float:
        return self.median / 2 + self.lanes * LANE_WIDTH_M

    @property
    def outer_right(self) -> float:
        """Where the right sidewalk starts (beyond a ramp lane if there is one)."""
        return self.right_edge - (LANE_WIDTH_M if self.ramp_end_s is not None else 0.0)

    def in_gap(self, s: float) -> bool:
        return any(a <= s <= b for a, b in self.gaps)


@dataclass(frozen=True)
class Intersection:
    x: float
    y: float
    heading: float  # of the main road
    half_main: float  # half of the main road's width (extent across the main road)
    half_cross: float  # half of the cross road's width (extent along the main road)
    chamfer: float = 5.0

    def outline(self) -> np.ndarray:
        """Octagon: the crossing box with its corners cut for turning paths."""
        a, b, c = self.half_cross, self.half_main, self.chamfer
        local = np.array(
            [
                (-a - c, -b),
                (-a, -b - c),
                (a, -b - c),
                (a + c, -b),
                (a + c, b),
                (a, b + c),
                (-a, b + c),
                (-a - c, b),
            ]
        )
        return _to_world(local, self.x, self.y, self.heading)


@dataclass(frozen=True)
class Crosswalk:
    """A zebra crossing: ``corners`` (4, 2) in the world, stripes along ``heading``."""

    corners: np.ndarray
    heading: float  # direction of the traffic it crosses


@dataclass(frozen=True)
class TrafficLight:
    x: float
    y: float
    z: float  # centre of the housing
    facing: float  # direction the lamps face (towards the traffic they govern)
    pole_x: float
    pole_y: float
    stop_x: float  # middle of the stop line of the governed approach
    stop_y: float
    schedule: tuple[tuple[float, str], ...]  # (from time, "red" | "yellow" | "green"), sorted
    scale: float = 1.0  # of the head and its lamps (counterfactual scenes enlarge them)

    def state(self, t: float) -> str:
        current = self.schedule[0][1]
        for start, state in self.schedule:
            if t >= start:
                current = state
        return current

    def next_change(self, t: float) -> tuple[float, str] | None:
        for start, state in self.schedule:
            if start > t:
                return start, state
        return None


@dataclass(frozen=True)
class Box:
    x: float  # centre of the footprint
    y: float
    z0: float  # bottom
    heading: float
    length: float
    width: float
    height: float
    color: Color


@dataclass(frozen=True)
class Panel:
    """A one-sided vertical rectangle whose face looks along ``facing``: signs and lamps."""

    x: float
    y: float
    z: float  # centre
    facing: float
    width: float
    height: float
    color: Color


@dataclass(frozen=True)
class Prop:
    """A static object. ``kind`` is what the scene facts call it."""

    kind: str  # building, tree, pole, sign, parked_car, cone, barrier, debris
    x: float
    y: float
    heading: float
    length: float
    width: float
    height: float
    parts: tuple[Box | Panel, ...]
    label: str = ""  # e.g. the text of a sign


@dataclass(frozen=True, eq=False)
class Agent:
    """A moving road user; its track follows the body centre."""

    kind: str  # car, truck, bus, cyclist, pedestrian, ambulance
    length: float
    width: float
    height: float
    color: Color
    track: Track
    role: str = ""  # lead, cut_in, oncoming, crossing, emergency ...
    hazard: bool = False  # hazard lights flashing (a stalled vehicle)
    lamp_scale: float = 1.0  # size of the tail and brake lamps


@dataclass(frozen=True)
class Palette:
    sky_top: Color
    sky_horizon: Color
    terrain: Color
    asphalt: Color
    sidewalk: Color
    marking: Color
    centre_line: Color


@dataclass(frozen=True, eq=False)
class World:
    palette: Palette
    roads: tuple[Road, ...] = ()
    intersections: tuple[Intersection, ...] = ()
    crosswalks: tuple[Crosswalk, ...] = ()
    lights: tuple[TrafficLight, ...] = ()
    props: tuple[Prop, ...] = ()
    stop_lines: tuple[np.ndarray, ...] = ()  # painted polygons (4, 2)
    agents: tuple[Agent, ...] = field(default_factory=tuple)


def blend(a: Color, b: Color, t: float) -> Color:
    """``a`` moved a fraction ``t`` of the way towards ``b``."""
    return (
        int(a[0] + (b[0] - a[0]) * t),
        int(a[1] + (b[1] - a[1]) * t),
        int(a[2] + (b[2] - a[2]) * t),
    )


def _to_world(local: np.ndarray, x: float, y: float, heading: float) -> np.ndarray:
    c, s = np.cos(heading), np.sin(heading)
    return np.stack(
        [x + local[:, 0] * c - local[:, 1] * s, y + local[:, 0] * s + local[:, 1] * c], axis=1
    )


def rectangle(x: float, y: float, heading: float, length: float, width: float) -> np.ndarray:
    """Corners (4, 2) of a rectangle centred on (x, y), counter-clockwise."""
    hl, hw = length / 2, width / 2
    local = np.array([(-hl, -hw), (hl, -hw), (hl, hw), (-hl, hw)])
    return _to_world(local, x, y, heading)


def point_in_polygon(x: float, y: float, polygon: np.ndarray) -> bool:
    inside = False
    n = len(polygon)
    for i in range(n):
        x1, y1 = polygon[i]
        x2, y2 = polygon[(i + 1) % n]
        if (y1 > y) != (y2 > y) and x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
            inside = not inside
    return inside
