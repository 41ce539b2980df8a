"""Ego trajectory states: the parallel float32 arrays of WOD-E2E's ``EgoTrajectoryStates``,
and their ``silog_msgs/msg/EgoTrajectory`` message."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from silog.logformat import ros_builders as ros
from silog.logformat.messages import message_class

STATE_RATE_HZ = 4.0
STATE_STEP_NS = int(1e9 / STATE_RATE_HZ)
# WOD-E2E's states per frame: the past at t = -3.75 ... 0 s, the logged future (and every
# planned or predicted trajectory) at t = 0.25 ... 5 s, origin not included.
PAST_STEPS = 16
FUTURE_STEPS = 20
EGO_TRAJECTORY_TYPE = "silog_msgs/msg/EgoTrajectory"


def _f32(values: object) -> np.ndarray:
    return np.asarray(values, dtype=np.float32).reshape(-1)


@dataclass
class TrajectoryStates:
    """``EgoTrajectoryStates``: parallel float32 arrays; absent fields are empty arrays."""

    pos_x: np.ndarray = field(default_factory=lambda: _f32([]))
    pos_y: np.ndarray = field(default_factory=lambda: _f32([]))
    pos_z: np.ndarray = field(default_factory=lambda: _f32([]))
    vel_x: np.ndarray = field(default_factory=lambda: _f32([]))
    vel_y: np.ndarray = field(default_factory=lambda: _f32([]))
    accel_x: np.ndarray = field(default_factory=lambda: _f32([]))
    accel_y: np.ndarray = field(default_factory=lambda: _f32([]))
    preference_score: float | None = None

    ARRAY_FIELDS = ("pos_x", "pos_y", "pos_z", "vel_x", "vel_y", "accel_x", "accel_y")

    def __post_init__(self) -> None:
        for name in self.ARRAY_FIELDS:
            setattr(self, name, _f32(getattr(self, name)))

    def __len__(self) -> int:
        return len(self.pos_x)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, TrajectoryStates):
            return NotImplemented
        same_arrays = all(
            np.array_equal(getattr(self, n), getattr(other, n)) for n in self.ARRAY_FIELDS
        )
        return same_arrays and self.preference_score == other.preference_score


def ego_trajectory(
    states: TrajectoryStates, t: int, *, time_offset: float, frame_id: str = "base_link"
) -> object:
    """The message of ``states`` sampled at 4 Hz, the first sample ``time_offset`` s after t."""
    return message_class(EGO_TRAJECTORY_TYPE)(
        header=ros.header(t, frame_id),
        time_step=1.0 / STATE_RATE_HZ,
        time_offset=time_offset,
        **{name: getattr(states, name) for name in TrajectoryStates.ARRAY_FIELDS},
    )


def states_from_message(message: object) -> TrajectoryStates:
    return TrajectoryStates(
        **{name: np.asarray(getattr(message, name)) for name in TrajectoryStates.ARRAY_FIELDS}
    )
