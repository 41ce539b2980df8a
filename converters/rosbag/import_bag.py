"""``silog convert rosbag``: one ROS 1 or ROS 2 bag -> one silog log (docs/ROSBAG.md).

The log has the schema the WOD-E2E converter writes (docs/SCHEMA.md), so every silog tool reads
it: frames are sampled on a fixed grid (default 10 Hz) clocked by one camera, and every frame's
ego state, past and future are derived from the bag's odometry or pose stream at exact 0.25 s
steps, in that frame's ``base_link``.

Two passes over the bag keep memory bounded: the first reads the ego motion, the camera message
times, camera infos, the route and ``/tf_static``; the second reads the images (and ``/tf``) and
writes each frame as soon as its images are in. Bad input raises a
:class:`~silog.converters.rosbag.errors.BagImportError` that names the bag, topic and time; the log
appears under its final name only when complete.
"""

from __future__ import annotations

import heapq
import math
import sqlite3
import struct
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.interfaces import Connection
from rosbags.rosbag1 import ReaderError as Ros1ReaderError
from rosbags.rosbag2 import ReaderError as Ros2ReaderError
from rosbags.typesys import Stores, get_typestore

from silog.annotate.choice import AnnotatorChoice
from silog.converters.interface import (
    CameraImage,
    ChannelMessage,
    EgoPose,
    Frame,
    SequenceMetadata,
    write_sequence,
)
from silog.converters.rosbag.ego_track import (
    FUTURE_NS,
    FUTURE_STEPS,
    PAST_NS,
    PAST_STEPS,
    STATE_STEP_NS,
    EgoTrack,
    frame_states,
    wrap_angle,
    yaw_of_quaternion,
)
from silog.converters.rosbag.errors import (
    BadMessageError,
    BagReadError,
    BagTooShortError,
    MessageTypeError,
    MissingTopicError,
    clock_text,
)
from silog.converters.rosbag.mapping import BagMapping, sanitized_sequence_id
from silog.converters.rosbag.ros_messages import (
    TfRenamer,
    bare_frame_id,
    camera_info,
    image_jpeg,
    parse_route,
)
from silog.logformat import ros_builders as ros
from silog.logformat import topics
from silog.logformat.clips import CLIP_PERIOD_FRAMES
from silog.logformat.frames import RouteIntent, frame_name
from silog.logformat.messages import serialize

CONVERTER = "converters.rosbag"
# A frame waits this long (in bag receive time) for /tf messages that arrive late, so the log's
# messages stay in time order.
TF_LATENESS_NS = 1_000_000_000
# Frames whose images are all in but which still wait for /tf: at most this many at once.
MAX_WAITING_FRAMES = 50

IMAGE_TYPES = ("sensor_msgs/msg/CompressedImage", "sensor_msgs/msg/Image")
CAMERA_INFO_TYPES = ("sensor_msgs/msg/CameraInfo",)
ODOMETRY_TYPES = ("nav_msgs/msg/Odometry",)
POSE_TYPES = ("geometry_msgs/msg/PoseStamped",)
TF_TYPES = ("tf2_msgs/msg/TFMessage", "tf/msg/tfMessage")  # the second: old ROS 1 bags
ROUTE_TYPES = ("std_msgs/msg/String",)


@dataclass(frozen=True)
class ImportIssue:
    """Input left out of an otherwise finished log (exit code 3)."""

    kind: str  # frame_without_clock_image, missing_image, ego_gap
    topic: str
    message: str
    time_s: float | None = None  # log time
    frame: str | None = None

    def __str__(self) -> str:
        where = self.topic if self.time_s is None else f"{self.topic} @ {self.time_s:.3f} s"
        frame = f" (frame {self.frame})" if self.frame else ""
        return f"{self.kind}: {where}{frame}: {self.message}"

    def to_json(self) -> dict[str, object]:
        return asdict(self)


