"""World records -> flat-shaded 3D polygons ("faces") ready for the painter's renderer.

Ground polygons lie at z = 0 and are drawn in layer order; upright parts belong to an object
whose anchor gives the painter's depth. Static faces are built once per sequence, moving ones
per frame.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from silog.synth.paths import Path
from silog.synth.world import (
    LANE_WIDTH_M,
    SIDEWALK_M,
    Agent,
    Box,
    Color,
    Panel,
    Road,
    TrafficLight,
    World,
    blend,
    rectangle,
)

# Ground layers, drawn bottom-up.
TERRAIN, SIDEWALK, ASPHALT, MARKING, PAINT = 0, 1, 2, 3, 4
UPRIGHT = -1

CHUNK_M = 20.0  # road pieces: short enough for distance culling, long enough to stay few
DASH_M, GAP_M = 3.0, 9.0
LINE_W = 0.15
SUN = np.array([0.35, -0.55, 0.76])  # direction towards the sun (shading only)


@dataclass(frozen=True, eq=False)
class Faces:
    vertices: np.ndarray  # (M, 3) world
    counts: np.ndarray  # (P,) vertices per face
    colors: np.ndarray  # (P, 3) uint8
    normals: np.ndarray  # (P, 3); zero for ground faces (never back-face culled)
    layer: np.ndarray  # (P,) ground layer, UPRIGHT for object parts
    group: np.ndarray  # (P,) object of the face
    order: np.ndarray  # (P,) draw order inside its object
    anchors: np.ndarray  # (G, 3) depth reference of each object
    centers: np.ndarray  # (P, 2) for distance culling
    radii: np.ndarray  # (P,)

    @property
    def starts(self) -> np.ndarray:
        return np.concatenate([[0], np.cumsum(self.counts)])

    def select(self, keep: np.ndarray) -> Faces:
        vertex_keep = np.repeat(keep, self.counts)
        used, group = np.unique(self.group[keep], return_inverse=True)
        return Faces(
            self.vertices[vertex_keep],
            self.counts[keep],
            self.colors[keep],
            self.normals[keep],
            self.layer[keep],
            group.astype(np.int64),
            self.order[keep],
            self.anchors[used],
            self.centers[keep],
            self.radii[keep],
        )

    def near(self, x: float, y: float, radius: float) -> Faces:
        d = np.hypot(self.centers[:, 0] - x, self.centers[:, 1] - y) - self.radii
        return self.select(d < radius)

    @staticmethod
    def concat(parts: Iterable[Faces]) -> Faces:
        parts = list(parts)
        offsets = np.cumsum([0] + [len(p.anchors) for p in parts[:-1]])
        return Faces(
            np.concatenate([p.vertices for p in parts]),
            np.concatenate([p.counts for p in parts]),
            np.concatenate([p.colors for p in parts]),
            np.concatenate([p.normals for p in parts]),
            np.concatenate([p.layer for p in parts]),
            np.concatenate([p.group + o for p, o in zip(parts, offsets, strict=True)]),
            np.concatenate([p.order for p in parts]),
            np.concatenate([p.anchors for p in parts]),
            np.concatenate([p.centers for p in parts]),
            np.concatenate([p.radii for p in parts]),
        )


class FaceBuilder:
    def __init__(self) -> None:
        self._vertices: list[np.ndarray] = []
        self._colors: list[Color] = []
        self._normals: list[np.ndarray] = []
        self._layer: list[int] = []
        self._group: list[int] = []
        self._order: list[int] = []
        self._anchors: list[tuple[float, float, float]] = []

    def ground(self, polygon: np.ndarray, color: Color, layer: int) -> None:
        """A flat polygon (N, 2) at z = 0; each is its own group (it has no depth)."""
        vertices = np.zeros((len(polygon), 3))
        vertices[:, :2] = polygon
        self._add(vertices, color, np.zeros(3), layer, self._new_group(vertices.mean(axis=0)), 0)

    def object(self, parts: Iterable[Box | Panel], anchor: tuple[float, float, float]) -> None:
        group = self._new_group(anchor)
        for order, part in enumerate(parts):
            if isinstance(part, Box):
                for vertices, normal in _box_faces(part):
                    self._add(vertices, _shade(part.color, normal), normal, UPRIGHT, group, order)
            else:
                vertices, normal = _panel_face(part)
                self._add(vertices, part.color, normal, UPRIGHT, group, order)

    def _new_group(self, anchor: tuple[float, float, float] | np.ndarray) -> int:
        x, y, z = anchor
        self._anchors.append((float(x), float(y), float(z)))
        return len(self._anchors) - 1

    def _add(
        self,
        vertices: np.ndarray,
        color: Color,
        normal: np.ndarray,
        layer: int,
        group: int,
        order: int,
    ) -> None:
        self._vertices.append(vertices)
        self._colors.append(color)
        self._normals.append(normal)
        self._layer.append(layer)
        self._group.append(group)
        self._order.append(order)

    def build(self) -> Faces:
        if not self._vertices:
            return _empty_faces()
        counts = np.array([len(v) for v in self._vertices])
        centers = np.array([v[:, :2].mean(axis=0) for v in self._vertices])
        radii = np.array(
            [
                np.max(np.hypot(*(v[:, :2] - c).T))
                for v, c in zip(self._vertices, centers, strict=True)
            ]
        )
        return Faces(
            np.concatenate(self._vertices),
            counts,
            np.array(self._colors, dtype=np.uint8).reshape(-1, 3),
            np.array(self._normals).reshape(-1, 3),
            np.array(self._layer),
            np.array(self._group),
            np.array(self._order),
            np.array(self._anchors).reshape(-1, 3),
            centers,
            radii,
        )


def _empty_faces() -> Faces:
    return Faces(
        np.zeros((0, 3)),
        np.zeros(0, int),
        np.zeros((0, 3), np.uint8),
        np.zeros((0, 3)),
        np.zeros(0, int),
        np.zeros(0, int),
        np.zeros(0, int),
        np.zeros((0, 3)),
        np.zeros((0, 2)),
        np.zeros(0),
    )


def _shade(color: Color, normal: np.ndarray) -> Color:
    light = 0.62 + 0.38 * max(float(normal @ SUN), 0.0)
    return (
        min(int(color[0] * light), 255),
        min(int(color[1] * light), 255),
        min(int(color[2] * light), 255),
    )


def _box_faces(box: Box) -> list[tuple[np.ndarray, np.ndarray]]:
    """The four sides and the top (the bottom is never seen), outward normals."""
    footprint = rectangle(box.x, box.y, box.heading, box.length, box.width)
    z0, z1 = box.z0, box.z0 + box.height
    faces = []
    for i in range(4):
        a, b = footprint[i], footprint[(i + 1) % 4]
        edge = b - a
        normal = np.array([edge[1], -edge[0], 0.0]) / max(float(np.hypot(*edge)), 1e-9)
        faces.append((np.array([[*a, z0], [*b, z0], [*b, z1], [*a, z1]]), normal))
    top = np.column_stack([footprint, np.full(4, z1)])
    faces.append((top, np.array([0.0, 0.0, 1.0])))
    return faces


def _panel_face(panel: Panel) -> tuple[np.ndarray, np.ndarray]:
    c, s = np.cos(panel.facing), np.sin(panel.facing)
    across = np.array([-s, c]) * panel.width / 2
    centre = np.array([panel.x, panel.y])
    z0, z1 = panel.z - panel.height / 2, panel.z + panel.height / 2
    a, b = centre - across, centre + across
    vertices = np.array([[*a, z0], [*b, z0], [*b, z1], [*a, z1]])
    return vertices, np.array([c, s, 0.0])


# ------------------------------------------------------------------------------------- statics
def static_faces(world: World) -> Faces:
    builder = FaceBuilder()
    palette = world.palette
    for road in world.roads:
        _road_faces(
            builder, road, palette.asphalt, palette.sidewalk, palette.marking, palette.centre_line
        )
    for intersection in world.intersections:
        builder.ground(intersection.outline(), palette.asphalt, ASPHALT)
    for crosswalk in world.crosswalks:
        _crosswalk_faces(builder, crosswalk.corners, crosswalk.heading, palette.marking)
    for light in world.lights:
        builder.object(light_fixture(light), (light.x, light.y, light.z))
    for stop_line in world.stop_lines:
        builder.ground(stop_line, palette.marking, PAINT)
    for prop in world.props:
        builder.object(prop.parts, (prop.x, prop.y, prop.height / 2))
    return builder.build()


def _chunks(
    s0: float, s1: float, gaps: tuple[tuple[float, float], ...]
) -> list[tuple[float, float]]:
    """[s0, s1] minus the gaps, cut into pieces of at most CHUNK_M."""
    pieces = [(s0, s1)]
    for a, b in gaps:
        cut: list[tuple[float, float]] = []
        for p, q in pieces:
            if b <= p or a >= q:
                cut.append((p, q))
                continue
            if a > p:
                cut.append((p, a))
            if b < q:
                cut.append((b, q))
        pieces = cut
    out = []
    for p, q in pieces:
        n = max(int(np.ceil((q - p) / CHUNK_M)), 1)
        edges = np.linspace(p, q, n + 1)
        out.extend(itertools.pairwise(edges.tolist()))
    return out


def _strip(path: Path, s0: float, s1: float, left: float, right: float) -> np.ndarray:
    """Polygon between two lateral offsets over [s0, s1]; sampled densely only where it bends."""
    bend = float(np.max(np.abs(path.curvature_at(np.linspace(s0, s1, 5)))))
    n = 2 if bend < 1e-5 else max(int((s1 - s0) / 4.0) + 1, 2)
    s = np.linspace(s0, s1, n)
    x, y, heading = path.pose(s)
    nx, ny = -np.sin(heading), np.cos(heading)
    left_side = np.stack([x + left * nx, y + left * ny], axis=1)
    right_side = np.stack([x + right * nx, y + right * ny], axis=1)
    return np.concatenate([right_side, left_side[::-1]])


def _road_faces(
    builder: FaceBuilder, road: Road, asphalt: Color, sidewalk: Color, marking: Color, centre: Color
) -> None:
    path = road.center
    s_start, s_end = float(path.s[0]), float(path.s[-1])
    ramp_end = road.ramp_end_s
    for a, b in _chunks(s_start, s_end, ()):
        builder.ground(_strip(path, a, b, road.left_edge, road.right_edge), asphalt, ASPHALT)
    for a, b in _chunks(s_start, s_end, road.gaps):
        builder.ground(
            _strip(path, a, b, road.left_edge + SIDEWALK_M, road.left_edge), sidewalk, SIDEWALK
        )
        builder.ground(
            _strip(path, a, b, road.outer_right, road.outer_right - SIDEWALK_M), sidewalk, SIDEWALK
        )
        builder.ground(
            _strip(path, a, b, road.left_edge, road.left_edge - LINE_W), marking, MARKING
        )
        if road.median > 0:
            builder.ground(
                _strip(path, a, b, road.median / 2, -road.median / 2), (128, 126, 118), SIDEWALK
            )
        else:
            builder.ground(_strip(path, a, b, 0.22, 0.08), centre, MARKING)
            builder.ground(_strip(path, a, b, -0.08, -0.22), centre, MARKING)
    # Solid right edge: outside the on-ramp lane while it lasts, none along its taper.
    if ramp_end is None:
        edges = [(s_start, s_end, road.right_edge)]
    else:
        edges = [
            (s_start, ramp_end, road.outer_right),
            (ramp_end + Road.RAMP_TAPER_M, s_end, road.right_edge),
        ]
    for first, last, offset in edges:
        for a, b in _chunks(first, last, road.gaps):
            builder.ground(_strip(path, a, b, offset + LINE_W, offset), marking, MARKING)
    if ramp_end is not None:
        for a, b in _chunks(s_start, min(ramp_end, s_end), ()):
            builder.ground(_strip(path, a, b, road.right_edge, road.outer_right), asphalt, ASPHALT)
        taper_end = ramp_end + Road.RAMP_TAPER_M
        x, y, h = path.pose(np.array([ramp_end, taper_end]))
        nx, ny = -np.sin(h), np.cos(h)
        builder.ground(
            np.array(
                [
                    (x[0] + road.right_edge * nx[0], y[0] + road.right_edge * ny[0]),
                    (x[0] + road.outer_right * nx[0], y[0] + road.outer_right * ny[0]),
                    (x[1] + road.right_edge * nx[1], y[1] + road.right_edge * ny[1]),
                ]
            ),
            asphalt,
            ASPHALT,
        )
    # Dashed separators between lanes of one direction (and before the ramp lane).
    separators = [-(road.median / 2 + k * LANE_WIDTH_M) for k in range(1, road.lanes)]
    separators += [road.median / 2 + k * LANE_WIDTH_M for k in range(1, road.lanes)]
    ramp_line = [road.right_edge] if ramp_end is not None else []
    for offset in separators + ramp_line:
        limit = ramp_end if offset in ramp_line and ramp_end is not None else s_end
        phase = s_start
        while phase < min(limit, s_end):
            a, b = phase, min(phase + DASH_M, limit)
            if not road.in_gap(a) and not road.in_gap(b):
                builder.ground(
                    _strip(path, a, b, offset + LINE_W / 2, offset - LINE_W / 2), marking, MARKING
                )
            phase += DASH_M + GAP_M


def _crosswalk_faces(
    builder: FaceBuilder, corners: np.ndarray, heading: float, color: Color
) -> None:
    """Zebra stripes (0.5 m wide, 0.6 m apart) across the crossing, parallel to the traffic."""
    c, s = np.cos(heading), np.sin(heading)
    along = np.array([c, s])
    across = np.array([-s, c])
    rel = corners - corners.mean(axis=0)
    a0, a1 = float(np.min(rel @ along)), float(np.max(rel @ along))
    w0, w1 = float(np.min(rel @ across)), float(np.max(rel @ across))
    centre = corners.mean(axis=0)
    w = w0 + 0.3
    while w + 0.5 <= w1:
        stripe = [
            centre + along * a + across * b
            for a, b in ((a0, w), (a1, w), (a1, w + 0.5), (a0, w + 0.5))
        ]
        builder.ground(np.array(stripe), color, PAINT)
        w += 1.1


HOUSING: Color = (28, 30, 30)
POLE: Color = (92, 96, 98)
LAMP_ON: dict[str, Color] = {"red": (255, 28, 22), "yellow": (255, 196, 20), "green": (30, 235, 90)}
LAMP_GLOW: dict[str, Color] = {
    "red": (190, 40, 30),
    "yellow": (190, 150, 30),
    "green": (40, 170, 80),
}
LAMP_OFF: Color = (52, 50, 46)
LAMP_ROWS = ("red", "yellow", "green")


def light_fixture(light: TrafficLight) -> list[Box | Panel]:
    """Pole, mast arm and the dark housing; the lamps are per frame (:func:`light_lamps`)."""
    arm_dx, arm_dy = light.x - light.pole_x, light.y - light.pole_y
    arm_len = float(np.hypot(arm_dx, arm_dy))
    k = light.scale
    top = light.z + 0.9 * k
    return [
        Box(light.pole_x, light.pole_y, 0.0, 0.0, 0.28, 0.28, top + 0.2, POLE),
        Box(
            (light.x + light.pole_x) / 2,
            (light.y + light.pole_y) / 2,
            top,
            float(np.arctan2(arm_dy, arm_dx)),
            arm_len,
            0.16,
            0.16,
            POLE,
        ),
        Box(
            light.x, light.y, light.z - 0.75 * k, light.facing, 0.4 * k, 0.55 * k, 1.5 * k, HOUSING
        ),
    ]


def light_lamps(light: TrafficLight, state: str) -> list[Panel]:
    c, s = np.cos(light.facing), np.sin(light.facing)
    k = light.scale
    panels = []
    for row, name in enumerate(LAMP_ROWS):
        z = light.z + 0.45 * k - 0.45 * k * row
        if name == state:
            x, y = light.x + 0.21 * k * c, light.y + 0.21 * k * s
            panels.append(Panel(x, y, z, light.facing, 0.5 * k, 0.44 * k, LAMP_GLOW[name]))
            x, y = light.x + 0.23 * k * c, light.y + 0.23 * k * s
            panels.append(Panel(x, y, z, light.facing, 0.36 * k, 0.36 * k, LAMP_ON[name]))
        else:
            x, y = light.x + 0.21 * k * c, light.y + 0.21 * k * s
            panels.append(Panel(x, y, z, light.facing, 0.34 * k, 0.34 * k, LAMP_OFF))
    return panels


# ------------------------------------------------------------------------------------- dynamics
def frame_faces(
    world: World, statics: Faces, step: int, t: float, ego_x: float, ego_y: float, radius: float
) -> Faces:
    """Everything visible at one instant: nearby statics, terrain, lamps and the agents."""
    builder = FaceBuilder()
    half = 420.0
    builder.ground(
        np.array(
            [
                (ego_x - half, ego_y - half),
                (ego_x + half, ego_y - half),
                (ego_x + half, ego_y + half),
                (ego_x - half, ego_y + half),
            ]
        ),
        world.palette.terrain,
        TERRAIN,
    )
    for light in world.lights:
        if np.hypot(light.x - ego_x, light.y - ego_y) < radius:
            builder.object(light_lamps(light, light.state(t)), (light.x, light.y, light.z))
    for agent in world.agents:
        x, y, heading = agent.track.pose(step)
        if np.hypot(x - ego_x, y - ego_y) < radius:
            parts = agent_parts(agent, x, y, heading, float(agent.track.a[step]), step)
            builder.object(parts, (x, y, agent.height / 2))
    return Faces.concat([statics.near(ego_x, ego_y, radius), builder.build()])


GLASS: Color = (46, 58, 70)
TAIL: Color = (150, 20, 18)
BRAKE: Color = (255, 30, 24)
HEAD: Color = (236, 232, 210)
HAZARD_ON: Color = (255, 168, 16)
HAZARD_OFF: Color = (118, 88, 40)
HAZARD_STEPS = 14  # 40 Hz steps per half period: hazard lights blink at about 1.4 Hz


def agent_parts(
    agent: Agent, x: float, y: float, heading: float, accel: float, step: int
) -> list[Box | Panel]:
    if agent.kind == "pedestrian":
        return pedestrian_parts(x, y, heading, agent.color, agent.height)
    if agent.kind == "cyclist":
        return cyclist_parts(x, y, heading, agent.color)
    if agent.kind == "stroller":
        return stroller_parts(x, y, heading, agent.color)
    return vehicle_parts(
        agent.kind,
        x,
        y,
        heading,
        agent.length,
        agent.width,
        agent.height,
        agent.color,
        braking=accel < -1.0,
        flash=step // 10 % 2,
        hazard=step // HAZARD_STEPS % 2 == 0 if agent.hazard else None,
        lamp_scale=agent.lamp_scale,
    )


def vehicle_parts(
    kind: str,
    x: float,
    y: float,
    heading: float,
    length: float,
    width: float,
    height: float,
    color: Color,
    braking: bool = False,
    flash: int = 0,
    hazard: bool | None = None,
    lamp_scale: float = 1.0,
) -> list[Box | Panel]:
    """The body's boxes and lamp panels. ``hazard``: None without hazard lights, else whether
    they are lit at this instant; ``lamp_scale`` enlarges the tail and brake lamps."""
    c, s = np.cos(heading), np.sin(heading)

    def at(dx: float, dy: float) -> tuple[float, float]:
        return x + dx * c - dy * s, y + dx * s + dy * c

    parts: list[Box | Panel] = []
    if kind in ("truck", "bus", "ambulance"):
        cab = 2.2 if kind == "truck" else 0.0
        if cab:
            cx, cy = at(length / 2 - cab / 2, 0.0)
            parts.append(Box(cx, cy, 0.35, heading, cab, width, height * 0.82, color))
            bx, by = at(-cab / 2, 0.0)
            parts.append(
                Box(
                    bx, by, 0.35, heading, length - cab - 0.2, width, height - 0.35, (212, 208, 198)
                )
            )
        else:
            parts.append(Box(x, y, 0.3, heading, length, width, height - 0.3, color))
        wx, wy = at(length / 2 + 0.01, 0.0)
        parts.append(Panel(wx, wy, height * 0.62, heading, width * 0.8, height * 0.28, GLASS))
        if kind == "bus":
            for side in (1, -1):
                px, py = at(0.3, side * (width / 2 + 0.01))
                parts.append(
                    Panel(
                        px,
                        py,
                        height * 0.62,
                        heading + side * np.pi / 2,
                        length * 0.8,
                        height * 0.25,
                        GLASS,
                    )
                )
        if kind == "ambulance":
            for side in (1, -1):
                px, py = at(0.0, side * (width / 2 + 0.01))
                parts.append(
                    Panel(
                        px, py, 1.1, heading + side * np.pi / 2, length * 0.9, 0.28, (200, 30, 30)
                    )
                )
            lx, ly = at(length / 2 - 0.5, 0.0)
            parts.append(Box(lx, ly, height, heading, 0.4, width * 0.8, 0.18, (60, 60, 60)))
            for side, name in ((1, "red"), (-1, "blue")):
                lit = (flash == 0) == (name == "red")
                px, py = at(length / 2 - 0.28, side * width * 0.22)
                on = (255, 30, 30) if name == "red" else (40, 90, 255)
                parts.append(
                    Panel(
                        px,
                        py,
                        height + 0.09,
                        heading,
                        width * 0.36,
                        0.16,
                        on if lit else (70, 60, 60),
                    )
                )
    else:
        body_h = height * 0.55
        parts.append(Box(x, y, 0.22, heading, length, width, body_h, color))
        cx, cy = at(-0.08 * length, 0.0)
        cabin = blend(color, GLASS, 0.55)  # tinted windows all round
        parts.append(
            Box(
                cx,
                cy,
                0.22 + body_h,
                heading,
                length * 0.52,
                width * 0.86,
                height - 0.22 - body_h,
                cabin,
            )
        )
        for side in (1, -1):
            hx, hy = at(length / 2 + 0.01, side * width * 0.34)
            parts.append(Panel(hx, hy, 0.62, heading, 0.3, 0.14, HEAD))
    lamp_w, lamp_h = 0.3 * lamp_scale, 0.16 * lamp_scale
    lamp_y = min(width * 0.36, width / 2 - lamp_w / 2 - 0.02)
    for side in (1, -1):
        tx, ty = at(-length / 2 - 0.01, side * lamp_y)
        parts.append(
            Panel(tx, ty, 0.78, heading + np.pi, lamp_w, lamp_h, BRAKE if braking else TAIL)
        )
    if hazard is not None:
        amber = HAZARD_ON if hazard else HAZARD_OFF
        for side in (1, -1):
            rx, ry = at(-length / 2 - 0.02, side * (width / 2 - 0.14))
            parts.append(Panel(rx, ry, 0.56, heading + np.pi, 0.24, 0.16, amber))
            fx, fy = at(length / 2 + 0.02, side * (width / 2 - 0.12))
            parts.append(Panel(fx, fy, 0.5, heading, 0.2, 0.12, amber))
    return parts


def pedestrian_parts(
    x: float, y: float, heading: float, shirt: Color, height: float
) -> list[Box | Panel]:
    legs = 0.48 * height
    torso = 0.36 * height
    return [
        Box(x, y, 0.0, heading, 0.28, 0.36, legs, (40, 44, 60)),
        Box(x, y, legs, heading, 0.3, 0.46, torso, shirt),
        Box(x, y, legs + torso, heading, 0.22, 0.22, height - legs - torso, (196, 150, 120)),
    ]


def cyclist_parts(x: float, y: float, heading: float, shirt: Color) -> list[Box | Panel]:
    c, s = np.cos(heading), np.sin(heading)
    return [
        Box(x, y, 0.05, heading, 1.75, 0.12, 0.9, (30, 30, 34)),
        Box(x - 0.15 * c, y - 0.15 * s, 0.95, heading, 0.4, 0.42, 0.62, shirt),
        Box(x - 0.05 * c, y - 0.05 * s, 1.57, heading, 0.22, 0.22, 0.24, (196, 150, 120)),
    ]


def stroller_parts(x: float, y: float, heading: float, color: Color) -> list[Box | Panel]:
    """A pushchair: dark wheels and frame, a coloured seat and hood, the handle at the back."""
    c, s = np.cos(heading), np.sin(heading)
    return [
        Box(x, y, 0.0, heading, 0.8, 0.5, 0.3, (34, 34, 38)),
        Box(x + 0.05 * c, y + 0.05 * s, 0.3, heading, 0.7, 0.5, 0.45, color),
        Box(x - 0.12 * c, y - 0.12 * s, 0.75, heading, 0.5, 0.52, 0.3, blend(color, GLASS, 0.3)),
        Box(x - 0.4 * c, y - 0.4 * s, 0.3, heading, 0.06, 0.45, 0.75, (34, 34, 38)),
    ]
