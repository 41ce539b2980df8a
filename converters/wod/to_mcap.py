"""One WOD-E2E frame -> the messages of a silog log (topics in :mod:`silog.logformat.topics`).

Log time is the frame index at 10 Hz (WOD-E2E zeroes every timestamp field), so a frame's time
also names it. JPEG bytes are forwarded untouched; calibrations are matched to images by camera
name; extrinsics go on /tf_static in the ROS optical-frame convention.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence, Set

import numpy as np

from silog.annotate.label import Annotator
from silog.annotate.writer import ClipLabelWriter
from silog.converters.wod.frame import FRAME_RATE_HZ, CameraCalibration, CameraName, WodFrame
from silog.converters.wod.issues import InputIssue, IssueKind
from silog.converters.wod.odometry import OdometryIntegrator
from silog.logformat import ros_builders as ros
from silog.logformat import topics
from silog.logformat.clips import FRONT_CAMERAS, is_clip_anchor
from silog.logformat.frame_writer import EgoPose, FrameWriter
from silog.logformat.log_writer import LogWriter
from silog.logformat.messages import message_class, serialize
from silog.logformat.stamped_cdr import TrailingBytesTemplate, restamp
from silog.logformat.trajectory import STATE_RATE_HZ, TrajectoryStates, ego_trajectory

FRAME_PERIOD_NS = int(1e9 / FRAME_RATE_HZ)

# Columns are the ROS optical axes (x right, y down, z forward) in Waymo camera axes
# (x forward, y left, z up): T_vehicle_optical = T_vehicle_camera @ OPTICAL_IN_WAYMO_CAMERA.
OPTICAL_IN_WAYMO_CAMERA = np.array(
    [[0.0, 0.0, 1.0, 0.0], [-1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
)


def frame_time_ns(index: int) -> int:
    return index * FRAME_PERIOD_NS


class SequenceLogBuilder:
    """Writes the frames of one sequence, in index order, into a :class:`LogWriter`."""

    def __init__(
        self,
        log: LogWriter,
        cameras: Sequence[CameraName],
        report: Callable[[InputIssue], None],
        annotator: Annotator | None = None,
        extra_anchors: Set[int] = frozenset(),
    ) -> None:
        """``extra_anchors``: frame indices that anchor a clip off the 2 Hz grid (the
        submission frame, see :func:`silog.logformat.clips.extra_anchors`)."""
        self.log = log
        self.extra_anchors = frozenset(extra_anchors)
        self.labels = ClipLabelWriter(log, annotator) if annotator is not None else None
        # Serialized once, re-stamped per frame (silog.logformat.stamped_cdr): the hot path of
        # a split.
        self._image_templates: dict[str, TrailingBytesTemplate] = {}
        self._camera_infos: dict[CameraName, tuple[CameraCalibration, bytes]] = {}
        self.frame_writer = FrameWriter(log)
        self.cameras = frozenset(cameras)
        self.report = report
        self.odometry = OdometryIntegrator()
        self._static_extrinsics: dict[CameraName, np.ndarray] = {}
        self.frames = 0
        self.images = 0
        self.rated_frames = 0
        self.first_index: int | None = None
        self.last_index: int | None = None

    def add_frame(self, frame: WodFrame, source: str, offset: int) -> None:
        index = frame.index
        t = frame_time_ns(index)
        self.first_index = index if self.first_index is None else self.first_index
        self.last_index = index
        self._write_cameras(frame, t, source, offset)
        self._write_ego(frame, t)
        # A rated frame is a clip too, so a plan exists where the Rater Feedback Score is taken.
        anchored = is_clip_anchor(index, self.extra_anchors) or bool(frame.rated_trajectories)
        if self.labels is not None and anchored:
            self._add_clip(frame, t)
        self.frames += 1

    def _add_clip(self, frame: WodFrame, t: int) -> None:
        assert self.labels is not None
        front = {
            image.name.slug: image.jpeg
            for image in frame.images
            if image.name.slug in FRONT_CAMERAS
        }
        self.labels.add_clip(
            t,
            frame.sequence_id,
            frame.name,
            frame.index,
            frame.intent.name,
            frame.past,
            frame.future,
            front,
        )

    def finish(self) -> None:
        """Write what is only known at the end of the sequence: the clip labels."""
        if self.labels is not None:
            self.labels.finish()

    def _write_cameras(self, frame: WodFrame, t: int, source: str, offset: int) -> None:
        changed: list[CameraCalibration] = []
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
                changed.append(calibration)
            slug = image.name.slug
            self.log.write_raw(
                topics.camera_image_topic(slug),
                topics.IMAGE_TYPE,
                t,
                self._image_template(slug).fill(t, image.jpeg),
            )
            self.log.write_raw(
                topics.camera_info_topic(slug),
                topics.CAMERA_INFO_TYPE,
                t,
                restamp(self._camera_info_cdr(calibration), t),
            )
            self.images += 1
        if changed:
            # Sent whole: a reader keeping only the latest /tf_static still has every camera.
            all_cameras = [
                _static_camera_transform(name, extrinsic, t)
                for name, extrinsic in sorted(self._static_extrinsics.items())
            ]
            self.log.write(
                topics.TF_STATIC, topics.TYPES[topics.TF_STATIC], t, ros.tf_message(all_cameras)
            )

    def _image_template(self, slug: str) -> TrailingBytesTemplate:
        template = self._image_templates.get(slug)
        if template is None:
            empty = message_class(topics.IMAGE_TYPE)(
                header=ros.header(0, topics.camera_frame(slug)),
                format="jpeg",
                data=np.zeros(0, dtype=np.uint8),
            )
            template = TrailingBytesTemplate(serialize(empty, topics.IMAGE_TYPE))
            self._image_templates[slug] = template
        return template

    def _camera_info_cdr(self, calibration: CameraCalibration) -> bytes:
        cached = self._camera_infos.get(calibration.name)
        if cached is None or cached[0] != calibration:
            frame_id = topics.camera_frame(calibration.name.slug)
            cdr = serialize(camera_info(calibration, 0, frame_id), topics.CAMERA_INFO_TYPE)
            cached = self._camera_infos[calibration.name] = (calibration, cdr)
        return cached[1]

    def _write_ego(self, frame: WodFrame, t: int) -> None:
        pose = self.odometry.update(frame.index, frame.past)
        rated = frame.rated_trajectories
        self.frame_writer.write(
            t,
            EgoPose(pose.x, pose.y, pose.yaw),
            ego_state(frame, t),
            frame.intent,
            frame.future,
            rated,
        )
        if rated:
            self.rated_frames += 1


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


def ego_state(frame: WodFrame, t: int) -> object:
    past = frame.past
    speed = float(math.hypot(past.vel_x[-1], past.vel_y[-1])) if len(past.vel_x) else 0.0
    accel = float(past.accel_x[-1]) if len(past.accel_x) else 0.0
    return message_class(topics.TYPES[topics.EGO_STATE])(
        header=ros.header(t, topics.BASE_FRAME),
        frame_name=frame.name,
        frame_index=frame.index,
        speed=speed,
        accel=accel,
        yaw_rate=_yaw_rate(past),
        past=ego_trajectory(past, t, time_offset=-(len(past) - 1) / STATE_RATE_HZ),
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