@dataclass
class ImportReport:
    bag: str
    bag_format: str
    log: str = ""
    sequence_id: str = ""
    frames: int = 0
    frames_with_future: int = 0
    frames_without_past: int = 0  # left out: less than 3.75 s of ego motion before them
    clips: int = 0
    images: int = 0
    images_encoded: int = 0  # raw sensor_msgs/Image (or non-JPEG) turned into JPEG
    tf_messages: int = 0  # copied from the bag's /tf
    output_bytes: int = 0
    seconds: float = 0.0
    label_counts: dict[str, int] = field(default_factory=dict)
    issues: list[ImportIssue] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        counts: dict[str, int] = {}
        for issue in self.issues:
            counts[issue.kind] = counts.get(issue.kind, 0) + 1
        return {
            "bag": self.bag,
            "bag_format": self.bag_format,
            "log": self.log,
            "sequence_id": self.sequence_id,
            "frames": self.frames,
            "frames_with_future": self.frames_with_future,
            "frames_without_past": self.frames_without_past,
            "clips": self.clips,
            "images": self.images,
            "images_encoded": self.images_encoded,
            "tf_messages": self.tf_messages,
            "output_bytes": self.output_bytes,
            "seconds": round(self.seconds, 3),
            "label_counts": dict(sorted(self.label_counts.items())),
            "issue_counts": dict(sorted(counts.items())),
            "issues": [i.to_json() for i in self.issues],
        }


class ImportProgress:
    """Callbacks the CLI turns into progress bars: one pass to scan, one to write."""

    def pass_started(self, name: str, messages: int) -> None: ...
    def messages_done(self, count: int) -> None: ...


@dataclass(frozen=True)
class ImportOptions:
    out: Path  # the log file, or an existing directory for <sequence id>.mcap
    mapping: BagMapping
    mapping_path: Path | None = None
    annotator: str = "rules"  # rules | none (and whatever AnnotatorChoice accepts)
    compression: str = "none"
    # ``--out newdir/``: a folder even though it does not exist yet (created when the log is
    # written, so a failed import leaves nothing behind).
    out_is_dir: bool = False


# --- opening a bag ----------------------------------------------------------------------------

# What rosbags and its storages raise on a damaged bag; our own errors are never among these.
_READ_ERRORS: tuple[type[BaseException], ...] = (
    AnyReaderError,
    Ros1ReaderError,
    Ros2ReaderError,
    sqlite3.Error,
    OSError,
    EOFError,
    struct.error,
    KeyError,
    IndexError,
    ValueError,
    AssertionError,
)


def bag_paths(path: Path) -> tuple[list[Path], str]:
    """The paths AnyReader opens for ``path`` and the bag format (ros1, ros2-sqlite3,
    ros2-mcap): a ROS 1 ``.bag`` file, a folder of them (one split recording), or a ROS 2 bag
    directory with ``metadata.yaml`` (or one of its storage files)."""
    path = Path(path)
    if not path.exists():
        raise BagReadError(f"{path}: no such bag file or directory")
    if path.is_file() and path.suffix == ".bag":
        return [path], "ros1"
    if path.is_file() and (path.parent / "metadata.yaml").is_file():
        path = path.parent
    if path.is_dir():
        if (path / "metadata.yaml").is_file():
            return [path], f"ros2-{_storage(path)}"
        bags = sorted(p for p in path.glob("*.bag") if p.is_file())
        if bags:
            return bags, "ros1"
        raise BagReadError(
            f"{path}: neither a ROS 2 bag directory (no metadata.yaml) nor a folder of ROS 1 "
            ".bag files"
        )
    raise BagReadError(
        f"{path}: not a bag (a ROS 1 .bag file, or a ROS 2 bag directory with metadata.yaml)"
    )


def _storage(bag_dir: Path) -> str:
    """sqlite3 or mcap, from the storage files' names (``x.db3``, ``x.mcap.zstd``)."""
    suffixes = {s for p in bag_dir.iterdir() for s in p.suffixes}
    return "mcap" if ".mcap" in suffixes else "sqlite3" if ".db3" in suffixes else "unknown"


