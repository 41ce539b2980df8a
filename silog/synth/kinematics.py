"""Vehicle motion: a kinematic bicycle on a reference path, and sampling into WOD-E2E states.

A track is simulated on a fixed 40 Hz grid that starts 4 s before the first frame, so every
10 Hz frame and every 4 Hz past/future sample falls exactly on a grid point and nothing is
interpolated in time.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from silog.logformat.trajectory import FUTURE_STEPS, PAST_STEPS
from silog.synth.paths import Path

DT = 0.025  # s
STEPS_PER_FRAME = 4  # 10 Hz frames
STEPS_PER_STATE = 10  # 4 Hz trajectory states
LEAD_IN_S = 4.0  # simulated before the first frame, for the past states
TAIL_S = 5.5  # simulated after the last frame: future (5 s) and rated trajectories (5.25 s)
RATED_STEPS = 21

WHEELBASE_M = 2.9
MAX_STEER_RAD = np.radians(35.0)  # front-wheel lock of a mid-size car
MAX_JERK = 6.0  # m/s^3, comfortable longitudinal jerk limit of the ego controller
EMERGENCY_JERK = 25.0  # when a plan asks for more than 4 m/s^2 of braking


@dataclass(frozen=True)
class Timeline:
    """The simulation grid of one sequence: frame k is at ``t = 0.1 k`` s."""

    frames: int

    @property
    def steps(self) -> int:
        return round((LEAD_IN_S + (self.frames - 1) * 0.1 + TAIL_S) / DT) + 1

    @property
    def times(self) -> np.ndarray:
        return -LEAD_IN_S + np.arange(self.steps) * DT

    @property
    def end_time(self) -> float:
        return float(self.times[-1])

    def frame_step(self, frame: int) -> int:
        return round(LEAD_IN_S / DT) + STEPS_PER_FRAME * frame

    def step_at(self, t: float) -> int:
        return min(max(round((t + LEAD_IN_S) / DT), 0), self.steps - 1)


@dataclass(frozen=True, eq=False)
class Track:
    """A kinematic bicycle sampled on the timeline.

    The reference point (the rear axle for the ego) stays on ``path``: with the front wheel at
    ``steer``, the yaw rate is ``v tan(steer) / WHEELBASE_M``, which is the path's curvature
    times ``v``. ``v`` is signed (negative when reversing).
    """

    path: Path
    s: np.ndarray
    v: np.ndarray
    a: np.ndarray
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    steer: np.ndarray  # front-wheel angle, radians, positive to the left

    @classmethod
    def on_path(cls, path: Path, s: np.ndarray, v: np.ndarray, a: np.ndarray) -> Track:
        x, y, heading = path.pose(s)
        return cls(path, s, v, a, x, y, heading, np.arctan(WHEELBASE_M * path.curvature_at(s)))

    @property
    def yaw_rate(self) -> np.ndarray:
        return self.v * np.tan(self.steer) / WHEELBASE_M

    def pose(self, step: int) -> tuple[float, float, float]:
        return float(self.x[step]), float(self.y[step]), float(self.heading[step])

    def world_velocity(self, steps: np.ndarray) -> np.ndarray:
        h = self.heading[steps]
        return self.v[steps, None] * np.stack([np.cos(h), np.sin(h)], axis=1)

    def world_acceleration(self, steps: np.ndarray) -> np.ndarray:
        """Tangential plus centripetal acceleration (m/s^2) of the reference point."""
        h = self.heading[steps]
        tangent = np.stack([np.cos(h), np.sin(h)], axis=1)
        normal = np.stack([-np.sin(h), np.cos(h)], axis=1)
        centripetal = self.v[steps] * self.yaw_rate[steps]
        return self.a[steps, None] * tangent + centripetal[:, None] * normal

    def to_local(self, step: int, points: np.ndarray) -> np.ndarray:
        """World xy -> the body frame at ``step`` (+x forward, +y left)."""
        x, y, heading = self.pose(step)
        c, s = np.cos(heading), np.sin(heading)
        d = np.asarray(points, dtype=np.float64) - (x, y)
        return np.stack([d[..., 0] * c + d[..., 1] * s, -d[..., 0] * s + d[..., 1] * c], axis=-1)

    def rotate_to_local(self, step: int, vectors: np.ndarray) -> np.ndarray:
        heading = self.heading[step]
        c, s = np.cos(heading), np.sin(heading)
        return np.stack(
            [vectors[..., 0] * c + vectors[..., 1] * s, -vectors[..., 0] * s + vectors[..., 1] * c],
            axis=-1,
        )


def profile_track(
    path: Path, s0: float, knots: Sequence[tuple[float, float]], timeline: Timeline
) -> Track:
    """A scripted agent: speed piecewise linear in time through ``(t, v)`` knots."""
    times = timeline.times
    kt, kv = zip(*knots, strict=True)
    v = np.interp(times, kt, kv)
    s = s0 + np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * DT)])
    a = np.gradient(v, DT)
    return Track.on_path(path, s, v, a)


# A plan maps (t, s, v) to (commanded acceleration, allowed direction of travel: +1 or -1).
Plan = Callable[[float, float, float], tuple[float, int]]


def simulate(path: Path, s0: float, v0: float, plan: Plan, timeline: Timeline) -> Track:
    """Closed-loop longitudinal simulation of the ego on its path.

    The plan's command passes through a jerk limit (what a comfortable driver and the actuator
    allow); the vehicle comes to rest instead of rolling through zero speed in the wrong
    direction, so a stop is a real stop. Raises ValueError for a path tighter than the steering
    lock allows.
    """
    if np.max(np.abs(np.arctan(WHEELBASE_M * path.curvature))) > MAX_STEER_RAD:
        raise ValueError("ego path is tighter than the steering lock")
    n = timeline.steps
    times = timeline.times
    s = np.empty(n)
    v = np.empty(n)
    a = np.empty(n)
    s_i, v_i, a_i = s0, v0, 0.0
    for i in range(n):
        command, direction = plan(float(times[i]), s_i, v_i)
        jerk = EMERGENCY_JERK if command < -4.0 else MAX_JERK
        a_i += min(max(command - a_i, -jerk * DT), jerk * DT)
        v_next = v_i + a_i * DT
        if (direction > 0 and v_next < 0.0 <= v_i) or (direction < 0 and v_next > 0.0 >= v_i):
            # Comes to rest within this step.
            s[i], v[i], a[i] = s_i, v_i, -v_i / DT
            s_i, v_i, a_i = s_i + 0.5 * v_i * DT, 0.0, 0.0
            continue
        s[i], v[i], a[i] = s_i, v_i, a_i
        s_i += 0.5 * (v_i + v_next) * DT
        v_i = v_next
    return Track.on_path(path, s, v, a)


@dataclass(frozen=True)
class EgoStates:
    """Past/future samples of the ego in its frame at one frame time (float64)."""

    past_xy: np.ndarray  # (16, 2), t = -3.75 ... 0
    past_velocity: np.ndarray  # (16, 2)
    past_acceleration: np.ndarray  # (16, 2)
    future_xy: np.ndarray  # (20, 2), t = 0.25 ... 5.0
    rated_xy: np.ndarray  # (21, 2), t = 0.25 ... 5.25


def ego_states(track: Track, step: int) -> EgoStates:
    past = step + STEPS_PER_STATE * (np.arange(PAST_STEPS) - (PAST_STEPS - 1))
    ahead = step + STEPS_PER_STATE * np.arange(1, RATED_STEPS + 1)
    world_past = np.stack([track.x[past], track.y[past]], axis=1)
    world_ahead = np.stack([track.x[ahead], track.y[ahead]], axis=1)
    past_xy = track.to_local(step, world_past)
    past_xy[-1] = 0.0  # the current rear-axle position is the origin by definition
    rated = track.to_local(step, world_ahead)
    return EgoStates(
        past_xy=past_xy,
        past_velocity=track.rotate_to_local(step, track.world_velocity(past)),
        past_acceleration=track.rotate_to_local(step, track.world_acceleration(past)),
        future_xy=rated[:FUTURE_STEPS],
        rated_xy=rated,
    )


def idm_accel(
    v: float, gap: float, lead_v: float, desired_v: float, headway_s: float = 1.4
) -> float:
    """Intelligent Driver Model: how the ego follows the vehicle ahead."""
    a_max, b_comf, s0 = 1.6, 2.0, 2.5
    desired_gap = s0 + max(v * headway_s + v * (v - lead_v) / (2.0 * np.sqrt(a_max * b_comf)), 0.0)
    free = 1.0 - (max(v, 0.0) / max(desired_v, 0.1)) ** 4
    return a_max * (free - (desired_gap / max(gap, 0.1)) ** 2)


def track_speed(v: float, target: float, accel: float = 1.5, decel: float = 2.0) -> float:
    """Proportional speed keeping within comfortable limits."""
    return min(max(0.9 * (target - v), -decel), accel)


def stop_accel(distance: float, v: float, trigger: float) -> float | None:
    """Braking that ends exactly at ``distance`` once it needs at least ``trigger`` m/s^2.

    None while the stop is still far enough away to keep driving.
    """
    if distance <= 0.3 or (v <= 0.05 and distance < 8.0):
        return -3.0  # at the line, or already waiting before it: hold
    needed = v * v / (2.0 * max(distance - 0.3, 0.05))
    return -min(needed, 8.0) if needed >= trigger else None
