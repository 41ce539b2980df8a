"""The 8-camera rig: mounts, calibrations in Waymo's convention, and the projection model.

Camera axes are Waymo's (x forward along the optical axis, y left, z up); a point projects to
``u = f_u * (-y / x) + c_u``, ``v = f_v * (-z / x) + c_v``. Distortion is zero, so this pinhole
model is exactly what the written calibration describes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from silog.converters.wod.frame import CameraCalibration, CameraName

FRONT_HFOV_DEG = 47.2
GLOBAL_SHUTTER = 5  # the renderer draws an instant, so no rolling-shutter skew
MIN_IMAGE_SIDE = 32

# Real image heights relative to the front camera (972 x 1079): rear-side 587, rear 551.
_HEIGHT_RATIO = {
    CameraName.REAR_LEFT: 587 / 1079,
    CameraName.REAR_RIGHT: 587 / 1079,
    CameraName.REAR: 551 / 1079,
}

# name: (yaw deg, x, y, z, pitch-down deg) of a roof rig; x from the rear axle.
_MOUNTS: dict[CameraName, tuple[float, float, float, float, float]] = {
    CameraName.FRONT: (0.0, 1.72, 0.0, 2.05, 0.8),
    CameraName.FRONT_LEFT: (45.0, 1.62, 0.28, 2.03, 1.2),
    CameraName.FRONT_RIGHT: (-45.0, 1.62, -0.28, 2.03, 1.2),
    CameraName.SIDE_LEFT: (90.0, 1.15, 0.46, 2.0, 2.0),
    CameraName.SIDE_RIGHT: (-90.0, 1.15, -0.46, 2.0, 2.0),
    CameraName.REAR_LEFT: (140.0, -0.25, 0.42, 1.96, 2.5),
    CameraName.REAR: (180.0, -0.42, 0.0, 1.98, 2.5),
    CameraName.REAR_RIGHT: (-140.0, -0.25, -0.42, 1.96, 2.5),
}


def camera_size(camera: CameraName, image_size: tuple[int, int]) -> tuple[int, int]:
    width, height = image_size
    return width, max(round(height * _HEIGHT_RATIO.get(camera, 1.0)), 1)


def _rotation(yaw: float, pitch_down: float, roll: float) -> np.ndarray:
    """Camera -> vehicle rotation: yaw about z, then pitch (positive tilts x down), then roll."""
    cy, sy = np.cos(yaw), np.sin(yaw)
    cp, sp = np.cos(pitch_down), np.sin(pitch_down)
    cr, sr = np.cos(roll), np.sin(roll)
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return rz @ ry @ rx


@dataclass(frozen=True, eq=False)
class Camera:
    calibration: CameraCalibration

    @property
    def name(self) -> CameraName:
        return self.calibration.name

    @property
    def size(self) -> tuple[int, int]:
        return self.calibration.width, self.calibration.height

    @property
    def rotation(self) -> np.ndarray:
        return self.calibration.extrinsic[:3, :3]

    @property
    def position(self) -> np.ndarray:
        return self.calibration.extrinsic[:3, 3]

    def to_camera(self, vehicle_points: np.ndarray) -> np.ndarray:
        """Vehicle frame -> camera frame (rows are points)."""
        return (vehicle_points - self.position) @ self.rotation

    def project(self, camera_points: np.ndarray) -> np.ndarray:
        """Camera-frame points with x > 0 -> pixel (u, v)."""
        f_u, f_v, c_u, c_v = self.calibration.intrinsic[:4]
        x = camera_points[:, 0]
        return np.stack(
            [f_u * (-camera_points[:, 1] / x) + c_u, f_v * (-camera_points[:, 2] / x) + c_v], axis=1
        )


def camera_rig(image_size: tuple[int, int], rng: np.random.Generator) -> list[Camera]:
    """One vehicle's rig; ``rng`` adds the small mounting tolerances a real calibration shows."""
    width, _ = image_size
    focal = width / 2 / np.tan(np.radians(FRONT_HFOV_DEG / 2))
    rig = []
    for name, (yaw, x, y, z, pitch) in _MOUNTS.items():
        w, h = camera_size(name, image_size)
        jitter = rng.normal(0.0, 1.0, 6)
        extrinsic = np.eye(4)
        extrinsic[:3, :3] = _rotation(
            np.radians(yaw + 0.25 * jitter[0]),
            np.radians(pitch + 0.2 * jitter[1]),
            np.radians(0.15 * jitter[2]),
        )
        extrinsic[:3, 3] = (x + 0.01 * jitter[3], y + 0.01 * jitter[4], z + 0.01 * jitter[5])
        f = focal * (1.0 + 0.002 * float(rng.normal()))
        intrinsic = [
            f,
            f,
            w / 2 + float(rng.normal(0.0, 0.3)),
            h / 2 + float(rng.normal(0.0, 0.3)),
            0,
            0,
            0,
            0,
            0,
        ]
        rig.append(Camera(CameraCalibration(name, intrinsic, extrinsic, w, h, GLOBAL_SHUTTER)))
    return rig