@contextmanager
def _open_bag(paths: list[Path], label: str) -> Iterator[AnyReader]:
    try:
        reader = AnyReader(paths, default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except (FileNotFoundError, *_READ_ERRORS) as exc:
        raise BagReadError(f"{label}: cannot open the bag: {exc}") from exc
    try:
        yield reader
    finally:
        reader.close()


def _messages(
    reader: AnyReader, connections: Sequence[Connection], label: str
) -> Iterator[tuple[Connection, int, bytes]]:
    """The reader's messages, with storage failures turned into :class:`BagReadError`."""
    stream = reader.messages(connections=connections)
    while True:
        try:
            item = next(stream)
        except StopIteration:
            return
        except _READ_ERRORS as exc:
            raise BagReadError(f"{label}: cannot read the bag's messages: {exc}") from exc
        yield item


def _deserialize(
    reader: AnyReader, raw: bytes, connection: Connection, t_ns: int, label: str
) -> Any:
    try:
        return reader.deserialize(raw, connection.msgtype)
    except _READ_ERRORS as exc:
        raise BadMessageError(
            f"{label}: {connection.topic} @ {clock_text(t_ns)}: cannot decode "
            f"{connection.msgtype}: {exc}"
        ) from exc


# --- the mapped topics ------------------------------------------------------------------------


@dataclass(frozen=True)
class _Role:
    topic: str
    what: str  # for error messages: "camera front", "odometry"
    types: tuple[str, ...]


def _roles(mapping: BagMapping) -> list[_Role]:
    roles = []
    for camera in mapping.cameras:
        roles.append(_Role(camera.topic, f"camera {camera.name}", IMAGE_TYPES))
        if camera.camera_info:
            roles.append(
                _Role(camera.camera_info, f"camera_info of {camera.name}", CAMERA_INFO_TYPES)
            )
    ego_types = ODOMETRY_TYPES if mapping.odometry else POSE_TYPES
    roles.append(_Role(mapping.ego_topic, "ego motion", ego_types))
    if mapping.tf:
        roles.append(_Role(mapping.tf, "tf", TF_TYPES))
    if mapping.tf_static:
        roles.append(_Role(mapping.tf_static, "tf_static", TF_TYPES))
    if mapping.route:
        roles.append(_Role(mapping.route, "route", ROUTE_TYPES))
    return roles


def _mapped_connections(reader: AnyReader, mapping: BagMapping, label: str) -> list[Connection]:
    """Every connection of a mapped topic, after checking each topic exists with a right type."""
    by_topic: dict[str, list[Connection]] = {}
    for connection in reader.connections:
        by_topic.setdefault(connection.topic, []).append(connection)
    chosen: list[Connection] = []
    for role in _roles(mapping):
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


# --- pass 1: what everything but the images says ----------------------------------------------


@dataclass
class _Scan:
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
    counts: dict[str, int] = field(default_factory=dict)


class _Context:
    """What both passes share about one bag."""

    def __init__(self, reader: AnyReader, mapping: BagMapping, label: str) -> None:
        self.reader = reader
        self.mapping = mapping
        self.label = label
        self.camera_of_topic = {c.topic: c.name for c in mapping.cameras}
        self.info_of_topic = {c.camera_info: c.name for c in mapping.cameras if c.camera_info}

    def stamp(self, message: Any, connection: Connection, receive_ns: int) -> int:
        """The message's time: header.stamp (default) or the bag's receive time."""
        if self.mapping.stamps == "receive":
            return receive_ns
        stamp = message.header.stamp
        t = int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
        if t <= 0:
            raise BadMessageError(
                f"{self.label}: {connection.topic} @ {clock_text(receive_ns)} (receive time): "
                "header.stamp is zero; set 'stamps: receive' in the mapping to order messages "
                "by the bag's receive time"
            )
        return t

    def deserialize(self, raw: bytes, connection: Connection, t_ns: int) -> Any:
        return _deserialize(self.reader, raw, connection, t_ns, self.label)


def _scan(context: _Context, connections: list[Connection], progress: ImportProgress) -> _Scan:
    mapping = context.mapping
    scan = _Scan(camera_times={c.name: [] for c in mapping.cameras})
    scan.camera_infos = {name: [] for name in context.info_of_topic.values()}
    raw_headers = mapping.stamps == "receive"
    for ordinal, (connection, receive_ns, raw) in enumerate(
        _messages(context.reader, connections, context.label)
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
    context: _Context, scan: _Scan, connection: Connection, receive_ns: int, raw: bytes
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


# --- the frames -------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Frame:
    index: int
    source_ns: int  # the frame time in the bag's time base
    images: dict[str, int]  # camera -> ordinal of its message in the stream
    image_stamps: dict[str, int]
    has_future: bool

    @property
    def is_clip(self) -> bool:
        # Every written frame has its full past; on the grid it anchors a clip, with or without
        # a future, exactly where `silog annotate` would put one.
        return self.index % CLIP_PERIOD_FRAMES == 0


@dataclass(frozen=True)
class _Plan:
    start_ns: int  # frame index 0 / log time 0 in the bag's time base
    period_ns: int
    frames: list[_Frame]
    without_past: int
    issues: list[ImportIssue]

    def log_time(self, source_ns: int) -> int:
        return source_ns - self.start_ns


def _plan_frames(
    mapping: BagMapping, scan: _Scan, track: EgoTrack, label: str, sequence_id: str
) -> _Plan:
    """The frame grid: clocked by one camera, each camera's nearest image within half a period
    of each grid time, and which frames have a full past and future."""
    period = round(1e9 / mapping.frame_rate_hz)
    clock = np.array(sorted(scan.camera_times[mapping.clock_camera]), dtype=np.int64)
    start = int(clock[0, 0])
    count = round((int(clock[-1, 0]) - start) / period) + 1
    grid = start + np.arange(count, dtype=np.int64) * period
    chosen = {c.name: _nearest(scan.camera_times[c.name], grid, period) for c in mapping.cameras}
    steps = np.arange(-(PAST_STEPS - 1), FUTURE_STEPS + 1, dtype=np.int64) * STATE_STEP_NS
    covered = track.covered((grid[:, None] + steps[None, :]).reshape(-1)).reshape(count, -1)
    has_past = covered[:, :PAST_STEPS].all(axis=1)
    has_future = covered[:, PAST_STEPS:].all(axis=1)
    has_clock = chosen[mapping.clock_camera][0] >= 0

    issues: list[ImportIssue] = []
    frames: list[_Frame] = []
    written = np.flatnonzero(has_past & has_clock)
    for k in range(count):
        if not has_past[k]:
            continue
        name = frame_name(sequence_id, k)
        if not has_clock[k]:
            if len(written) and written[0] < k < written[-1]:
                issues.append(
                    ImportIssue(
                        "frame_without_clock_image",
                        mapping.camera(mapping.clock_camera).topic,
                        f"no image within half a frame period; frame {k} left out",
                        (grid[k] - start) / 1e9,
                        name,
                    )
                )
            continue
        images, stamps = {}, {}
        for camera in mapping.cameras:
            ordinal, stamp = chosen[camera.name][0][k], chosen[camera.name][1][k]
            if ordinal < 0:
                issues.append(
                    ImportIssue(
                        "missing_image",
                        camera.topic,
                        f"no image within half a frame period; frame {k} has no {camera.name}",
                        (grid[k] - start) / 1e9,
                        name,
                    )
                )
                continue
            images[camera.name] = int(ordinal)
            stamps[camera.name] = int(stamp)
        frames.append(_Frame(k, int(grid[k]), images, stamps, bool(has_future[k])))
    for gap_start, gap_end in track.gaps():
        issues.append(
            ImportIssue(
                "ego_gap",
                mapping.ego_topic,
                f"no ego motion for {(gap_end - gap_start) / 1e9:.3f} s; frames whose past or "
                "future crosses the gap lose it",
                (gap_start - start) / 1e9,
            )
        )
    without_past = int((has_clock & ~has_past).sum())
    if not any(f.is_clip and f.has_future for f in frames):
        raise BagTooShortError(
            f"{label}: no clip with kinematics: that needs a frame on the "
            f"{CLIP_PERIOD_FRAMES}-frame grid with {PAST_NS / 1e9:.2f} s of ego motion before "
            f"it and {FUTURE_NS / 1e9:.0f} s after it; {mapping.ego_topic} covers "
            f"{track.span_s:.2f} s and the frame clock "
            f"{mapping.camera(mapping.clock_camera).topic} {(clock[-1, 0] - start) / 1e9:.2f} s"
        )
    return _Plan(start, period, frames, without_past, issues)


def _nearest(
    times: list[tuple[int, int]], grid: np.ndarray, period: int
) -> tuple[np.ndarray, np.ndarray]:
    """Per grid time, (ordinal, stamp) of the message nearest to it within [-P/2, P/2), or
    (-1, 0): the window is half open, so no message serves two frames."""
    ordinals = np.full(len(grid), -1, dtype=np.int64)
    stamps = np.zeros(len(grid), dtype=np.int64)
    if not times:
        return ordinals, stamps
    table = np.array(sorted(times), dtype=np.int64)
    t = table[:, 0]
    after = np.clip(np.searchsorted(t, grid), 0, len(t) - 1)
    before = np.clip(after - 1, 0, len(t) - 1)
    pick = np.where(np.abs(t[before] - grid) < np.abs(t[after] - grid), before, after)
    offset = t[pick] - grid
    ok = (offset >= -(period // 2)) & (offset < period - period // 2)
    ordinals[ok] = table[pick[ok], 1]
    stamps[ok] = t[pick[ok]]
    return ordinals, stamps


# --- pass 2: writing ---------------------------------------------------------------------------


class _BagSequence:
    """The frames of one bag, as the rosbag adapter's
    :class:`~silog.converters.interface.SequenceSource`: the second pass reads the images and
    /tf and gives out each frame as soon as its images are in, in index order."""

    def __init__(
        self,
        context: _Context,
        scan: _Scan,
        track: EgoTrack,
        plan: _Plan,
        connections: list[Connection],
        progress: ImportProgress,
        report: ImportReport,
        mapping_path: Path | None,
    ) -> None:
        self.context = context
        self.mapping = context.mapping
        self.scan = scan
        self.track = track
        self.plan = plan
        self.sequence_id = report.sequence_id
        self.connections = connections
        self.progress = progress
        self.report = report
        self.mapping_path = mapping_path
        ego_frame = self.mapping.ego_frame or scan.ego_child_frame or topics.BASE_FRAME
        self.renamer = TfRenamer(scan.world_frame, ego_frame)
        self.infos = {name: _changes(infos) for name, infos in scan.camera_infos.items()}
        self.info_times = {
            name: np.array([t for t, _ in infos], dtype=np.int64)
            for name, infos in self.infos.items()
        }
        route_times = sorted(scan.routes, key=lambda r: r[0])
        self.route_t = np.array([t for t, _ in route_times], dtype=np.int64)
        self.route_v = [r for _, r in route_times]
        self._first_frame = True
        self._tf_heap: list[tuple[int, int, object]] = []
        self._tf_sequence = 0

    def frames(self) -> Iterator[Frame | ChannelMessage]:
        frames = self.plan.frames
        wanted = {o: (f.index, cam) for f in frames for cam, o in f.images.items()}
        images: dict[int, dict[str, bytes]] = {}
        next_frame = 0
        window = (
            self.plan.log_time(frames[0].source_ns),
            self.plan.log_time(frames[-1].source_ns) + self.plan.period_ns,
        )
        ordinal = -1
        for ordinal, (connection, receive_ns, raw) in enumerate(
            _messages(self.context.reader, self.connections, self.context.label)
        ):
            if ordinal in wanted:
                index, camera = wanted.pop(ordinal)
                jpeg = self._jpeg(connection, receive_ns, raw)
                images.setdefault(index, {})[camera] = jpeg
            elif connection.topic == self.mapping.tf:
                self._queue_tf(connection, receive_ns, raw, window)
            while next_frame < len(frames) and self._ready(frames[next_frame], images, receive_ns):
                frame = frames[next_frame]
                yield from self._frame(frame, images.pop(frame.index, {}))
                next_frame += 1
            if ordinal % 256 == 255:
                self.progress.messages_done(256)
        self.progress.messages_done((ordinal + 1) % 256)
        for frame in frames[next_frame:]:
            missing = set(frame.images) - set(images.get(frame.index, {}))
            if missing:  # the bag changed between the passes
                raise BagReadError(
                    f"{self.context.label}: the images of frame {frame.index} "
                    f"({', '.join(sorted(missing))}) were not found again"
                )
            yield from self._frame(frame, images.pop(frame.index, {}))
        yield from self._flush_tf(None)

    def _ready(self, frame: _Frame, images: dict[int, dict[str, bytes]], receive_ns: int) -> bool:
        if len(images.get(frame.index, {})) < len(frame.images):
            return False
        if not self.mapping.tf:
            return True
        waiting = sum(1 for i in images if i >= frame.index)
        return receive_ns - frame.source_ns >= TF_LATENESS_NS or waiting > MAX_WAITING_FRAMES

    def _jpeg(self, connection: Connection, receive_ns: int, raw: bytes) -> bytes:
        message = self.context.deserialize(raw, connection, receive_ns)
        where = f"{self.context.label}: {connection.topic} @ {clock_text(receive_ns)}"
        jpeg, encoded = image_jpeg(message, connection.msgtype, where, self.mapping.jpeg_quality)
        if encoded:  # raw sensor_msgs/Image (or non-JPEG) turned into JPEG
            self.report.images_encoded += 1
        return jpeg

    def _queue_tf(
        self, connection: Connection, receive_ns: int, raw: bytes, window: tuple[int, int]
    ) -> None:
        message = self.context.deserialize(raw, connection, receive_ns)
        if not message.transforms:
            return
        if self.mapping.stamps == "receive":
            t = self.plan.log_time(receive_ns)
            stamps = [t] * len(message.transforms)
        else:
            stamps = [
                max(0, self.plan.log_time(self.context.stamp(tr, connection, receive_ns)))
                for tr in message.transforms
            ]
            t = stamps[0]
        if not window[0] <= t < window[1]:
            return
        copied = [
            c
            for tr, s in zip(message.transforms, stamps, strict=True)
            if (c := self.renamer.copy(tr, s)) is not None
        ]
        if copied:
            heapq.heappush(self._tf_heap, (t, self._tf_sequence, ros.tf_message(copied)))
            self._tf_sequence += 1

    def _flush_tf(self, until: int | None) -> Iterator[ChannelMessage]:
        while self._tf_heap and (until is None or self._tf_heap[0][0] <= until):
            t, _, message = heapq.heappop(self._tf_heap)
            yield ChannelMessage(topics.TF, t, message)
            self.report.tf_messages += 1

    def _frame(self, frame: _Frame, images: dict[str, bytes]) -> Iterator[Frame | ChannelMessage]:
        """The bag's /tf up to the frame, then the frame."""
        t = self.plan.log_time(frame.source_ns)
        yield from self._flush_tf(t)
        cameras = [
            CameraImage(
                camera.name,
                images[camera.name],
                self._camera_info(camera.name, frame.image_stamps[camera.name]),
            )
            for camera in self.mapping.cameras
            if camera.name in images
        ]
        first, self._first_frame = self._first_frame, False
        static = (
            self._static_transforms(t)
            if first and (self.mapping.tf or self.mapping.tf_static)
            else []
        )
        states = frame_states(self.track, frame.source_ns, frame.has_future)
        now = states.sample
        yield Frame(
            name=frame_name(self.sequence_id, frame.index),
            index=frame.index,
            t=t,
            pose=EgoPose(now.x, now.y, wrap_angle(now.yaw)),
            yaw_rate=now.yaw_rate,
            route=self._route(frame.source_ns),
            past=states.past,
            future=states.future,
            cameras=cameras,
            static_transforms=static,
            clip=frame.is_clip,
        )

    def _camera_info(self, camera: str, image_stamp: int) -> bytes | None:
        """The latest camera info at or before the image (else the first one after it)."""
        times = self.info_times.get(camera)
        if times is None or not len(times):
            return None
        at = max(int(np.searchsorted(times, image_stamp, side="right")) - 1, 0)
        return self.infos[camera][at][1]

    def _route(self, source_ns: int) -> RouteIntent:
        at = int(np.searchsorted(self.route_t, source_ns, side="right")) - 1
        return self.route_v[at] if at >= 0 else RouteIntent.UNKNOWN

    def _static_transforms(self, t: int) -> list[object]:
        """All static transforms, for one message, so a reader keeping only the latest
        /tf_static still has every one: the bag's, and each camera's image frame linked to the
        log's ``camera_<name>_optical`` (the same frame, renamed)."""
        transforms = [
            c
            for _, _, transform in sorted(self.scan.static.values(), key=lambda v: v[:2])
            if (c := self.renamer.copy(transform, t)) is not None
        ]
        for camera in self.mapping.cameras:
            source = self.scan.camera_frames.get(camera.name, "")
            target = topics.camera_frame(camera.name)
            if source and self.renamer(source) != target:
                transforms.append(
                    ros.transform_stamped(
                        t, self.renamer(source), target, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)
                    )
                )
        return transforms

    def metadata(self) -> SequenceMetadata:
        mapping = self.mapping
        return SequenceMetadata(
            converter=CONVERTER,
            source={"source_bag": Path(self.report.bag).name},
            cameras=[c.name for c in mapping.cameras],
            odometry_breaks=len(self.track.gaps()),
            records={
                "rosbag": {
                    "source_bag": str(Path(self.report.bag).resolve()),
                    "bag_format": self.report.bag_format,
                    "mapping": mapping.to_json(),
                    "mapping_file": str(self.mapping_path or ""),
                    "frame_rate_hz": repr(mapping.frame_rate_hz),
                    "clock_camera": mapping.clock_camera,
                    "stamps": mapping.stamps,
                    "start_time_ns": str(self.plan.start_ns),
                    "ego_topic": mapping.ego_topic,
                    "ego_type": mapping.ego_type,
                    "world_frame": self.scan.world_frame,
                    "ego_frame": self.renamer.ego,
                }
            },
        )


def _changes(infos: list[tuple[int, bytes]]) -> list[tuple[int, bytes]]:
    """Camera infos in time order, each kept only where it differs from the one before: a
    calibration rarely changes, and a long bag repeats it thousands of times."""
    kept: list[tuple[int, bytes]] = []
    for t, cdr in sorted(infos, key=lambda info: info[0]):
        if not kept or kept[-1][1] != cdr:
            kept.append((t, cdr))
    return kept


# --- the whole import -------------------------------------------------------------------------


def import_bag(
    bag: Path, options: ImportOptions, progress: ImportProgress | None = None
) -> ImportReport:
    """Convert ``bag`` into one silog log; see the module docstring."""
    progress = progress or ImportProgress()
    started = time.monotonic()
    paths, bag_format = bag_paths(Path(bag))
    label = str(bag)
    mapping = options.mapping
    sequence_id = mapping.sequence_id or sanitized_sequence_id(
        Path(bag).stem if Path(bag).is_file() else Path(bag).resolve().name
    )
    as_folder = options.out_is_dir or options.out.is_dir()
    target = options.out / f"{sequence_id}.mcap" if as_folder else options.out
    report = ImportReport(bag=str(bag), bag_format=bag_format, sequence_id=sequence_id)
    annotator = AnnotatorChoice(options.annotator).for_sequence(sequence_id)
    with _open_bag(paths, label) as reader:
        context = _Context(reader, mapping, label)
        connections = _mapped_connections(reader, mapping, label)
        total = sum(c.msgcount for c in connections)
        progress.pass_started("scan bag", total)
        scan = _scan(context, connections, progress)
        track = EgoTrack(
            np.array(scan.ego_t, dtype=np.int64),
            np.array(scan.ego_xyz, dtype=np.float64),
            np.array(scan.ego_yaw, dtype=np.float64),
        )
        plan = _plan_frames(mapping, scan, track, label, sequence_id)
        report.frames_without_past = plan.without_past
        report.issues.extend(plan.issues)
        target.parent.mkdir(parents=True, exist_ok=True)
        progress.pass_started("write log", total)
        sequence = _BagSequence(
            context, scan, track, plan, connections, progress, report, options.mapping_path
        )
        written = write_sequence(
            sequence, target, annotator=annotator, compression=options.compression
        )
    assert written is not None  # _plan_frames raises for a bag without a frame to write
    report.frames = written.frames
    report.frames_with_future = written.frames_with_future
    report.images = written.images
    report.clips = written.clips
    report.label_counts = written.label_counts
    report.log = str(target)
    report.output_bytes = target.stat().st_size
    report.seconds = time.monotonic() - started
    return report
