"""Single messages between a bag and a silog log: bag messages decoded (images, camera infos,
route text, frame ids, transforms) and the log's own messages built from them.

Each function handles one message and knows nothing of the bag it came from; the ``where`` and
``label`` arguments only name it in a :class:`~silog.converters.rosbag.errors.BadMessageError`.
"""

from __future__ import annotations

from io import BytesIO
from typing import Any

import numpy as np
from PIL import Image, UnidentifiedImageError

from silog.converters.rosbag.errors import BadMessageError, clock_text
from silog.logformat import ros_builders as ros
from silog.logformat import topics
from silog.logformat.frames import RouteIntent
from silog.logformat.messages import message_class

# --- frame ids --------------------------------------------------------------------------------


def bare_frame_id(name: str) -> str:
    """A tf frame id without surrounding white space or a leading slash."""
    return str(name).strip().lstrip("/")  # ROS 1 tf frames may carry a leading slash


def is_self_transform(transform: Any) -> bool:
    """Whether ``transform`` (geometry_msgs/TransformStamped) links a frame to itself, as tf2
    compares frame ids (without a leading slash)."""
    return bare_frame_id(transform.header.frame_id) == bare_frame_id(transform.child_frame_id)


class TfRenamer:
    """Frame ids of the bag's tf tree in the log: the ego motion's world frame becomes ``odom``
    and its ego frame ``base_link``; another frame already called so gets a ``src_`` prefix."""

    def __init__(self, world: str, ego: str) -> None:
        self.world = world
        self.ego = ego

    def __call__(self, name: str) -> str:
        name = bare_frame_id(name)
        if name == self.world:
            return topics.ODOM_FRAME
        if name == self.ego:
            return topics.BASE_FRAME
        if name in (topics.ODOM_FRAME, topics.BASE_FRAME):
            return f"src_{name}"
        return name

    def copy(self, transform: Any, t_ns: int) -> object | None:
        """The transform in the log's frames at log time ``t_ns``; None for the ego motion
        itself (the child is the ego frame), which the mapped odometry replaces."""
        child = bare_frame_id(transform.child_frame_id)
        if child == self.ego:
            return None
        tr, q = transform.transform.translation, transform.transform.rotation
        return ros.transform_stamped(
            t_ns,
            self(transform.header.frame_id),
            self(child),
            (float(tr.x), float(tr.y), float(tr.z)),
            (float(q.x), float(q.y), float(q.z), float(q.w)),
        )


# --- route ------------------------------------------------------------------------------------

_ROUTE_NAMES = {
    **{r.name: r for r in RouteIntent},
    "STRAIGHT": RouteIntent.GO_STRAIGHT,
    "LEFT": RouteIntent.GO_LEFT,
    "RIGHT": RouteIntent.GO_RIGHT,
    **{str(int(r)): r for r in RouteIntent},
}


def parse_route(text: str, label: str, topic: str, t_ns: int) -> RouteIntent:
    """The routing command a route message's text names (``GO_LEFT``, ``left``, ``2``)."""
    key = str(text).strip().upper().replace("-", "_").replace(" ", "_")
    route = _ROUTE_NAMES.get(key)
    if route is None:
        raise BadMessageError(
            f"{label}: {topic} @ {clock_text(t_ns)}: route {text!r} is not a routing command "
            f"(use {', '.join(r.name for r in RouteIntent)})"
        )
    return route


# --- cameras ----------------------------------------------------------------------------------


def camera_info(info: Any, frame_id: str) -> object:
    """A ROS 2 CameraInfo from a ROS 1 (``D``, ``K``, ``R``, ``P``) or ROS 2 one."""

    def pick(name: str) -> np.ndarray:
        value = getattr(info, name, None)
        if value is None:
            value = getattr(info, name.upper())
        return np.asarray(value, dtype=np.float64)

    roi = info.roi
    return message_class(topics.CAMERA_INFO_TYPE)(
        header=ros.header(0, frame_id),
        height=int(info.height),
        width=int(info.width),
        distortion_model=str(info.distortion_model),
        d=pick("d"),
        k=pick("k"),
        r=pick("r"),
        p=pick("p"),
        binning_x=int(info.binning_x),
        binning_y=int(info.binning_y),
        roi=message_class("sensor_msgs/msg/RegionOfInterest")(
            x_offset=int(roi.x_offset),
            y_offset=int(roi.y_offset),
            height=int(roi.height),
            width=int(roi.width),
            do_rectify=bool(roi.do_rectify),
        ),
    )


_RAW_ENCODINGS = {
    "rgb8": ("RGB", 3, None),
    "bgr8": ("RGB", 3, [2, 1, 0]),
    "8uc3": ("RGB", 3, [2, 1, 0]),  # OpenCV's default channel order
    "rgba8": ("RGB", 4, [0, 1, 2]),
    "bgra8": ("RGB", 4, [2, 1, 0]),
    "mono8": ("L", 1, None),
    "8uc1": ("L", 1, None),
}


def raw_image(message: Any, where: str) -> Image.Image:
    """A sensor_msgs/Image (8-bit RGB, BGR, RGBA, BGRA or mono, or 16-bit mono) as a picture."""
    encoding = str(message.encoding).lower()
    height, width, step = int(message.height), int(message.width), int(message.step)
    data = np.asarray(message.data, dtype=np.uint8)
    if encoding in ("mono16", "16uc1"):
        if step < 2 * width or len(data) < step * height:
            raise BadMessageError(f"{where}: {width}x{height} {encoding} image with {len(data)} B")
        dtype = ">u2" if message.is_bigendian else "<u2"
        rows = data[: step * height].reshape(height, step)[:, : 2 * width]
        wide = rows.copy().view(dtype).reshape(height, width)
        return Image.fromarray((wide >> 8).astype(np.uint8), mode="L")
    known = _RAW_ENCODINGS.get(encoding)
    if known is None:
        raise BadMessageError(
            f"{where}: image encoding {message.encoding!r} is not supported "
            f"(use {', '.join(sorted(_RAW_ENCODINGS))}, mono16, or a CompressedImage topic)"
        )
    mode, channels, order = known
    if height <= 0 or width <= 0 or step < channels * width or len(data) < step * height:
        raise BadMessageError(
            f"{where}: {width}x{height} {encoding} image with step {step} and {len(data)} B"
        )
    pixels = data[: step * height].reshape(height, step)[:, : channels * width]
    pixels = pixels.reshape(height, width, channels) if channels > 1 else pixels
    if order is not None:
        pixels = pixels[:, :, order]
    return Image.fromarray(np.ascontiguousarray(pixels), mode=mode)


def image_jpeg(message: Any, msgtype: str, where: str, quality: int) -> tuple[bytes, bool]:
    """An image message (CompressedImage or raw Image) as JPEG bytes, and whether they were
    encoded here at ``quality`` (False: the message held a JPEG already)."""
    if msgtype == "sensor_msgs/msg/CompressedImage":
        data = bytes(message.data)
        if data[:2] == b"\xff\xd8":  # JPEG already: passed through byte for byte
            return data, False
        try:
            with Image.open(BytesIO(data)) as decoded:
                picture = decoded.convert("RGB")
        except (UnidentifiedImageError, OSError, ValueError) as exc:
            raise BadMessageError(
                f"{where}: compressed image ({message.format!r}) cannot be decoded: {exc}"
            ) from exc
    else:
        picture = raw_image(message, where)
    out = BytesIO()
    picture.save(out, format="JPEG", quality=quality)
    return out.getvalue(), True
