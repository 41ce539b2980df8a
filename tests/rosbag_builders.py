"""Real ROS 1 and ROS 2 bags of an analytic drive (a left turn, speeding up), written with
rosbags' writers, and the mapping file that `silog convert rosbag` reads them with."""

from __future__ import annotations

import io
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from PIL import Image
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

# The drive: a left turn on a circle of radius R around CENTER, speeding up from V0 at A.
R, V0, A = 30.0, 6.0, 0.25
CENTER = (120.0, -40.0)
THETA0 = 0.7
T0 = 1_700_000_000 * 10**9  # bag time of the first odometry message
ODOM_HZ, CAMERA_HZ = 50, 10
CAMERA_OFFSET_S = {"front": 0.013, "front_left": 0.013 - 0.021, "front_right": 0.013 + 0.032}
SIZE = (32, 24)

MAPPING = {
    "sequence_id": "drive-a",
    "clock_camera": "front",
    "cameras": {
        "front": {"topic": "/cam/front/compressed", "camera_info": "/cam/front/camera_info"},
        "front_left": "/cam/left/image_raw",
        "front_right": {"topic": "/cam/right/compressed"},
    },
    "ego": {"odometry": "/odom"},
    "tf": "/tf",
    "tf_static": "/tf_static",
    "route": "/route",
}


def heading(t: float, v0: float = V0, a: float = A) -> float:
    return THETA0 + (v0 * t + 0.5 * a * t * t) / R


