"""Ego poses in a fixed ``odom`` frame, rebuilt from the per-frame past states.

WOD-E2E has no world poses: every frame carries its own 4 Hz past in the current ego frame. The
motion between two frames is the rigid transform that best aligns the earlier frame's past with
the later frame's (2-D Kabsch on the samples they share in time), so headings never come from
velocity vectors, which the dataset leaves unreliable, and reversing needs no special case.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from silog.converters.wod.frame import FRAME_RATE_HZ
from silog.logformat.trajectory import STATE_RATE_HZ, TrajectoryStates

# Below this spread of the shared samples (metres) the ego stood still: rotation is unobservable.
_MIN_SPREAD_M = 0.05


@dataclass(frozen=True)
class Pose2D:
    x: float = 0.0
    y: float = 0.0
    yaw: float = 0.0

    def compose(self, other: Pose2D) -> Pose2D:
        """``self * other``: ``other`` expressed in this pose's frame, mapped to the parent."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return Pose2D(
            self.x + c * other.x - s * other.y,
            self.y + s * other.x + c * other.y,
            _wrap(self.yaw + other.yaw),
        )

    def inverse(self) -> Pose2D:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return Pose2D(-(c * self.x + s * self.y), s * self.x - c * self.y, -self.yaw)


def _wrap(angle: float) -> float:
    return math.atan2(math.sin(angle), math.cos(angle))


def _past_times(n: int) -> np.ndarray:
    """Sample times of an n-step past ending at t = 0."""
    return (np.arange(n) - (n - 1)) / STATE_RATE_HZ


def relative_motion(earlier: TrajectoryStates, later: TrajectoryStates, dt: float) -> Pose2D | None:
    """Pose of the ``later`` ego frame expressed in the ``earlier`` one, ``dt`` seconds apart.

    None when the pasts share fewer than two samples in time (a gap longer than the history).
    """
    if len(earlier) < 2 or len(later) < 2:
        return None
    t_later = _past_times(len(later))
    t_in_earlier = t_later + dt  # the same instants on the earlier frame's clock
    shared = t_in_earlier <= 0.0
    if shared.sum() < 2:
        return None
    t_earlier = _past_times(len(earlier))
    inside = shared & (t_in_earlier >= t_earlier[0])
    if inside.sum() < 2:
        return None
    src = np.stack(
        [
            _catmull_rom(t_in_earlier[inside], t_earlier, earlier.pos_x),
            _catmull_rom(t_in_earlier[inside], t_earlier, earlier.pos_y),
        ],
        axis=1,
    )
    dst = np.stack([later.pos_x[inside], later.pos_y[inside]], axis=1).astype(np.float64)
    # Find R, t with dst ~ R @ src + t: maps earlier-frame coordinates into the later frame.
    src_mean, dst_mean = src.mean(axis=0), dst.mean(axis=0)
    a, b = src - src_mean, dst - dst_mean
    if np.sqrt((a**2).sum(axis=1)).max() < _MIN_SPREAD_M:
        yaw = 0.0
    else:
        h = a.T @ b
        yaw = math.atan2(h[0, 1] - h[1, 0], h[0, 0] + h[1, 1])
    c, s = math.cos(yaw), math.sin(yaw)
    tx = dst_mean[0] - (c * src_mean[0] - s * src_mean[1])
    ty = dst_mean[1] - (s * src_mean[0] + c * src_mean[1])
    earlier_in_later = Pose2D(float(tx), float(ty), yaw)
    return earlier_in_later.inverse()


def _catmull_rom(t: np.ndarray, samples_t: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Cubic interpolation of uniformly sampled ``values``: linear interpolation cuts the
    corners of a curve, and the error would accumulate along the chained poses."""
    v = values.astype(np.float64)
    padded = np.concatenate([[2 * v[0] - v[1]], v, [2 * v[-1] - v[-2]]])
    step = samples_t[1] - samples_t[0]
    position = np.clip((t - samples_t[0]) / step, 0.0, len(v) - 1.0)
    i = np.minimum(position.astype(int), len(v) - 2)
    u = position - i
    p0, p1, p2, p3 = padded[i], padded[i + 1], padded[i + 2], padded[i + 3]
    return 0.5 * (
        2 * p1
        + (p2 - p0) * u
        + (2 * p0 - 5 * p1 + 4 * p2 - p3) * u**2
        + (3 * p1 - p0 - 3 * p2 + p3) * u**3
    )


class OdometryIntegrator:
    """Chains frame-to-frame motions into ``odom -> base_link`` poses; the first frame is the
    origin. After a gap too long to bridge the pose is held, and ``breaks`` counts it."""

    def __init__(self) -> None:
        self.pose = Pose2D()
        self._previous: tuple[int, TrajectoryStates] | None = None
        self.breaks = 0

    def update(self, index: int, past: TrajectoryStates) -> Pose2D:
        if self._previous is not None:
            previous_index, previous_past = self._previous
            motion = relative_motion(previous_past, past, (index - previous_index) / FRAME_RATE_HZ)
            if motion is None:
                self.breaks += 1
            else:
                self.pose = self.pose.compose(motion)
        self._previous = (index, past)
        return self.pose
