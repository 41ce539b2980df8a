"""The ego kinematics of a bag: its pose stream as a track that a local cubic fit samples at any
covered instant, and each frame's 4 Hz past and future in that frame's ``base_link``.

Pure math on arrays of times, positions and headings: no bag I/O and no messages.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from silog.logformat.trajectory import (
    FUTURE_STEPS,
    PAST_STEPS,
    STATE_RATE_HZ,
    STATE_STEP_NS,
    TrajectoryStates,
)

PAST_NS = (PAST_STEPS - 1) * STATE_STEP_NS
FUTURE_NS = FUTURE_STEPS * STATE_STEP_NS
# The local polynomial fit that derives positions, velocities and accelerations: samples within
# half a state step of the query time, at least this many (sparse pose streams widen it).
FIT_HALF_WINDOW_S = 0.5 / STATE_RATE_HZ
FIT_MIN_SAMPLES = 6
# Ego motion with a hole longer than this cannot be interpolated honestly across it.
MAX_EGO_GAP_S = 0.5


@dataclass(frozen=True)
class EgoSample:
    """The ego motion at one instant, in the bag's world frame (yaw unwrapped)."""

    x: float
    y: float
    z: float
    yaw: float
    vx: float
    vy: float
    ax: float
    ay: float
    yaw_rate: float


class EgoTrack:
    """A time series of planar poses and what a local cubic fit says at any covered instant.

    Each query fits x, y, z and the unwrapped yaw over the samples within half a 4 Hz step of it
    (at least :data:`FIT_MIN_SAMPLES`) and reads position, velocity and acceleration off the
    polynomial: exact for motion up to cubic order, and unbiased by the sample phase, which a
    finite difference between neighbouring samples is not.
    """

    def __init__(self, t_ns: np.ndarray, xyz: np.ndarray, yaw: np.ndarray) -> None:
        order = np.argsort(t_ns, kind="stable")
        t_sorted = np.asarray(t_ns, dtype=np.int64)[order]
        _, first = np.unique(t_sorted, return_index=True)  # a repeated stamp: first one kept
        keep = order[first]
        self.t_ns = np.asarray(t_ns, dtype=np.int64)[keep]
        self._ref = int(self.t_ns[0])
        self._t = (self.t_ns - self._ref) / 1e9
        self._values = np.column_stack([np.asarray(xyz, float)[keep], np.unwrap(yaw[keep])])
        self._cache: dict[int, EgoSample] = {}

    def __len__(self) -> int:
        return len(self.t_ns)

    @property
    def span_s(self) -> float:
        return float(self._t[-1])

    def gaps(self) -> list[tuple[int, int]]:
        """(start, end) of every hole longer than :data:`MAX_EGO_GAP_S`."""
        steps = np.diff(self.t_ns)
        holes = np.flatnonzero(steps > MAX_EGO_GAP_S * 1e9)
        return [(int(self.t_ns[i]), int(self.t_ns[i + 1])) for i in holes]

    def covered(self, t_ns: np.ndarray) -> np.ndarray:
        """True where the samples bracket the instant no more than MAX_EGO_GAP_S apart."""
        t_ns = np.asarray(t_ns, dtype=np.int64)
        inside = (t_ns >= self.t_ns[0]) & (t_ns <= self.t_ns[-1])
        after = np.clip(np.searchsorted(self.t_ns, t_ns, side="left"), 0, len(self) - 1)
        before = np.clip(after - 1, 0, len(self) - 1)
        exact = self.t_ns[after] == t_ns
        bracket = self.t_ns[after] - self.t_ns[before]
        return inside & (exact | (bracket <= MAX_EGO_GAP_S * 1e9))

    def sample(self, t_ns: int) -> EgoSample:
        cached = self._cache.get(t_ns)
        if cached is None:
            cached = self._cache[t_ns] = self._fit(t_ns)
        return cached

    def _fit(self, t_ns: int) -> EgoSample:
        tq = (t_ns - self._ref) / 1e9
        n = len(self._t)
        lo = int(np.searchsorted(self._t, tq - FIT_HALF_WINDOW_S, side="left"))
        hi = int(np.searchsorted(self._t, tq + FIT_HALF_WINDOW_S, side="right"))
        if hi - lo < FIT_MIN_SAMPLES:
            center = int(np.searchsorted(self._t, tq))
            lo = max(0, center - FIT_MIN_SAMPLES // 2)
            hi = min(n, lo + FIT_MIN_SAMPLES)
            lo = max(0, hi - FIT_MIN_SAMPLES)
        degree = min(3, hi - lo - 1)
        # Times scaled to the window keep the Vandermonde matrix well conditioned.
        scale = FIT_HALF_WINDOW_S
        u = (self._t[lo:hi] - tq) / scale
        vander = np.vander(u, degree + 1, increasing=True)
        coef, *_ = np.linalg.lstsq(vander, self._values[lo:hi], rcond=None)
        velocity = coef[1] / scale if degree >= 1 else np.zeros(4)
        acceleration = 2.0 * coef[2] / scale**2 if degree >= 2 else np.zeros(4)
        x, y, z, yaw = (float(v) for v in coef[0])
        return EgoSample(
            x, y, z, yaw, float(velocity[0]), float(velocity[1]), float(acceleration[0]),
            float(acceleration[1]), float(velocity[3]),
        )  # fmt: skip


def yaw_of_quaternion(x: float, y: float, z: float, w: float) -> float:
    """Heading about +z; the unnormalised form, so a quaternion off unit length still works."""
    return math.atan2(2.0 * (w * z + x * y), w * w + x * x - y * y - z * z)


@dataclass(frozen=True)
class EgoFrameStates:
    """One frame's past and future in its own base_link, and its pose in the world."""

    sample: EgoSample
    past: TrajectoryStates
    future: TrajectoryStates | None


def frame_states(track: EgoTrack, t_ns: int, with_future: bool) -> EgoFrameStates:
    """Positions, velocities and accelerations at ``t_ns + k * 0.25 s`` (k = -15 ... 0), and
    future positions (k = 1 ... 20), rotated and translated into the ego frame at ``t_ns``."""
    now = track.sample(t_ns)
    c, s = math.cos(now.yaw), math.sin(now.yaw)

    def to_ego(dx: np.ndarray, dy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return c * dx + s * dy, -s * dx + c * dy

    past = [track.sample(t_ns + k * STATE_STEP_NS) for k in range(-(PAST_STEPS - 1), 1)]
    px, py = to_ego(np.array([p.x - now.x for p in past]), np.array([p.y - now.y for p in past]))
    vx, vy = to_ego(np.array([p.vx for p in past]), np.array([p.vy for p in past]))
    ax, ay = to_ego(np.array([p.ax for p in past]), np.array([p.ay for p in past]))
    states = TrajectoryStates(pos_x=px, pos_y=py, vel_x=vx, vel_y=vy, accel_x=ax, accel_y=ay)
    future = None
    if with_future:
        ahead = [track.sample(t_ns + k * STATE_STEP_NS) for k in range(1, FUTURE_STEPS + 1)]
        fx, fy = to_ego(
            np.array([p.x - now.x for p in ahead]), np.array([p.y - now.y for p in ahead])
        )
        future = TrajectoryStates(pos_x=fx, pos_y=fy, pos_z=np.array([p.z - now.z for p in ahead]))
    return EgoFrameStates(now, states, future)


def wrap_angle(angle: float) -> float:
    """``angle`` wrapped into (-pi, pi]: an unwrapped yaw as a heading."""
    return math.atan2(math.sin(angle), math.cos(angle))
