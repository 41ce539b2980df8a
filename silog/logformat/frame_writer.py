"""One frame's ego channels, written the same way by every dataset adapter.

Per frame, at its log time ``t``: the ``odom -> base_link`` transform on ``/tf``,
``/ego/state``, the routing command on ``/wod/route``, the logged future on ``/ego/future``
and as a path on ``/ego/future_path`` (where the frame has one), the rated trajectories on
``/wod/rated`` (where it has any), and the ego box on ``/ego/marker``. An adapter builds the
``/ego/state`` message itself (how speed and yaw rate are found depends on its data) and hands
over the rest as plain values.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from silog.logformat import ros_builders as ros
from silog.logformat import topics
from silog.logformat.frames import RouteIntent
from silog.logformat.log_writer import LogWriter
from silog.logformat.messages import message_class, serialize
from silog.logformat.stamped_cdr import restamp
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


class FrameWriter:
    """Writes each frame's ego channels into one log."""

    def __init__(self, log: LogWriter) -> None:
        self.log = log
        # Serialized once, re-stamped per frame.
        self._marker_cdr = serialize(ego_marker(0), topics.TYPES[topics.EGO_MARKER])

    def write(
        self,
        t: int,
        pose: EgoPose,
        ego_state: object,
        route: RouteIntent,
        future: TrajectoryStates | None,
        rated: Sequence[TrajectoryStates] = (),
    ) -> bool:
        """Write the frame's ego channels at ``t``; returns whether a future was written."""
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
        self._write(topics.EGO_STATE, t, ego_state)
        self._write(topics.WOD_ROUTE, t, route_message(route, t))
        has_future = future is not None and len(future) > 0
        if future is not None and has_future:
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
        if rated:
            self._write(topics.WOD_RATED, t, rated_trajectories(rated, t))
        self.log.write_raw(
            topics.EGO_MARKER, topics.TYPES[topics.EGO_MARKER], t, restamp(self._marker_cdr, t)
        )
        return has_future

    def _write(self, topic: str, t: int, message: object) -> None:
        self.log.write(topic, topics.TYPES[topic], t, message)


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
