"""One WOD-E2E frame -> one frame of a silog log (:class:`silog.logformat.frame_writer.Frame`).

Log time is the frame index at 10 Hz (WOD-E2E zeroes every timestamp field), so a frame's time
also names it. JPEG bytes are forwarded untouched; calibrations are matched to images by camera
name; extrinsics go on /tf_static in the ROS optical-frame convention.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence, Set

import numpy as np

from silog.converters.interface import CameraImage, EgoPose, Frame
from silog.converters.wod.frame import FRAME_RATE_HZ, CameraCalibration, CameraName, WodFrame
from silog.converters.wod.issues import InputIssue, IssueKind
from silog.converters.wod.odometry import OdometryIntegrator
from silog.logformat import ros_builders as ros
from silog.logformat import topics
from silog.logformat.clips import FRONT_CAMERAS, is_clip_anchor
from silog.logformat.messages import message_class, serialize
from silog.logformat.trajectory import STATE_RATE_HZ, TrajectoryStates

FRAME_PERIOD_NS = int(1e9 / FRAME_RATE_HZ)

# Columns are the ROS optical axes (x right, y down, z forward) in Waymo camera axes
# (x forward, y left, z up): T_vehicle_optical = T_vehicle_camera @ OPTICAL_IN_WAYMO_CAMERA.
OPTICAL_IN_WAYMO_CAMERA = np.array(
    [[0.0, 0.0, 1.0, 0.0], [-1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
)


def frame_time_ns(index: int) -> int:
    return index * FRAME_PERIOD_NS


class FrameBuilder:
    """Turns the WOD-E2E frames of one sequence, given in index order, into log frames."""

    def __init__(
        self,
        cameras: Sequence[CameraName],
        report: Callable[[InputIssue], None],
        extra_anchors: Set[int] = frozenset(),
    ) -> None:
        """``extra_anchors``: frame indices that anchor a clip off the 2 Hz grid (the
        submission frame, see :func:`silog.logformat.clips.extra_anchors`)."""
        self.cameras = frozenset(cameras)
        self.report = report
        self.extra_anchors = frozenset(extra_anchors)
        self.odometry = OdometryIntegrator()
        # Serialized once per calibration, re-stamped per frame: the hot path of a split.
        self._camera_infos: dict[CameraName, tuple[CameraCalibration, bytes]] = {}
        self._static_extrinsics: dict[CameraName, np.ndarray] = {}

    def frame(self, frame: WodFrame, source: str, offset: int) -> Frame:
        index = frame.index
        t = frame_time_ns(index)
        cameras, static = self._cameras(frame, t, source, offset)
        pose = self.odometry.update(index, frame.past)
        # A rated frame is a clip too, so a plan exists where the Rater Feedback Score is taken.
        clip = is_clip_anchor(index, self.extra_anchors) or bool(frame.rated_trajectories)
        return Frame(
            name=frame.name,
            index=index,
            t=t,
            pose=EgoPose(pose.x, pose.y, pose.yaw),
            yaw_rate=_yaw_rate(frame.past),
            route=frame.intent,
            past=frame.past,
            future=frame.future,
            rated=frame.rated_trajectories,
            cameras=cameras,
            static_transforms=static,
            clip=clip,
            # The annotator sees every front camera of the record, whichever the log keeps.
            label_images={
                image.name.slug: image.jpeg
                for image in frame.images
                if image.name.slug in FRONT_CAMERAS
            }
            if clip
            else None,
        )

    def _cameras(
        self, frame: WodFrame, t: int, source: str, offset: int
    ) -> tuple[list[CameraImage], list[object]]:
        """The frame's images of the chosen cameras, and every camera's static transform
        where one of them changed (sent whole: a reader keeping only the latest /tf_static
        still has every camera)."""
        images: list[CameraImage] = []
        changed = False
        for image in frame.images:
            if image.name not in self.cameras:
                continue
            calibration = frame.calibration_for(image.name)
            if calibration is None:
                self.report(
                    InputIssue(
                        IssueKind.IMAGE_WITHOUT_CALIBRATION,
                        source,
                        f"camera {image.name.name} has an image but no calibration; image skipped",
                        offset,
                        frame.name,
                    )
                )
                continue
            previous = self._static_extrinsics.get(image.name)
            if previous is None or not np.array_equal(previous, calibration.extrinsic):
                self._static_extrinsics[image.name] = calibration.extrinsic
                changed = True
            images.append(
                CameraImage(image.name.slug, image.jpeg, self._camera_info_cdr(calibration))
            )
        static = (
            [
                _static_camera_transform(name, extrinsic, t)
                for name, extrinsic in sorted(self._static_extrinsics.items())
            ]
            if changed
            else []
        )
        return images, static

    def _camera_info_cdr(self, calibration: CameraCalibration) -> bytes:
        cached = self._camera_infos.get(calibration.name)
        if cached is None or cached[0] != calibration:
            frame_id = topics.camera_frame(calibration.name.slug)
            cdr = serialize(camera_info(calibration, 0, frame_id), topics.CAMERA_INFO_TYPE)
            cached = self._camera_infos[calibration.name] = (calibration, cdr)
        return cached[1]


def camera_info(calibration: CameraCalibration, t: int, frame_id: str) -> object:
    f_u, f_v, c_u, c_v, k1, k2, p1, p2, k3 = calibration.intrinsic.tolist()
    return message_class(topics.CAMERA_INFO_TYPE)(
        header=ros.header(t, frame_id),
        height=calibration.height,
        width=calibration.width,
        distortion_model="plumb_bob",
        d=np.array([k1, k2, p1, p2, k3], dtype=np.float64),
        k=np.array([f_u, 0.0, c_u, 0.0, f_v, c_v, 0.0, 0.0, 1.0]),
        r=np.eye(3).reshape(9),
        p=np.array([f_u, 0.0, c_u, 0.0, 0.0, f_v, c_v, 0.0, 0.0, 0.0, 1.0, 0.0]),
        binning_x=0,
        binning_y=0,
        roi=message_class("sensor_msgs/msg/RegionOfInterest")(
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
        ),
    )


def _static_camera_transform(name: CameraName, extrinsic: np.ndarray, t: int) -> object:
    optical = extrinsic @ OPTICAL_IN_WAYMO_CAMERA
    return ros.transform_stamped(
        t,
        topics.BASE_FRAME,
        topics.camera_frame(name.slug),
        tuple(float(v) for v in optical[:3, 3]),
        ros.quaternion_from_matrix(optical[:3, :3]),
    )


def _yaw_rate(past: TrajectoryStates) -> float:
    if len(past) < 3:
        return 0.0
    dx, dy = (
        np.diff(past.pos_x[-3:].astype(np.float64)),
        np.diff(past.pos_y[-3:].astype(np.float64)),
    )
    if np.hypot(dx, dy).min() < 0.05:  # standing (almost) still: heading is unobservable
        return 0.0
    turn = math.atan2(
        math.sin(math.atan2(dy[1], dx[1]) - math.atan2(dy[0], dx[0])),
        math.cos(math.atan2(dy[1], dx[1]) - math.atan2(dy[0], dx[0])),
    )
    return turn * STATE_RATE_HZ
