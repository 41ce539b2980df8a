"""One frame of a log, written the same way by every dataset adapter.

A :class:`Frame` is what an adapter knows of one 10 Hz frame, as plain values; the
:class:`FrameWriter` writes it at its log time ``t``: each camera's JPEG on
``/camera/<name>/image`` and its calibration on ``/camera/<name>/camera_info`` (where the
camera has one), the frame's static transforms on ``/tf_static`` (where it brings any), the
``odom -> base_link`` transform on ``/tf``, ``/ego/state``, the routing command on
``/wod/route``, the logged future on ``/ego/future`` and as a path on ``/ego/future_path``
(where the frame has one), the rated trajectories on ``/wod/rated`` (where it has any), and the
ego box on ``/ego/marker``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from silog.logformat import ros_builders as ros
from silog.logformat import topics
from silog.logformat.clips import FRONT_CAMERAS
from silog.logformat.frames import RouteIntent
from silog.logformat.log_writer import LogWriter
from silog.logformat.messages import message_class, serialize
from silog.logformat.stamped_cdr import TrailingBytesTemplate, restamp
from silog.logformat.trajectory import (
    STATE_RATE_HZ,
    STATE_STEP_NS,
    TrajectoryStates,
    ego_trajectory,
)

# A passenger car around the rear-axle origin, for viewers' 3D panels.
EGO_BOX_CENTER = (1.4, 0.0, 0.8)
EGO_BOX_SIZE = (4.8, 2.0, 1.6)


@dataclass(frozen=True)
class EgoPose:
    """Where the ego is in ``odom`` at the frame: position on the ground and heading (rad)."""

    x: float
    y: float
    yaw: float


@dataclass(frozen=True)
class CameraImage:
    """One camera's image of a frame.

    ``name``: the camera's name in the log's topics and frame ids (``front``, ``front_left``;
    the planner and the annotators look for :data:`~silog.logformat.clips.FRONT_CAMERAS`).
    ``jpeg``: the image, JPEG bytes written as they are. ``info``: the camera's
    ``sensor_msgs/msg/CameraInfo`` serialized (CDR, with any stamp: it is re-stamped to the
    frame), or None for a camera without calibration."""

    name: str
    jpeg: bytes
    info: bytes | None = None


@dataclass(frozen=True)
class Frame:
    """One frame, with every state in the ego frame (``base_link``) at the frame.

    ``name`` is ``<sequence id>-<index>`` (:func:`~silog.logformat.frames.frame_name`) and ``t``
    the log time in ns. ``past`` holds the WOD-E2E past states (positions, velocities and
    accelerations at 4 Hz, t = -3.75 ... 0 s; speed and acceleration at the frame are read off
    its last state), ``future`` the logged future positions (t = 0.25 ... 5 s) or None where the
    data ends too soon, ``rated`` any rated trajectories. ``static_transforms``: ``geometry_msgs/
    msg/TransformStamped`` messages for ``/tf_static``, every static transform of the log at once
    (a reader keeps only the latest), on the frames where they change. ``clip``: the frame
    anchors a clip (:func:`~silog.logformat.clips.is_clip_anchor`) for the annotator, which sees
    ``label_images`` (default: the front cameras among ``cameras``)."""

    name: str
    index: int
    t: int
    pose: EgoPose
    yaw_rate: float  # rad/s, counter-clockwise
    route: RouteIntent
    past: TrajectoryStates
    future: TrajectoryStates | None = None
    rated: Sequence[TrajectoryStates] = ()
    cameras: Sequence[CameraImage] = ()
    static_transforms: Sequence[object] = ()
    clip: bool = False
    label_images: Mapping[str, bytes] | None = None

    @property
    def has_future(self) -> bool:
        return self.future is not None and len(self.future) > 0

    def front_images(self) -> dict[str, bytes]:
        """What the annotator sees of the frame: camera name -> JPEG."""
        if self.label_images is not None:
            return dict(self.label_images)
        images = {camera.name: camera.jpeg for camera in self.cameras}
        return {name: images[name] for name in FRONT_CAMERAS if name in images}


class FrameWriter:
    """Writes frames into one log."""

    def __init__(self, log: LogWriter) -> None:
        self.log = log
        # Serialized once, re-stamped per frame (silog.logformat.stamped_cdr): the hot path.
        self._marker_cdr = serialize(ego_marker(0), topics.TYPES[topics.EGO_MARKER])
        self._image_templates: dict[str, TrailingBytesTemplate] = {}

    def write(self, frame: Frame) -> None:
        t = frame.t
        for camera in frame.cameras:
            self.log.write_raw(
                topics.camera_image_topic(camera.name),
                topics.IMAGE_TYPE,
                t,
                self._image_template(camera.name).fill(t, camera.jpeg),
            )
            if camera.info is not None:
                self.log.write_raw(
                    topics.camera_info_topic(camera.name),
                    topics.CAMERA_INFO_TYPE,
                    t,
                    restamp(camera.info, t),
                )
        if frame.static_transforms:
            self._write(topics.TF_STATIC, t, ros.tf_message(list(frame.static_transforms)))
        pose = frame.pose
        self._write(
            topics.TF,
            t,
            ros.tf_message(
                [
                    ros.transform_stamped(
                        t,
                        topics.ODOM_FRAME,
                        topics.BASE_FRAME,
                        (pose.x, pose.y, 0.0),
                        ros.quaternion_from_yaw(pose.yaw),
                    )
                ]
            ),
        )
        self._write(topics.EGO_STATE, t, ego_state(frame))
        self._write(topics.WOD_ROUTE, t, route_message(frame.route, t))
        future = frame.future
        if future is not None and frame.has_future:
            self._write(
                topics.EGO_FUTURE, t, ego_trajectory(future, t, time_offset=1.0 / STATE_RATE_HZ)
            )
            self._write(
                topics.EGO_FUTURE_PATH,
                t,
                ros.path(
                    t, topics.BASE_FRAME, future.pos_x, future.pos_y, future.pos_z, STATE_STEP_NS
                ),
            )
        if frame.rated:
            self._write(topics.WOD_RATED, t, rated_trajectories(frame.rated, t))
        self.log.write_raw(
            topics.EGO_MARKER, topics.TYPES[topics.EGO_MARKER], t, restamp(self._marker_cdr, t)
        )

    def _write(self, topic: str, t: int, message: object) -> None:
        self.log.write(topic, topics.TYPES[topic], t, message)

    def _image_template(self, camera: str) -> TrailingBytesTemplate:
        template = self._image_templates.get(camera)
        if template is None:
            empty = message_class(topics.IMAGE_TYPE)(
                header=ros.header(0, topics.camera_frame(camera)),
                format="jpeg",
                data=np.zeros(0, dtype=np.uint8),
            )
            template = TrailingBytesTemplate(serialize(empty, topics.IMAGE_TYPE))
            self._image_templates[camera] = template
        return template


def ego_state(frame: Frame) -> object:
    """``/ego/state``: speed and forward acceleration from the last past state (0 without one),
    the yaw rate, and the past."""
    past, t = frame.past, frame.t
    return message_class(topics.TYPES[topics.EGO_STATE])(
        header=ros.header(t, topics.BASE_FRAME),
        frame_name=frame.name,
        frame_index=frame.index,
        speed=float(math.hypot(past.vel_x[-1], past.vel_y[-1])) if len(past.vel_x) else 0.0,
        accel=float(past.accel_x[-1]) if len(past.accel_x) else 0.0,
        yaw_rate=float(frame.yaw_rate),
        past=ego_trajectory(past, t, time_offset=-(len(past) - 1) / STATE_RATE_HZ),
    )


def route_message(route: RouteIntent, t: int) -> object:
    return message_class(topics.TYPES[topics.WOD_ROUTE])(
        header=ros.header(t, topics.BASE_FRAME), command=int(route), name=route.name
    )


def rated_trajectories(rated: Sequence[TrajectoryStates], t: int) -> object:
    rated_type = message_class("silog_msgs/msg/RatedTrajectory")
    return message_class(topics.TYPES[topics.WOD_RATED])(
        header=ros.header(t, topics.BASE_FRAME),
        trajectories=[
            rated_type(
                score=float(r.preference_score),
                time_step=1.0 / STATE_RATE_HZ,
                pos_x=r.pos_x,
                pos_y=r.pos_y,
                pos_z=r.pos_z,
            )
            for r in rated
        ],
    )


def ego_marker(t: int) -> object:
    marker = message_class(topics.TYPES[topics.EGO_MARKER])
    color = message_class("std_msgs/msg/ColorRGBA")
    return marker(
        header=ros.header(t, topics.BASE_FRAME),
        ns="ego",
        id=0,
        type=marker.CUBE,
        action=marker.ADD,
        pose=ros.pose(*EGO_BOX_CENTER, 0.0),
        scale=ros.vector3(*EGO_BOX_SIZE),
        color=color(r=0.1, g=0.45, b=0.9, a=0.8),
        lifetime=message_class("builtin_interfaces/msg/Duration")(sec=0, nanosec=0),
        frame_locked=True,
        points=[],
        colors=[],
        texture_resource="",
        texture=message_class("sensor_msgs/msg/CompressedImage")(
            header=ros.header(0, ""), format="", data=np.zeros(0, dtype=np.uint8)
        ),
        uv_coordinates=[],
        text="",
        mesh_resource="",
        mesh_file=message_class("visualization_msgs/msg/MeshFile")(
            filename="", data=np.zeros(0, dtype=np.uint8)
        ),
        mesh_use_embedded_materials=False,
    )
