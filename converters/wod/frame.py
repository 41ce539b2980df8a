"""Plain typed records for one WOD-E2E frame (the decoded subset of ``E2EDFrame``).

These are what the reader yields and what the synthetic generator builds; the wire format lives
in :mod:`silog.converters.wod.codec`. Trajectory arrays are float32, as on the wire, so a round
trip is bit-exact.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np

from silog.logformat.frames import RouteIntent, split_frame_name
from silog.logformat.trajectory import TrajectoryStates

FRAME_RATE_HZ = 10.0


class CameraName(enum.IntEnum):
    UNKNOWN = 0
    FRONT = 1
    FRONT_LEFT = 2
    FRONT_RIGHT = 3
    SIDE_LEFT = 4
    SIDE_RIGHT = 5
    REAR_LEFT = 6
    REAR = 7
    REAR_RIGHT = 8

    @property
    def slug(self) -> str:
        """Lower-case name used in topics and frame ids (``front_left``)."""
        return self.name.lower()


@dataclass(eq=False)
class CameraCalibration:
    """Intrinsics ``[f_u, f_v, c_u, c_v, k1, k2, p1, p2, k3]`` at the stored image size and the
    4x4 camera-to-vehicle extrinsic in Waymo's camera axes (x forward, y left, z up)."""

    name: CameraName
    intrinsic: np.ndarray
    extrinsic: np.ndarray
    width: int
    height: int
    rolling_shutter_direction: int = 0

    def __post_init__(self) -> None:
        self.name = CameraName(self.name)
        self.intrinsic = np.asarray(self.intrinsic, dtype=np.float64).reshape(9)
        self.extrinsic = np.asarray(self.extrinsic, dtype=np.float64).reshape(4, 4)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, CameraCalibration):
            return NotImplemented
        return (
            self.name == other.name
            and np.array_equal(self.intrinsic, other.intrinsic)
            and np.array_equal(self.extrinsic, other.extrinsic)
            and (self.width, self.height, self.rolling_shutter_direction)
            == (other.width, other.height, other.rolling_shutter_direction)
        )


@dataclass
class CameraImage:
    name: CameraName
    jpeg: bytes

    def __post_init__(self) -> None:
        self.name = CameraName(self.name)


@dataclass
class WodFrame:
    """One ``E2EDFrame``. ``name`` is ``<sequence id>-<frame index>``."""

    name: str
    images: list[CameraImage]
    calibrations: list[CameraCalibration]
    past: TrajectoryStates
    future: TrajectoryStates
    intent: RouteIntent = RouteIntent.UNKNOWN
    preference_trajectories: list[TrajectoryStates] = field(default_factory=list)
    timestamp_micros: int = 0

    @property
    def sequence_id(self) -> str:
        return split_frame_name(self.name)[0]

    @property
    def index(self) -> int:
        return split_frame_name(self.name)[1]

    def calibration_for(self, camera: CameraName) -> CameraCalibration | None:
        """Calibration matched by camera name (never by list position)."""
        for calibration in self.calibrations:
            if calibration.name == camera:
                return calibration
        return None

    @property
    def rated_trajectories(self) -> list[TrajectoryStates]:
        """Rater trajectories with a valid score; the -1 placeholders are left out."""
        return [
            t
            for t in self.preference_trajectories
            if t.preference_score is not None and t.preference_score >= 0
        ]
