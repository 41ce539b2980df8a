"""The second pass over a bag, as the rosbag adapter's
:class:`~silog.converters.interface.SequenceSource`: the images and ``/tf`` in, each frame given
out as soon as its images are in (its camera images and infos, ego pose, past and future, route
and, on the first frame, the static transforms), the bag's ``/tf`` between the frames."""

from __future__ import annotations

import heapq
from collections.abc import Iterator

import numpy as np
from rosbags.interfaces import Connection

from silog.converters.interface import (
    CameraImage,
    ChannelMessage,
    EgoPose,
    Frame,
    SequenceMetadata,
)
from silog.converters.rosbag.bag_reader import BagContext, read_messages
from silog.converters.rosbag.bag_scan import BagScan
from silog.converters.rosbag.ego_track import EgoTrack, frame_states, wrap_angle
from silog.converters.rosbag.errors import BagReadError, clock_text
from silog.converters.rosbag.frame_grid import FramePlan, GridFrame
from silog.converters.rosbag.import_report import ImportProgress, ImportReport
from silog.converters.rosbag.ros_messages import (
    TfRenamer,
    bare_frame_id,
    image_jpeg,
    is_self_transform,
)
from silog.logformat import ros_builders as ros
from silog.logformat import topics
from silog.logformat.frames import RouteIntent, frame_name

# A frame waits this long (in bag receive time) for /tf messages that arrive late, so the log's
# messages stay in time order.
TF_LATENESS_NS = 1_000_000_000
# Frames whose images are all in but which still wait for /tf: at most this many at once.
MAX_WAITING_FRAMES = 50


class BagSequence:
    """The frames of one bag, in index order; ``described`` is the log's metadata, known before
    the second pass begins."""

    def __init__(
        self,
        context: BagContext,
        scan: BagScan,
        track: EgoTrack,
        plan: FramePlan,
        renamer: TfRenamer,
        connections: list[Connection],
        progress: ImportProgress,
        report: ImportReport,
        described: SequenceMetadata,
    ) -> None:
        self.context = context
        self.mapping = context.mapping
        self.scan = scan
        self.track = track
        self.plan = plan
        self.renamer = renamer
        self.sequence_id = report.sequence_id
        self.connections = connections
        self.progress = progress
        self.report = report
        self.described = described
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
        # The frames' span, both ends included: a transform after the last frame would make
        # the log run past its last frame.
        span = (self.plan.log_time(frames[0].source_ns), self.plan.log_time(frames[-1].source_ns))
        ordinal = -1
        for ordinal, (connection, receive_ns, raw) in enumerate(
            read_messages(self.context.reader, self.connections, self.context.label)
        ):
            if ordinal in wanted:
                index, camera = wanted.pop(ordinal)
                jpeg = self._jpeg(connection, receive_ns, raw)
                images.setdefault(index, {})[camera] = jpeg
            elif connection.topic == self.mapping.tf:
                self._queue_tf(connection, receive_ns, raw, span)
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
        self.report.issues.extend(self.scan.self_transforms.issues())

    def metadata(self) -> SequenceMetadata:
        return self.described

    def _ready(
        self, frame: GridFrame, images: dict[int, dict[str, bytes]], receive_ns: int
    ) -> bool:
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
        self, connection: Connection, receive_ns: int, raw: bytes, span: tuple[int, int]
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
        if not span[0] <= t <= span[1]:
            return
        copied = []
        for transform, stamp in zip(message.transforms, stamps, strict=True):
            if is_self_transform(transform):
                frame = bare_frame_id(transform.child_frame_id)
                self.scan.self_transforms.add(connection.topic, frame, stamp / 1e9)
            elif (c := self.renamer.copy(transform, stamp)) is not None:
                copied.append(c)
        if copied:
            heapq.heappush(self._tf_heap, (t, self._tf_sequence, ros.tf_message(copied)))
            self._tf_sequence += 1

    def _flush_tf(self, until: int | None) -> Iterator[ChannelMessage]:
        while self._tf_heap and (until is None or self._tf_heap[0][0] <= until):
            t, _, message = heapq.heappop(self._tf_heap)
            yield ChannelMessage(topics.TF, t, message)
            self.report.tf_messages += 1

    def _frame(
        self, frame: GridFrame, images: dict[str, bytes]
    ) -> Iterator[Frame | ChannelMessage]:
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


def _changes(infos: list[tuple[int, bytes]]) -> list[tuple[int, bytes]]:
    """Camera infos in time order, each kept only where it differs from the one before: a
    calibration rarely changes, and a long bag repeats it thousands of times."""
    kept: list[tuple[int, bytes]] = []
    for t, cdr in sorted(infos, key=lambda info: info[0]):
        if not kept or kept[-1][1] != cdr:
            kept.append((t, cdr))
    return kept
