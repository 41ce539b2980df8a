"""The dataset adapter interface: what a converter of one more dataset implements, and the
one writer of what it yields (docs/ADAPTERS.md).

An adapter lives in its own folder, ``converters/<dataset>/``, and turns its dataset into
:class:`SequenceSource` objects, one a log: a sequence id, the frames in index order (each a
:class:`~silog.logformat.frame_writer.Frame` of plain values: ego pose and past, route
command, cameras, optional future and rated trajectories), with any other messages of the log
schema between them (:class:`ChannelMessage`), and, once the frames are through, the log's
metadata (:class:`SequenceMetadata`). :func:`write_sequence` writes one through the
:class:`~silog.logformat.frame_writer.FrameWriter`, labels its clips with an annotator, and
renames the log into place only when it is complete; :func:`write_sequences` writes each
sequence of an :class:`Adapter` as ``<sequence id>.mcap`` into a folder.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

from silog import __version__
from silog.annotate.choice import AnnotatorChoice
from silog.annotate.label import Annotator
from silog.annotate.writer import ClipLabelWriter
from silog.logformat import topics
from silog.logformat.frame_writer import CameraImage, EgoPose, Frame, FrameWriter
from silog.logformat.log_writer import LogWriter
from silog.logformat.trajectory import TrajectoryStates

__all__ = [
    "LOG_FORMAT",
    "Adapter",
    "CameraImage",
    "ChannelMessage",
    "EgoPose",
    "Frame",
    "SequenceMetadata",
    "SequenceSource",
    "WrittenSequence",
    "input_problem_line",
    "write_sequence",
    "write_sequences",
]

LOG_FORMAT = "silog/1"  # the "log_format" of every log's "silog" metadata record


def input_problem_line(kind: str, where: str, frame: str | None, message: str) -> str:
    """One line for input an adapter had to leave out, in the form every converter prints:
    ``kind: where (frame F): message``."""
    in_frame = f" (frame {frame})" if frame else ""
    return f"{kind}: {where}{in_frame}: {message}"


@dataclass(frozen=True)
class ChannelMessage:
    """A message on another channel of the log schema (``topics.TYPES``), written at its own
    log time ``t`` where it comes among the frames: a bag's ``/tf``."""

    topic: str
    t: int
    message: object


@dataclass(frozen=True)
class SequenceMetadata:
    """What the log's metadata says of its source, besides what the writer counts.

    ``converter``: the adapter (``converters.<dataset>``). ``source``: where the sequence came
    from, in the ``silog`` record after the sequence id (``{"source_bag": "drive.bag"}``).
    ``cameras``: the cameras the log was asked to hold. ``odometry_breaks``: where the
    ``odom`` track restarts. ``records``: the adapter's own metadata records, after ``silog``
    (``{"wod": {...}}``)."""

    converter: str
    source: dict[str, str]
    cameras: Sequence[str]
    odometry_breaks: int = 0
    records: dict[str, dict[str, str]] = field(default_factory=dict)


class SequenceSource(Protocol):
    """One sequence of a dataset: what becomes one log."""

    @property
    def sequence_id(self) -> str: ...

    def frames(self) -> Iterable[Frame | ChannelMessage]:
        """The frames in index order (log time ascending), other messages between them."""
        ...

    def metadata(self) -> SequenceMetadata:
        """Asked once every frame is through."""
        ...


class Adapter(Protocol):
    """A dataset: its sequences."""

    def sequences(self) -> Iterable[SequenceSource]: ...


@dataclass(frozen=True)
class WrittenSequence:
    """What went into one log."""

    sequence_id: str
    path: Path
    frames: int
    frames_with_future: int
    images: int
    clips: int
    label_counts: dict[str, int]
    fell_back_to_rules: int  # clips the annotator left to its rules fallback


def write_sequence(
    source: SequenceSource,
    path: Path,
    *,
    annotator: Annotator | None = None,
    compression: str = "none",
) -> WrittenSequence | None:
    """Write ``source`` into the log ``path``, its clips labelled by ``annotator`` (None: no
    labels). The log appears under ``path`` only when complete; None, and nothing there, when
    the source had no frame. Whatever the source raises stops the writing and leaves nothing."""
    log = LogWriter(path, compression=compression)
    try:
        written = _write(source, log, annotator)
    except BaseException:
        log.abort()
        raise
    if written is None:
        log.abort()
    else:
        log.close()
    return written


def write_sequences(
    adapter: Adapter,
    out_dir: Path,
    *,
    annotator: AnnotatorChoice | None = None,
    compression: str = "none",
) -> list[WrittenSequence]:
    """Each of ``adapter``'s sequences into ``out_dir/<sequence id>.mcap`` (annotator: rules
    unless told otherwise; ``AnnotatorChoice("none")`` writes no labels)."""
    choice = annotator or AnnotatorChoice()
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for source in adapter.sequences():
        path = out_dir / f"{source.sequence_id}.mcap"
        result = write_sequence(
            source,
            path,
            annotator=choice.for_sequence(source.sequence_id),
            compression=compression,
        )
        if result is not None:
            written.append(result)
    return written


def _write(
    source: SequenceSource, log: LogWriter, annotator: Annotator | None
) -> WrittenSequence | None:
    frame_writer = FrameWriter(log)
    labels = ClipLabelWriter(log, annotator) if annotator is not None else None
    sequence_id = source.sequence_id
    frames = with_future = images = rated = 0
    first: int | None = None
    last: int | None = None
    for item in source.frames():
        if isinstance(item, ChannelMessage):
            log.write(item.topic, topics.TYPES[item.topic], item.t, item.message)
            continue
        frame_writer.write(item)
        if labels is not None and item.clip:
            future = item.future if item.future is not None else TrajectoryStates()
            labels.add_clip(
                item.t,
                sequence_id,
                item.name,
                item.index,
                item.route.name,
                item.past,
                future,
                item.front_images(),
            )
        first = item.index if first is None else first
        last = item.index
        frames += 1
        with_future += item.has_future
        images += len(item.cameras)
        rated += bool(item.rated)
    if frames == 0:
        return None
    if labels is not None:
        labels.finish()
    described = source.metadata()
    records = {
        "silog": {
            "silog_version": __version__,
            "log_format": LOG_FORMAT,
            "converter": described.converter,
            "sequence_id": sequence_id,
            **described.source,
            "frame_count": str(frames),
            "first_frame_index": str(first),
            "last_frame_index": str(last),
            "rated_frames": str(rated),
            "odometry_breaks": str(described.odometry_breaks),
            "cameras": ",".join(described.cameras),
        },
        **described.records,
    }
    if labels is not None:
        records["annotation"] = labels.metadata()
    for name, data in records.items():
        log.add_metadata(name, data)
    return WrittenSequence(
        sequence_id,
        log.path,
        frames,
        with_future,
        images,
        labels.clip_count if labels is not None else 0,
        dict(labels.counts) if labels is not None else {},
        labels.fallbacks if labels is not None else 0,
    )
