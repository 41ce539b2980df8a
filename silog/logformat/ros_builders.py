"""Small constructors for the standard ROS 2 messages silog writes."""

from __future__ import annotations

import math

import numpy as np

from silog.logformat.messages import message_class


def stamp(t_ns: int) -> object:
    return message_class("builtin_interfaces/msg/Time")(
        sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000
    )


def header(t_ns: int, frame_id: str) -> object:
    return message_class("std_msgs/msg/Header")(stamp=stamp(t_ns), frame_id=frame_id)


def quaternion_from_matrix(rotation: np.ndarray) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a 3x3 rotation matrix; w kept non-negative."""
    m = rotation
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0:
        s = 2.0 * math.sqrt(trace + 1.0)
        q = ((m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s)
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = (0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s)
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = ((m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = ((m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s)
    x, y, z, w = (float(v) for v in q)
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    sign = -1.0 if w < 0 else 1.0
    return (sign * x / norm, sign * y / norm, sign * z / norm, sign * w / norm)


def quaternion_from_yaw(yaw: float) -> tuple[float, float, float, float]:
    return (0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0))


def quaternion(q: tuple[float, float, float, float]) -> object:
    return message_class("geometry_msgs/msg/Quaternion")(x=q[0], y=q[1], z=q[2], w=q[3])


def vector3(x: float, y: float, z: float) -> object:
    return message_class("geometry_msgs/msg/Vector3")(x=float(x), y=float(y), z=float(z))


def point(x: float, y: float, z: float) -> object:
    return message_class("geometry_msgs/msg/Point")(x=float(x), y=float(y), z=float(z))


def transform_stamped(
    t_ns: int,
    parent: str,
    child: str,
    translation: tuple[float, float, float],
    rotation: tuple[float, float, float, float],
) -> object:
    transform = message_class("geometry_msgs/msg/Transform")(
        translation=vector3(*translation), rotation=quaternion(rotation)
    )
    return message_class("geometry_msgs/msg/TransformStamped")(
        header=header(t_ns, parent), child_frame_id=child, transform=transform
    )


def tf_message(transforms: list[object]) -> object:
    return message_class("tf2_msgs/msg/TFMessage")(transforms=transforms)


def pose(x: float, y: float, z: float, yaw: float) -> object:
    return message_class("geometry_msgs/msg/Pose")(
        position=point(x, y, z), orientation=quaternion(quaternion_from_yaw(yaw))
    )


def path(
    t_ns: int, frame_id: str, xs: np.ndarray, ys: np.ndarray, zs: np.ndarray | None, step_ns: int
) -> object:
    """A nav_msgs/Path through the points, each pose facing along the path."""
    n = len(xs)
    zs = np.zeros(n) if zs is None or len(zs) != n else zs
    all_x = np.concatenate([[0.0], xs])
    all_y = np.concatenate([[0.0], ys])
    headings = np.arctan2(np.diff(all_y), np.diff(all_x)) if n else np.zeros(0)
    pose_stamped = message_class("geometry_msgs/msg/PoseStamped")
    poses = [
        pose_stamped(
            header=header(t_ns + (k + 1) * step_ns, frame_id),
            pose=pose(xs[k], ys[k], zs[k], float(headings[k])),
        )
        for k in range(n)
    ]
    return message_class("nav_msgs/msg/Path")(header=header(t_ns, frame_id), poses=poses)
