"""The topics a mapping names, each with the role it plays and the message types it may carry."""

from __future__ import annotations

from dataclasses import dataclass

from rosbags.highlevel import AnyReader
from rosbags.interfaces import Connection

from silog.converters.rosbag.errors import MessageTypeError, MissingTopicError
from silog.converters.rosbag.mapping import BagMapping

IMAGE_TYPES = ("sensor_msgs/msg/CompressedImage", "sensor_msgs/msg/Image")
CAMERA_INFO_TYPES = ("sensor_msgs/msg/CameraInfo",)
ODOMETRY_TYPES = ("nav_msgs/msg/Odometry",)
POSE_TYPES = ("geometry_msgs/msg/PoseStamped",)
TF_TYPES = ("tf2_msgs/msg/TFMessage", "tf/msg/tfMessage")  # the second: old ROS 1 bags
ROUTE_TYPES = ("std_msgs/msg/String",)


@dataclass(frozen=True)
class TopicRole:
    topic: str
    what: str  # for error messages: "camera front", "odometry"
    types: tuple[str, ...]


def topic_roles(mapping: BagMapping) -> list[TopicRole]:
    roles = []
    for camera in mapping.cameras:
        roles.append(TopicRole(camera.topic, f"camera {camera.name}", IMAGE_TYPES))
        if camera.camera_info:
            roles.append(
                TopicRole(camera.camera_info, f"camera_info of {camera.name}", CAMERA_INFO_TYPES)
            )
    ego_types = ODOMETRY_TYPES if mapping.odometry else POSE_TYPES
    roles.append(TopicRole(mapping.ego_topic, "ego motion", ego_types))
    if mapping.tf:
        roles.append(TopicRole(mapping.tf, "tf", TF_TYPES))
    if mapping.tf_static:
        roles.append(TopicRole(mapping.tf_static, "tf_static", TF_TYPES))
    if mapping.route:
        roles.append(TopicRole(mapping.route, "route", ROUTE_TYPES))
    return roles


def mapped_connections(reader: AnyReader, mapping: BagMapping, label: str) -> list[Connection]:
    """Every connection of a mapped topic, after checking each topic exists with a right type."""
    by_topic: dict[str, list[Connection]] = {}
    for connection in reader.connections:
        by_topic.setdefault(connection.topic, []).append(connection)
    chosen: list[Connection] = []
    for role in topic_roles(mapping):
        found = by_topic.get(role.topic)
        if not found:
            have = ", ".join(sorted(by_topic)[:20]) or "no topics"
            raise MissingTopicError(
                f"{label}: topic {role.topic} ({role.what}) is not in the bag; it has {have}"
            )
        wrong = sorted({c.msgtype for c in found if c.msgtype not in role.types})
        if wrong:
            raise MessageTypeError(
                f"{label}: topic {role.topic} ({role.what}) carries {wrong[0]}, expected "
                f"{' or '.join(role.types)}"
            )
        chosen.extend(c for c in found if c not in chosen)
    return chosen
