"""``silog annotate``: new clip labels for existing logs, written to new files.

Every message but ``/label/clip`` is copied with its bytes, times, sequence number and schema
unchanged; labels are recomputed from ``/ego/state``, ``/ego/future``, ``/wod/route`` and the
front cameras at each 2 Hz anchor and at the submission frame the log's ``wod`` metadata names.
Originals are never opened for writing.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mcap.records import Channel, Message, Schema

from silog.annotate.label import Annotator
from silog.annotate.writer import ClipLabelWriter
from silog.log_reader import LogSummary, iter_raw_messages, read_summary
from silog.logformat import topics
from silog.logformat.clips import FRONT_CAMERAS, extra_anchors, is_clip_anchor
from silog.logformat.frames import split_frame_name
from silog.logformat.log_writer import LogWriter
from silog.logformat.trajectory import TrajectoryStates, states_from_message
from silog.logs.decoding import decode_or_raise
from silog.schema_decoder import SchemaDecoder

_FRONT_IMAGE_TOPICS = {topics.camera_image_topic(c): c for c in FRONT_CAMERAS}


@dataclass(frozen=True)
class RelabelResult:
    source: Path
    target: Path
    messages_copied: int
    clips: int
    label_counts: dict[str, int]
    frames: frozenset[int] = frozenset()  # the frame indices of the log's /ego/state
    fallbacks: int = 0  # clips the annotator could not label and the rules did


def relabel_log(
    source: Path,
    target: Path,
    annotator: Annotator,
    summary: LogSummary | None = None,
    *,
    check_crc: bool = True,
) -> RelabelResult:
    """``source`` relabelled into ``target``; ``summary``, the source's summary where the
    caller has read it already. A source cut short gives a complete log of what was
    recovered."""
    if target.resolve() == source.resolve():
        raise ValueError(f"{source}: the output would overwrite the original; choose another --out")
    if summary is None:
        summary = read_summary(source, check_crc=check_crc)
    try:
        anchors = extra_anchors(summary.metadata.get("wod", {}))
    except ValueError as exc:
        raise ValueError(f"{source}: wod metadata: {exc}") from exc
    decoder = SchemaDecoder()
    copied = 0
    frames: set[int] = set()
    with LogWriter(target) as log:
        labels = ClipLabelWriter(log, annotator)
        group: list[tuple[Schema | None, Channel, Message]] = []

        def flush() -> None:
            nonlocal copied
            for schema, channel, message in group:
                log.copy_message(schema, channel, message)
                copied += 1
            frame_index = _add_clip(summary, group, decoder, labels, anchors)
            if frame_index is not None:
                frames.add(frame_index)
            group.clear()

        for schema, channel, message in iter_raw_messages(summary, check_crc=check_crc):
            if channel.topic == topics.LABEL_CLIP:
                continue
            if group and message.log_time != group[0][2].log_time:
                flush()
            group.append((schema, channel, message))
        if group:
            flush()
        labels.finish()
        metadata = {k: v for k, v in summary.metadata.items() if k != "annotation"}
        metadata["annotation"] = {**labels.metadata(), "relabelled_from": source.name}
        for name, data in metadata.items():
            log.add_metadata(name, data)
    return RelabelResult(
        source,
        target,
        copied,
        labels.clip_count,
        dict(labels.counts),
        frozenset(frames),
        labels.fallbacks,
    )


def _add_clip(
    summary: LogSummary,
    group: list[tuple[Schema | None, Channel, Message]],
    decoder: SchemaDecoder,
    labels: ClipLabelWriter,
    anchors: frozenset[int],
) -> int | None:
    """Labels the group's frame when it is a clip anchor; returns its frame index (None without
    /ego/state)."""
    decoded: dict[str, Any] = {}
    front: dict[str, bytes] = {}
    for schema, channel, message in group:
        if schema is None:
            continue
        if channel.topic in (topics.EGO_STATE, topics.EGO_FUTURE, topics.WOD_ROUTE):
            decoded[channel.topic] = decode_or_raise(
                decoder, summary, channel.topic, schema, message.data
            )
        elif channel.topic in _FRONT_IMAGE_TOPICS:
            image = decode_or_raise(decoder, summary, channel.topic, schema, message.data)
            front[_FRONT_IMAGE_TOPICS[channel.topic]] = bytes(image.data)
    state = decoded.get(topics.EGO_STATE)
    rated = any(channel.topic == topics.WOD_RATED for _, channel, _ in group)
    if state is None:
        return None
    if not (is_clip_anchor(state.frame_index, anchors) or rated):
        return state.frame_index
    future = decoded.get(topics.EGO_FUTURE)
    route = decoded.get(topics.WOD_ROUTE)
    labels.add_clip(
        group[0][2].log_time,
        split_frame_name(state.frame_name)[0],
        state.frame_name,
        state.frame_index,
        route.name if route is not None else "UNKNOWN",
        states_from_message(state.past),
        states_from_message(future) if future is not None else TrajectoryStates(),
        front,
    )
    return state.frame_index
