"""Topic names, message types and frame ids of a silog log (docs/SCHEMA.md explains each)."""

from __future__ import annotations

import re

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


# Planner output: one namespace per plan run, so several runs (checkpoints, guidance scales,
# forced intents) can sit side by side in one log and be told apart in a viewer.
PLAN_NAMESPACE = "/plan"
PLAN_TRAJECTORY_TYPE = "silog_msgs/msg/PlannedTrajectory"
PLAN_PATH_TYPE = "nav_msgs/msg/Path"
PLAN_REASONING_TYPE = "silog_msgs/msg/PlanReasoning"
PLAN_SWEEP_TYPE = "silog_msgs/msg/IntentSweep"

# A run name becomes a topic segment and a metadata record name: no slashes, spaces or dots.
_RUN_NAME = re.compile(r"[A-Za-z0-9_-]+")


class InvalidRunName(ValueError):
    """A plan run name that cannot be a topic segment."""


def validate_run_name(run: str) -> str:
    if not isinstance(run, str) or _RUN_NAME.fullmatch(run) is None:
        raise InvalidRunName(
            f"invalid plan run name {run!r}: use only letters, digits, '_' and '-' "
            "(it becomes the topic segment /plan/<run>/)"
        )
    return run


def plan_topic_prefix(run: str) -> str:
    """``/plan/<run>/``: every topic of the run starts with it."""
    return f"{PLAN_NAMESPACE}/{validate_run_name(run)}/"


def plan_trajectory_topic(run: str) -> str:
    return plan_topic_prefix(run) + "trajectory"


def plan_path_topic(run: str) -> str:
    return plan_topic_prefix(run) + "path"


def plan_reasoning_topic(run: str) -> str:
    return plan_topic_prefix(run) + "reasoning"


def plan_sweep_topic(run: str) -> str:
    return plan_topic_prefix(run) + "intent_sweep"


def plan_run_of_topic(topic: str) -> str | None:
    """The run a ``/plan/<run>/...`` topic belongs to, None for any other topic."""
    parts = topic.split("/")
    if len(parts) < 4 or parts[0] != "" or f"/{parts[1]}" != PLAN_NAMESPACE:
        return None
    return parts[2] if _RUN_NAME.fullmatch(parts[2]) else None
