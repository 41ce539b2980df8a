"""Topic names, message types and frame ids of a silog log (docs/SCHEMA.md explains each)."""

from __future__ import annotations

TF_STATIC = "/tf_static"
TF = "/tf"
EGO_STATE = "/ego/state"
EGO_FUTURE = "/ego/future"
EGO_FUTURE_PATH = "/ego/future_path"
EGO_MARKER = "/ego/marker"
WOD_ROUTE = "/wod/route"
WOD_RATED = "/wod/rated_trajectories"
LABEL_CLIP = "/label/clip"

ODOM_FRAME = "odom"
BASE_FRAME = "base_link"

TYPES: dict[str, str] = {
    TF_STATIC: "tf2_msgs/msg/TFMessage",
    TF: "tf2_msgs/msg/TFMessage",
    EGO_STATE: "silog_msgs/msg/EgoState",
    EGO_FUTURE: "silog_msgs/msg/EgoTrajectory",
    EGO_FUTURE_PATH: "nav_msgs/msg/Path",
    EGO_MARKER: "visualization_msgs/msg/Marker",
    WOD_ROUTE: "silog_msgs/msg/RouteCommand",
    WOD_RATED: "silog_msgs/msg/RatedTrajectories",
    LABEL_CLIP: "silog_msgs/msg/ClipLabel",
}
IMAGE_TYPE = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO_TYPE = "sensor_msgs/msg/CameraInfo"


def camera_image_topic(camera: str) -> str:
    return f"/camera/{camera}/image"


def camera_info_topic(camera: str) -> str:
    return f"/camera/{camera}/camera_info"


def camera_frame(camera: str) -> str:
    """The ROS optical frame of a camera (z forward, x right, y down)."""
    return f"camera_{camera}_optical"
