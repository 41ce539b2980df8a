"""The first pass over a bag: what everything but the images says (the ego motion, the camera
message times, camera infos, the route and ``/tf_static``)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from rosbags.interfaces import Connection

from silog.converters.rosbag.bag_reader import BagContext, read_messages
from silog.converters.rosbag.ego_track import yaw_of_quaternion
from silog.converters.rosbag.errors import (
    BadMessageError,
    BagTooShortError,
    MissingTopicError,
    clock_text,
)
from silog.converters.rosbag.import_report import ImportProgress, SelfTransforms
from silog.converters.rosbag.ros_messages import (
    bare_frame_id,
    camera_info,
    is_self_transform,
    parse_route,
)
from silog.logformat import topics
from silog.logformat.frames import RouteIntent
from silog.logformat.messages import serialize


@dataclass
class BagScan:
    ego_t: list[int] = field(default_factory=list)
    ego_xyz: list[tuple[float, float, float]] = field(default_factory=list)
    ego_yaw: list[float] = field(default_factory=list)
    world_frame: str = ""
    ego_child_frame: str = ""
    # per camera: (stamp, message ordinal in the stream) of every image
    camera_times: dict[str, list[tuple[int, int]]] = field(default_factory=dict)
    camera_frames: dict[str, str] = field(default_factory=dict)  # the images' header.frame_id
    camera_infos: dict[str, list[tuple[int, bytes]]] = field(default_factory=dict)
    routes: list[tuple[int, RouteIntent]] = field(default_factory=list)
    static: dict[str, tuple[str, str, Any]] = field(default_factory=dict)  # child -> transform
    # Left out of the copied transforms: those of tf_static here, /tf's in the second pass.
    self_transforms: SelfTransforms = field(default_factory=SelfTransforms)
    counts: dict[str, int] = field(default_factory=dict)


def scan_bag(
    context: BagContext, connections: list[Connection], progress: ImportProgress
) -> BagScan:
    mapping = context.mapping
    scan = BagScan(camera_times={c.name: [] for c in mapping.cameras})
    scan.camera_infos = {name: [] for name in context.info_of_topic.values()}
    raw_headers = mapping.stamps == "receive"
    for ordinal, (connection, receive_ns, raw) in enumerate(
        read_messages(context.reader, connections, context.label)
    ):
        topic = connection.topic
        scan.counts[topic] = scan.counts.get(topic, 0) + 1
        camera = context.camera_of_topic.get(topic)
        if camera is not None:
            # In receive mode only the first image is decoded, for its frame id.
            if raw_headers and camera in scan.camera_frames:
                scan.camera_times[camera].append((receive_ns, ordinal))
            else:
                image = context.deserialize(raw, connection, receive_ns)
                scan.camera_frames.setdefault(camera, bare_frame_id(image.header.frame_id))
                stamp = context.stamp(image, connection, receive_ns)
                scan.camera_times[camera].append((stamp, ordinal))
        elif topic == mapping.ego_topic:
            _scan_ego(context, scan, connection, receive_ns, raw)
        elif topic in context.info_of_topic:
            info = context.deserialize(raw, connection, receive_ns)
            name = context.info_of_topic[topic]
            cdr = serialize(camera_info(info, topics.camera_frame(name)), topics.CAMERA_INFO_TYPE)
            scan.camera_infos[name].append((context.stamp(info, connection, receive_ns), cdr))
        elif topic == mapping.route:
            message = context.deserialize(raw, connection, receive_ns)
            scan.routes.append(
                (receive_ns, parse_route(message.data, context.label, topic, receive_ns))
            )
        elif topic == mapping.tf_static:
            message = context.deserialize(raw, connection, receive_ns)
            for transform in message.transforms:
                child = bare_frame_id(transform.child_frame_id)
                if is_self_transform(transform):  # before it could replace child's transform
                    scan.self_transforms.add(topic, child, None)
                    continue
                scan.static[child] = (bare_frame_id(transform.header.frame_id), child, transform)
        if ordinal % 256 == 255:
            progress.messages_done(256)
    progress.messages_done(sum(scan.counts.values()) % 256)
    for topic in {c.topic for c in connections}:
        if scan.counts.get(topic, 0) == 0:
            raise MissingTopicError(f"{context.label}: topic {topic} has no messages")
    if len(scan.ego_t) < 2:
        raise BagTooShortError(
            f"{context.label}: {mapping.ego_topic} has {len(scan.ego_t)} message(s); the ego "
            "motion needs a stream of poses"
        )
    return scan


def _scan_ego(
    context: BagContext, scan: BagScan, connection: Connection, receive_ns: int, raw: bytes
) -> None:
    message = context.deserialize(raw, connection, receive_ns)
    t = context.stamp(message, connection, receive_ns)
    pose = message.pose.pose if context.mapping.odometry else message.pose
    p, q = pose.position, pose.orientation
    values = (p.x, p.y, p.z, q.x, q.y, q.z, q.w)
    where = f"{context.label}: {connection.topic} @ {clock_text(t)}"
    if not all(math.isfinite(v) for v in values):
        raise BadMessageError(f"{where}: the pose is not finite")
    if q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w < 1e-12:
        raise BadMessageError(f"{where}: the orientation quaternion is zero, not a rotation")
    world = bare_frame_id(message.header.frame_id)
    if not scan.ego_t:
        scan.world_frame = world
        scan.ego_child_frame = bare_frame_id(getattr(message, "child_frame_id", ""))
    elif world != scan.world_frame:
        raise BadMessageError(
            f"{where}: the pose is in frame {world!r}, earlier ones in {scan.world_frame!r}; "
            "the ego motion must stay in one fixed frame"
        )
    scan.ego_t.append(t)
    scan.ego_xyz.append((float(p.x), float(p.y), float(p.z)))
    scan.ego_yaw.append(yaw_of_quaternion(q.x, q.y, q.z, q.w))
