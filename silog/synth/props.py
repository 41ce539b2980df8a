"""Static objects built from boxes and panels: buildings, trees, signs, parked cars, obstacles."""

from __future__ import annotations

import numpy as np

from silog.synth.meshes import vehicle_parts
from silog.synth.world import Box, Color, Panel, Prop

FACADES: tuple[Color, ...] = (
    (176, 164, 146),
    (150, 146, 140),
    (126, 132, 140),
    (148, 96, 74),
    (196, 186, 160),
    (108, 116, 124),
    (170, 150, 120),
    (132, 150, 160),
)
CAR_COLORS: tuple[Color, ...] = (
    (214, 214, 210),
    (30, 32, 36),
    (120, 124, 130),
    (160, 30, 34),
    (28, 60, 120),
    (190, 190, 196),
    (60, 90, 70),
    (210, 170, 60),
    (90, 40, 30),
    (70, 74, 80),
)
SHIRTS: tuple[Color, ...] = (
    (40, 110, 200),
    (220, 200, 40),
    (30, 160, 90),
    (240, 240, 236),
    (200, 90, 160),
    (255, 140, 20),
)
VEHICLE_SIZES: dict[str, tuple[float, float, float]] = {
    "car": (4.5, 1.85, 1.48),
    "suv": (4.85, 1.95, 1.75),
    "van": (5.3, 2.0, 2.1),
    "truck": (9.0, 2.5, 3.4),
    "bus": (12.0, 2.55, 3.2),
    "ambulance": (6.2, 2.3, 2.7),
}


def pick(rng: np.random.Generator, options: tuple[Color, ...]) -> Color:
    return options[int(rng.integers(len(options)))]


def building(
    x: float, y: float, heading: float, length: float, depth: float, height: float, color: Color
) -> Prop:
    parts: list[Box | Panel] = [Box(x, y, 0.0, heading, length, depth, height, color)]
    return Prop("building", x, y, heading, length, depth, height, tuple(parts))


def tree(x: float, y: float, rng: np.random.Generator) -> Prop:
    crown = float(rng.uniform(2.2, 3.6))
    trunk = float(rng.uniform(1.8, 2.6))
    green = (int(rng.integers(40, 80)), int(rng.integers(100, 140)), int(rng.integers(40, 70)))
    parts = (
        Box(x, y, 0.0, 0.0, 0.32, 0.32, trunk, (92, 70, 52)),
        Box(x, y, trunk, 0.3, crown, crown, crown * 0.9, green),
    )
    return Prop("tree", x, y, 0.0, crown, crown, trunk + crown * 0.9, parts)


def sign(x: float, y: float, facing: float, color: Color, label: str, size: float = 0.8) -> Prop:
    """A post with a square panel looking along ``facing``; grey back."""
    height = 2.3 + size / 2
    c, s = np.cos(facing), np.sin(facing)
    parts = (
        Box(x, y, 0.0, facing, 0.08, 0.08, height, (120, 120, 124)),
        Panel(x + 0.06 * c, y + 0.06 * s, height, facing, size, size, color),
        Panel(x + 0.04 * c, y + 0.04 * s, height, facing + np.pi, size, size, (130, 130, 134)),
    )
    return Prop("sign", x, y, facing, 0.1, size, height + size / 2, parts, label)


def parked_vehicle(x: float, y: float, heading: float, kind: str, color: Color) -> Prop:
    length, width, height = VEHICLE_SIZES[kind]
    parts = tuple(vehicle_parts(kind, x, y, heading, length, width, height, color))
    return Prop(
        "parked_car" if kind in ("car", "suv", "van") else "parked_truck",
        x,
        y,
        heading,
        length,
        width,
        height,
        parts,
        kind,
    )


def cone(x: float, y: float) -> Prop:
    parts = (
        Box(x, y, 0.0, 0.0, 0.42, 0.42, 0.06, (30, 30, 30)),
        Box(x, y, 0.06, 0.0, 0.3, 0.3, 0.3, (255, 110, 20)),
        Box(x, y, 0.36, 0.0, 0.2, 0.2, 0.14, (240, 240, 240)),
        Box(x, y, 0.5, 0.0, 0.12, 0.12, 0.2, (255, 110, 20)),
    )
    return Prop("cone", x, y, 0.0, 0.42, 0.42, 0.7, parts)


def barrier(x: float, y: float, heading: float) -> Prop:
    parts = (
        Box(x, y, 0.0, heading, 1.8, 0.35, 0.5, (240, 240, 236)),
        Box(x, y, 0.5, heading, 1.8, 0.35, 0.45, (255, 120, 24)),
    )
    return Prop("barrier", x, y, heading, 1.8, 0.35, 0.95, parts)


def debris(x: float, y: float, heading: float, rng: np.random.Generator) -> Prop:
    length, width, height = (
        float(rng.uniform(0.7, 1.0)),
        float(rng.uniform(0.5, 0.7)),
        float(rng.uniform(0.3, 0.5)),
    )
    color = ((120, 96, 70), (90, 90, 86), (150, 130, 100))[int(rng.integers(3))]
    parts = (
        Box(x, y, 0.0, heading, length, width, height, color),
        Box(
            x + 0.2, y - 0.1, height, heading + 0.4, length * 0.5, width * 0.6, height * 0.5, color
        ),
    )
    label = ("a fallen cardboard box", "a tyre tread and scrap", "a wooden pallet")[
        int(rng.integers(3))
    ]
    return Prop("debris", x, y, heading, length, width, height * 1.5, parts, label)
