"""Planar reference paths: dense polylines carrying arc length, heading and curvature.

Every moving thing in a synthetic scene (ego, cars, cyclists, pedestrians) moves along one of
these; roads are drawn along them too, so the geometry a camera sees is the geometry the
vehicles drive.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

STEP_M = 0.1  # sampling of a path; fine enough that interpolation error is sub-millimetre

# (length, curvature at start, curvature at end): a clothoid when the two differ.
CurvatureSegment = tuple[float, float, float]


@dataclass(frozen=True, eq=False)
class Path:
    s: np.ndarray
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray  # unwrapped, radians
    curvature: np.ndarray  # 1/m, positive turning left

    @property
    def length(self) -> float:
        return float(self.s[-1] - self.s[0])

    @classmethod
    def from_curvature(
        cls, x0: float, y0: float, heading0: float, segments: Sequence[CurvatureSegment]
    ) -> Path:
        """Integrate a piecewise-linear curvature profile from a start pose.

        This is the kinematic bicycle model over distance: the rear axle follows the path while
        the front wheel holds ``atan(wheelbase * curvature)``.
        """
        kappa_parts, step_parts = [], []
        for length, k0, k1 in segments:
            n = max(int(np.ceil(length / STEP_M)), 1)
            kappa_parts.append(np.linspace(k0, k1, n, endpoint=False))
            step_parts.append(np.full(n, length / n))  # exact segment lengths: exact headings
        kappa = np.concatenate([*kappa_parts, [segments[-1][2]]])
        steps = np.concatenate(step_parts)
        s = np.concatenate([[0.0], np.cumsum(steps)])
        # Trapezoidal heading, midpoint position: exact for arcs up to O(step^3).
        heading = heading0 + np.concatenate(
            [[0.0], np.cumsum(0.5 * (kappa[1:] + kappa[:-1]) * steps)]
        )
        mid = 0.5 * (heading[1:] + heading[:-1])
        x = x0 + np.concatenate([[0.0], np.cumsum(np.cos(mid) * steps)])
        y = y0 + np.concatenate([[0.0], np.cumsum(np.sin(mid) * steps)])
        return cls(s, x, y, heading, kappa)

    @classmethod
    def straight(cls, x0: float, y0: float, heading0: float, length: float) -> Path:
        return cls.from_curvature(x0, y0, heading0, [(length, 0.0, 0.0)])

    def offset(self, lateral: float | np.ndarray) -> Path:
        """The path displaced ``lateral`` metres to the left (a scalar or one value per sample)."""
        d = np.broadcast_to(np.asarray(lateral, dtype=np.float64), self.s.shape)
        dd = np.gradient(d, self.s)
        x = self.x - d * np.sin(self.heading)
        y = self.y + d * np.cos(self.heading)
        heading = self.heading + np.arctan2(dd, 1.0 - self.curvature * d)
        return _from_samples(x, y, heading)

    def shifted(self, profile: Callable[[np.ndarray], np.ndarray]) -> Path:
        """Offset by ``profile(s)``: lane changes, nudges and pull-overs off a lane centre."""
        return self.offset(profile(self.s))

    def pose(self, s: float | np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x, y, heading) at arc length ``s``; beyond the ends the path continues straight."""
        s = np.asarray(s, dtype=np.float64)
        clipped = np.clip(s, self.s[0], self.s[-1])
        x = np.interp(clipped, self.s, self.x)
        y = np.interp(clipped, self.s, self.y)
        heading = np.interp(clipped, self.s, self.heading)
        beyond = s - clipped
        return x + beyond * np.cos(heading), y + beyond * np.sin(heading), heading

    def curvature_at(self, s: float | np.ndarray) -> np.ndarray:
        return np.interp(
            np.asarray(s, dtype=np.float64), self.s, self.curvature, left=0.0, right=0.0
        )

    def point(self, s: float, lateral: float = 0.0) -> tuple[float, float]:
        x, y, heading = self.pose(s)
        return (
            float(x - lateral * np.sin(heading)),
            float(y + lateral * np.cos(heading)),
        )

    def project(self, x: float, y: float) -> tuple[float, float]:
        """(arc length, signed lateral offset) of the nearest sample to a point."""
        dx, dy = self.x - x, self.y - y
        i = int(np.argmin(dx * dx + dy * dy))
        c, s = np.cos(self.heading[i]), np.sin(self.heading[i])
        along = -(dx[i] * c + dy[i] * s)
        lateral = dx[i] * s - dy[i] * c
        return float(self.s[i] + along), float(lateral)


def _from_samples(x: np.ndarray, y: np.ndarray, heading: np.ndarray) -> Path:
    ds = np.hypot(np.diff(x), np.diff(y))
    s = np.concatenate([[0.0], np.cumsum(ds)])
    curvature = np.gradient(heading, s) if len(s) > 2 else np.zeros_like(s)
    return Path(s, x, y, heading, curvature)


def smoothstep_shift(
    start: float, length: float, amount: float
) -> Callable[[np.ndarray], np.ndarray]:
    """Lateral offset rising by ``amount`` over ``[start, start + length]``.

    Quintic smoothstep: offset, heading and curvature (hence steering angle) are continuous.
    """

    def profile(s: np.ndarray) -> np.ndarray:
        u = np.clip((s - start) / length, 0.0, 1.0)
        return amount * u**3 * (10.0 - 15.0 * u + 6.0 * u * u)

    return profile


def combined(*profiles: Callable[[np.ndarray], np.ndarray]) -> Callable[[np.ndarray], np.ndarray]:
    def profile(s: np.ndarray) -> np.ndarray:
        return sum((p(s) for p in profiles), np.zeros_like(s))

    return profile