def world_motion(
    t: float, v0: float = V0, a: float = A
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Position, velocity, acceleration and heading at ``t`` s after T0, for a drive starting at
    ``v0`` m/s and speeding up at ``a`` m/s^2."""
    theta = heading(t, v0, a)
    rate, rate2 = (v0 + a * t) / R, a / R
    along, left = (
        np.array([math.cos(theta), math.sin(theta)]),
        np.array([-math.sin(theta), math.cos(theta)]),
    )
    position = np.array(CENTER) + R * np.array([math.sin(theta), -math.cos(theta)])
    return position, R * rate * along, R * rate2 * along + R * rate**2 * left, theta


def in_ego(t_frame: float, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    p0, _, _, theta = world_motion(t_frame)
    p, v, a, _ = world_motion(t)
    c, s = math.cos(theta), math.sin(theta)
    rotate = np.array([[c, s], [-s, c]])
    return rotate @ (p - p0), rotate @ v, rotate @ a


def _jpeg(k: int, shade: int) -> bytes:
    out = io.BytesIO()
    Image.new("RGB", SIZE, ((k * 7) % 256, shade, 255 - shade)).save(out, format="JPEG")
    return out.getvalue()


def _raw_pixels(k: int) -> np.ndarray:
    pixels = np.zeros((SIZE[1], SIZE[0], 3), dtype=np.uint8)
    pixels[..., 0] = 200  # blue in bgr8
    pixels[..., 1] = (k * 3) % 256
    pixels[..., 2] = 20
    return pixels


@dataclass
class BagSpec:
    seconds: float = 20.0
    ros1: bool = False
    pose: bool = False  # geometry_msgs/PoseStamped instead of nav_msgs/Odometry
    odom_type_on_camera: bool = False  # a wrong type on a mapped topic
    drop_right: frozenset[int] = frozenset()  # front_right images left out of the bag
    odom_gap_s: tuple[float, float] | None = None  # odometry left out of the bag
    camera_seconds: float | None = None  # the cameras stop this early; odometry and /tf go on
    self_transform: str | None = None  # this frame -> itself in every /tf and in /tf_static
    speed: float = V0  # m/s at T0
    accel: float = A  # m/s^2


class _Messages:
    """Message construction for one typestore (ROS 1 headers have a seq, ROS 1 CameraInfo has
    upper-case matrices)."""

    def __init__(self, ros1: bool) -> None:
        self.ros1 = ros1
        self.store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
        if ros1:  # Noetic's store has no tf2_msgs
            self.store.register(
                get_types_from_msg(
                    "geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage"
                )
            )

    def new(self, typename: str, **fields: Any) -> Any:
        return self.store.types[typename](**fields)

    def header(self, t_ns: int, frame_id: str) -> Any:
        stamp = self.new("builtin_interfaces/msg/Time", sec=t_ns // 10**9, nanosec=t_ns % 10**9)
        extra = {"seq": 0} if self.ros1 else {}
        return self.new("std_msgs/msg/Header", stamp=stamp, frame_id=frame_id, **extra)

    def serialize(self, message: Any, typename: str) -> bytes:
        if self.ros1:
            return bytes(self.store.serialize_ros1(message, typename))
        return bytes(self.store.serialize_cdr(message, typename))

    def vector(self, x: float, y: float, z: float, typename: str = "geometry_msgs/msg/Vector3"):
        return self.new(typename, x=x, y=y, z=z)

    def quaternion(self, yaw: float) -> Any:
        return self.new(
            "geometry_msgs/msg/Quaternion", x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)
        )

    def pose(self, t: float, spec: BagSpec) -> Any:
        p, _, _, theta = world_motion(t, spec.speed, spec.accel)
        point = self.vector(p[0], p[1], 1.5, "geometry_msgs/msg/Point")
        return self.new(
            "geometry_msgs/msg/Pose", position=point, orientation=self.quaternion(theta)
        )

    def odometry(self, t_ns: int, t: float, spec: BagSpec) -> Any:
        zero = self.vector(0.0, 0.0, 0.0)
        covariance = np.zeros(36)
        return self.new(
            "nav_msgs/msg/Odometry",
            header=self.header(t_ns, "odom"),
            child_frame_id="base_link",
            pose=self.new(
                "geometry_msgs/msg/PoseWithCovariance",
                pose=self.pose(t, spec),
                covariance=covariance,
            ),
            twist=self.new(
                "geometry_msgs/msg/TwistWithCovariance",
                twist=self.new("geometry_msgs/msg/Twist", linear=zero, angular=zero),
                covariance=covariance,
            ),
        )

    def transform(self, t_ns: int, parent: str, child: str, xyz: tuple, yaw: float) -> Any:
        return self.new(
            "geometry_msgs/msg/TransformStamped",
            header=self.header(t_ns, parent),
            child_frame_id=child,
            transform=self.new(
                "geometry_msgs/msg/Transform",
                translation=self.vector(*xyz),
                rotation=self.quaternion(yaw),
            ),
        )

    def camera_info(self, t_ns: int) -> Any:
        matrices = {
            "d": np.array([0.1, -0.05, 0.0, 0.0, 0.01]),
            "k": np.array([20.0, 0, 16, 0, 20.0, 12, 0, 0, 1]),
            "r": np.eye(3).reshape(9),
            "p": np.array([20.0, 0, 16, 0, 0, 20.0, 12, 0, 0, 0, 1, 0]),
        }
        if self.ros1:
            matrices = {k.upper(): v for k, v in matrices.items()}
        roi = self.new(
            "sensor_msgs/msg/RegionOfInterest",
            x_offset=0,
            y_offset=0,
            height=0,
            width=0,
            do_rectify=False,
        )
        return self.new(
            "sensor_msgs/msg/CameraInfo",
            header=self.header(t_ns, "cam_front_optical"),
            height=SIZE[1],
            width=SIZE[0],
            distortion_model="plumb_bob",
            binning_x=0,
            binning_y=0,
            roi=roi,
            **matrices,
        )


def bag_messages(spec: BagSpec, ros1: bool) -> tuple[list[tuple[str, str, int, bytes]], dict]:
    """(topic, type, receive time, bytes) in receive order, and the images written per camera."""
    m = _Messages(ros1)
    out: list[tuple[str, str, int, bytes]] = []
    images: dict[str, list[bytes]] = {"front": [], "front_right": []}

    def add(topic: str, typename: str, receive_ns: int, message: Any) -> None:
        out.append((topic, typename, receive_ns, m.serialize(message, typename)))

    for n in range(int(spec.seconds * ODOM_HZ)):
        t = n / ODOM_HZ
        t_ns = T0 + round(t * 1e9)
        if spec.odom_gap_s and spec.odom_gap_s[0] < t < spec.odom_gap_s[1]:
            continue
        if spec.pose:
            message = m.new(
                "geometry_msgs/msg/PoseStamped", header=m.header(t_ns, "odom"), pose=m.pose(t, spec)
            )
            add("/odom", "geometry_msgs/msg/PoseStamped", t_ns + 1_000_000, message)
        else:
            add("/odom", "nav_msgs/msg/Odometry", t_ns + 1_000_000, m.odometry(t_ns, t, spec))
        if n % 5 == 0:  # 10 Hz /tf: the bag's own odom -> base_link (replaced) and map -> odom
            transforms = [
                m.transform(t_ns, "odom", "base_link", (0.0, 0.0, 0.0), 0.0),
                m.transform(t_ns, "map", "odom", (5.0, 6.0, 0.0), 0.1),
            ]
            if spec.self_transform:
                frame = spec.self_transform
                transforms.append(m.transform(t_ns, frame, frame, (0.0, 0.0, 0.0), 0.0))
            add(
                "/tf",
                "tf2_msgs/msg/TFMessage",
                t_ns + 500_000,
                m.new("tf2_msgs/msg/TFMessage", transforms=transforms),
            )
    static = [m.transform(T0, "base_link", "cam_front_optical", (1.5, 0.0, 1.4), 0.0)]
    if spec.self_transform:
        frame = spec.self_transform
        static.append(m.transform(T0, frame, frame, (0.0, 0.0, 0.0), 0.0))
    add(
        "/tf_static",
        "tf2_msgs/msg/TFMessage",
        T0,
        m.new("tf2_msgs/msg/TFMessage", transforms=static),
    )
    add("/route", "std_msgs/msg/String", T0, m.new("std_msgs/msg/String", data="go_left"))
    for k in range(int((spec.camera_seconds or spec.seconds) * CAMERA_HZ)):
        for camera, shade in (("front", 40), ("front_right", 160)):
            if camera == "front_right" and k in spec.drop_right:
                images[camera].append(b"")
                continue
            t_ns = T0 + round((CAMERA_OFFSET_S[camera] + k / CAMERA_HZ) * 1e9)
            jpeg = _jpeg(k, shade)
            images[camera].append(jpeg)
            topic = "/cam/front/compressed" if camera == "front" else "/cam/right/compressed"
            frame = "cam_front_optical" if camera == "front" else "cam_right_optical"
            if spec.odom_type_on_camera and camera == "front_right":
                add(topic, "nav_msgs/msg/Odometry", t_ns, m.odometry(t_ns, 0.0, spec))
                continue
            message = m.new(
                "sensor_msgs/msg/CompressedImage",
                header=m.header(t_ns, frame),
                format="jpeg",
                data=np.frombuffer(jpeg, dtype=np.uint8),
            )
            add(topic, "sensor_msgs/msg/CompressedImage", t_ns + 3_000_000, message)
        t_ns = T0 + round((CAMERA_OFFSET_S["front_left"] + k / CAMERA_HZ) * 1e9)
        if t_ns >= T0:
            bgr = _raw_pixels(k)
            raw = m.new(
                "sensor_msgs/msg/Image",
                header=m.header(t_ns, "cam_left_optical"),
                height=SIZE[1],
                width=SIZE[0],
                encoding="bgr8",
                is_bigendian=0,
                step=SIZE[0] * 3,
                data=bgr.reshape(-1),
            )
            add("/cam/left/image_raw", "sensor_msgs/msg/Image", t_ns + 4_000_000, raw)
        if k % 10 == 0:
            t_ns = T0 + round((CAMERA_OFFSET_S["front"] + k / CAMERA_HZ) * 1e9)
            add("/cam/front/camera_info", "sensor_msgs/msg/CameraInfo", t_ns, m.camera_info(t_ns))
    out.sort(key=lambda item: item[2])
    return out, images


def write_bag(path: Path, kind: str, spec: BagSpec | None = None) -> tuple[Path, dict]:
    spec = spec or BagSpec()
    ros1 = kind == "ros1"
    messages, images = bag_messages(spec, ros1)
    store = _Messages(ros1).store
    if ros1:
        bag = path.with_suffix(".bag")
        writer: Any = Writer1(bag)
    else:
        bag = path
        plugin = StoragePlugin.MCAP if kind == "ros2-mcap" else StoragePlugin.SQLITE3
        writer = Writer2(bag, version=9, storage_plugin=plugin)
    connections: dict[str, Any] = {}
    with writer:
        for topic, typename, receive_ns, data in messages:
            if topic not in connections:
                connections[topic] = writer.add_connection(topic, typename, typestore=store)
            writer.write(connections[topic], receive_ns, data)
    return bag, images


def write_mapping(path: Path, **changes: Any) -> Path:
    data = json.loads(json.dumps(MAPPING))
    for key, value in changes.items():
        if value is None:
            data.pop(key, None)
        else:
            data[key] = value
    path.write_text(yaml.safe_dump(data))
    return path
