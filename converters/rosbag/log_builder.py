"""The second pass over a bag: the images and ``/tf`` in, each frame written as soon as its
images are in (its camera images and infos, ego state, route, future, transforms and, on the
clip grid, its labels)."""

from __future__ import annotations

import heapq

import numpy as np
from rosbags.interfaces import Connection

from silog.annotate.choice import AnnotatorChoice
from silog.annotate.writer import ClipLabelWriter
from silog.converters.rosbag.bag_reader import BagContext, read_messages
from silog.converters.rosbag.bag_scan import BagScan
from silog.converters.rosbag.ego_track import EgoTrack, frame_states, wrap_angle
from silog.converters.rosbag.errors import BagReadError, clock_text
from silog.converters.rosbag.frame_grid import FramePlan, GridFrame
from silog.converters.rosbag.import_report import ImportProgress, ImportReport
from silog.converters.rosbag.ros_messages import TfRenamer, ego_state_message, image_jpeg
from silog.logformat import ros_builders as ros
from silog.logformat import topics
from silog.logformat.clips import FRONT_CAMERAS
from silog.logformat.frame_writer import EgoPose, FrameWriter
from silog.logformat.frames import RouteIntent, frame_name
from silog.logformat.log_writer import LogWriter
from silog.logformat.messages import message_class, serialize
from silog.logformat.stamped_cdr import TrailingBytesTemplate, restamp
from silog.logformat.trajectory import TrajectoryStates

# A frame waits this long (in bag receive time) for /tf messages that arrive late, so the log's
# messages stay in time order.
TF_LATENESS_NS = 1_000_000_000
# Frames whose images are all in but which still wait for /tf: at most this many at once.
MAX_WAITING_FRAMES = 50


class LogBuilder:
    def __init__(
        self,
        log: LogWriter,
        context: BagContext,
        scan: BagScan,
        track: EgoTrack,
        plan: FramePlan,
        sequence_id: str,
        annotator_name: str,
        report: ImportReport,
    ) -> None:
        self.log = log
        self.context = context
        self.mapping = context.mapping
        self.scan = scan
        self.track = track
        self.plan = plan
        self.sequence_id = sequence_id
        self.report = report
        annotator = AnnotatorChoice(annotator_name).for_sequence(sequence_id)
        self.labels = ClipLabelWriter(log, annotator) if annotator is not None else None
        ego_frame = self.mapping.ego_frame or scan.ego_child_frame or topics.BASE_FRAME
        self.renamer = TfRenamer(scan.world_frame, ego_frame)
        self.templates = {
            c.name: TrailingBytesTemplate(
                serialize(
                    message_class(topics.IMAGE_TYPE)(
                        header=ros.header(0, topics.camera_frame(c.name)),
                        format="jpeg",
                        data=np.zeros(0, dtype=np.uint8),
                    ),
                    topics.IMAGE_TYPE,
                )
            )
            for c in self.mapping.cameras
        }
        self.infos = {name: _changes(infos) for name, infos in scan.camera_infos.items()}
        self.info_times = {
            name: np.array([t for t, _ in infos], dtype=np.int64)
            for name, infos in self.infos.items()
        }
        self.frame_writer = FrameWriter(log)
        route_times = sorted(scan.routes, key=lambda r: r[0])
        self.route_t = np.array([t for t, _ in route_times], dtype=np.int64)
        self.route_v = [r for _, r in route_times]
        self.first_index: int | None = None
        self.last_index: int | None = None
        self._tf_heap: list[tuple[int, int, object]] = []
        self._tf_sequence = 0

    # The second pass: images and /tf in, frames out in index order.

    def run(self, connections: list[Connection], progress: ImportProgress) -> None:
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
            read_messages(self.context.reader, connections, self.context.label)
        ):
            if ordinal in wanted:
                index, camera = wanted.pop(ordinal)
                jpeg = self._jpeg(connection, receive_ns, raw)
                images.setdefault(index, {})[camera] = jpeg
            elif connection.topic == self.mapping.tf:
                self._queue_tf(connection, receive_ns, raw, window)
            while next_frame < len(frames) and self._ready(frames[next_frame], images, receive_ns):
                frame = frames[next_frame]
                self._write_frame(frame, images.pop(frame.index, {}))
                next_frame += 1
            if ordinal % 256 == 255:
                progress.messages_done(256)
        progress.messages_done((ordinal + 1) % 256)
        for frame in frames[next_frame:]:
            missing = set(frame.images) - set(images.get(frame.index, {}))
            if missing:  # the bag changed between the passes
                raise BagReadError(
                    f"{self.context.label}: the images of frame {frame.index} "
                    f"({', '.join(sorted(missing))}) were not found again"
                )
            self._write_frame(frame, images.pop(frame.index, {}))
        self._flush_tf(None)
        if self.labels is not None:
            self.labels.finish()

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

    def _flush_tf(self, until: int | None) -> None:
        while self._tf_heap and (until is None or self._tf_heap[0][0] <= until):
            t, _, message = heapq.heappop(self._tf_heap)
            self.log.write(topics.TF, topics.TYPES[topics.TF], t, message)
            self.report.tf_messages += 1

    def _write_frame(self, frame: GridFrame, images: dict[str, bytes]) -> None:
        t = self.plan.log_time(frame.source_ns)
        name = frame_name(self.sequence_id, frame.index)
        self._flush_tf(t)
        for camera in self.mapping.cameras:
            jpeg = images.get(camera.name)
            if jpeg is None:
                continue
            self.log.write_raw(
                topics.camera_image_topic(camera.name),
                topics.IMAGE_TYPE,
                t,
                self.templates[camera.name].fill(t, jpeg),
            )
            info = self._camera_info(camera.name, frame.image_stamps[camera.name])
            if info is not None:
                self.log.write_raw(
                    topics.camera_info_topic(camera.name),
                    topics.CAMERA_INFO_TYPE,
                    t,
                    restamp(info, t),
                )
            self.report.images += 1
        if self.first_index is None and (self.mapping.tf or self.mapping.tf_static):
            self._write_static(t)
        states = frame_states(self.track, frame.source_ns, frame.has_future)
        now = states.sample
        route = self._route(frame.source_ns)
        if self.frame_writer.write(
            t,
            EgoPose(now.x, now.y, wrap_angle(now.yaw)),
            ego_state_message(states, t, name, frame.index),
            route,
            states.future,
        ):
            self.report.frames_with_future += 1
        if self.labels is not None and frame.is_clip:
            front = {c: images[c] for c in FRONT_CAMERAS if c in images}
            self.labels.add_clip(
                t,
                self.sequence_id,
                name,
                frame.index,
                route.name,
                states.past,
                states.future if states.future is not None else TrajectoryStates(),
                front,
            )
        self.first_index = frame.index if self.first_index is None else self.first_index
        self.last_index = frame.index
        self.report.frames += 1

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

    def _write_static(self, t: int) -> None:
        """All static transforms in one message, so a reader keeping only the latest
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
        if transforms:
            self.log.write(
                topics.TF_STATIC, topics.TYPES[topics.TF_STATIC], t, ros.tf_message(transforms)
            )


def _changes(infos: list[tuple[int, bytes]]) -> list[tuple[int, bytes]]:
    """Camera infos in time order, each kept only where it differs from the one before: a
    calibration rarely changes, and a long bag repeats it thousands of times."""
    kept: list[tuple[int, bytes]] = []
    for t, cdr in sorted(infos, key=lambda info: info[0]):
        if not kept or kept[-1][1] != cdr:
            kept.append((t, cdr))
    return kept
