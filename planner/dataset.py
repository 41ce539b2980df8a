"""The planner's training data: every 2 Hz clip of a set of silog logs as flat arrays.

A log is read once per image size: its ``/label/clip`` messages, the odom -> base_link pose on
``/tf`` and the three front cameras at each clip's log time. The images are decoded and
downscaled into the cache (``planner/image_cache.py``) together with the clips' labels, so later
epochs and later runs read a memory map and never touch the JPEGs again.
"""

from __future__ import annotations

import functools
import hashlib
import itertools
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from mcap.records import Channel, Message, Schema

from silog.log_reader import LogError, iter_raw_messages, read_summary
from silog.logformat import topics
from silog.logformat.clips import FRONT_CAMERAS
from silog.logformat.frames import split_frame_name
from silog.logformat.taxonomy import INTENT_INDEX, INTENTS
from silog.logformat.trajectory import FUTURE_STEPS, PAST_STEPS
from silog.logs.decoding import decode_or_raise
from silog.planner import image_cache
from silog.planner.image_cache import ImageDecodeError
from silog.schema_decoder import SchemaDecoder

__all__ = [
    "FRONT_CAMERAS",
    "ROUTES",
    "ClipArrays",
    "DatasetError",
    "clips_in_windows",
    "load_clips",
    "sequence_windows",
    "split_by_log",
]

ROUTES = ("UNKNOWN", "GO_STRAIGHT", "GO_LEFT", "GO_RIGHT")  # index = WOD RouteCommand code
PAST_FIELDS = ("pos_x", "pos_y", "vel_x", "vel_y", "accel_x", "accel_y")

_ROUTE_INDEX = {name: index for index, name in enumerate(ROUTES)}
_IMAGE_TOPICS = {topics.camera_image_topic(c): n for n, c in enumerate(FRONT_CAMERAS)}
_TOPICS = [topics.LABEL_CLIP, topics.TF, *_IMAGE_TOPICS]

Progress = Callable[[int, int], None]


class DatasetError(Exception):
    """A log that cannot feed the planner; the message names the file and the reason."""


class LogReadError(DatasetError):
    """A log the reading layer could not read (damaged, unreadable): a caller that skips bad
    logs (``load_clips(on_damaged=...)``) skips these, not logs that merely hold no clips."""


@dataclass(frozen=True)
class ClipArrays:
    """Every clip of a set of logs, ordered by (log order given, clip_index)."""

    images: np.ndarray  # uint8 (N, 3, H, W, 3), FRONT_CAMERAS order; read-only memmap of the cache
    past: np.ndarray  # float32 (N, 16, 6): x, y, vx, vy, ax, ay, clip ego frame (no accel -> 0)
    future: np.ndarray  # float32 (N, 20, 2); zeros where has_future is False
    has_future: np.ndarray  # bool (N,)
    pose: np.ndarray  # float64 (N, 3): x, y, yaw of base_link in the log's odom frame
    time_ns: np.ndarray  # int64 (N,): log time of the clip's /label/clip message
    route: np.ndarray  # int64 (N,): index into ROUTES
    intent: np.ndarray  # int64 (N,): 0..19, -1 for none
    pseudo_label: np.ndarray  # bool (N,): no intent, or a rules intent the rules could not decide
    speed: np.ndarray  # float32 (N,): norm of the last past velocity
    log_index: np.ndarray  # int64 (N,): index into log_paths
    clip_index: np.ndarray  # int64 (N,)
    frame_names: tuple[str, ...]
    cot_texts: tuple[str, ...]
    vqa: tuple[tuple[tuple[str, str], ...], ...]  # per clip, (question, answer) pairs
    lon_actions: tuple[str, ...]
    lat_actions: tuple[str, ...]
    # Counterfactual groups (silog synth wod): sequences that share ego history and route at
    # their decision clips but whose futures depend on what the cameras show; "" when none.
    counterfactual_group: tuple[str, ...]
    counterfactual_variant: tuple[str, ...]
    counterfactual_decision: np.ndarray  # bool (N,): a decision clip of its group
    log_paths: tuple[Path, ...]
    data_hash: str  # sha256 hex over the clips' content and the image size, not their paths
    clip_digests: tuple[str, ...] = ()  # sha256 hex per clip; what data_hash is made of

    def __len__(self) -> int:
        return len(self.time_ns)

    @functools.cached_property
    def predecessors(self) -> np.ndarray:
        """Position of each clip's predecessor (same log, clip index one less), -1 where none;
        computed once, since every training step's inputs look it up."""
        order = np.lexsort((self.clip_index, self.log_index))
        before = np.full(len(self), -1, dtype=np.int64)
        if len(order) > 1:
            follows = (self.log_index[order[1:]] == self.log_index[order[:-1]]) & (
                self.clip_index[order[1:]] == self.clip_index[order[:-1]] + 1
            )
            before[order[1:][follows]] = order[:-1][follows]
        return before

    def subset(self, indices: np.ndarray) -> ClipArrays:
        """The clips at ``indices`` (integer positions or a boolean mask), in this set's order:
        positions are sorted, so windows and predecessor links stay valid. A contiguous range
        keeps ``images`` a memmap view; any other selection copies those images into memory."""
        picked = _positions(indices, len(self))
        if len(picked) and picked[-1] - picked[0] + 1 == len(picked):
            images = self.images[picked[0] : picked[-1] + 1]
        elif len(picked):
            images = self.images[picked]
        else:
            images = self.images[:0]
        digests = tuple(self.clip_digests[i] for i in picked) if self.clip_digests else ()
        log_index = self.log_index[picked]
        if digests:
            data_hash = _data_hash(images.shape[2:4], log_index, digests)
        else:
            data_hash = hashlib.sha256(
                f"{self.data_hash}/subset/".encode() + picked.tobytes()
            ).hexdigest()
        return ClipArrays(
            images=images,
            past=self.past[picked],
            future=self.future[picked],
            has_future=self.has_future[picked],
            pose=self.pose[picked],
            time_ns=self.time_ns[picked],
            route=self.route[picked],
            intent=self.intent[picked],
            pseudo_label=self.pseudo_label[picked],
            speed=self.speed[picked],
            log_index=log_index,
            clip_index=self.clip_index[picked],
            frame_names=tuple(self.frame_names[i] for i in picked),
            cot_texts=tuple(self.cot_texts[i] for i in picked),
            vqa=tuple(self.vqa[i] for i in picked),
            lon_actions=tuple(self.lon_actions[i] for i in picked),
            lat_actions=tuple(self.lat_actions[i] for i in picked),
            counterfactual_group=tuple(self.counterfactual_group[i] for i in picked),
            counterfactual_variant=tuple(self.counterfactual_variant[i] for i in picked),
            counterfactual_decision=self.counterfactual_decision[picked],
            log_paths=self.log_paths,
            data_hash=data_hash,
            clip_digests=digests,
        )


def load_clips(
    logs: Sequence[Path],
    cache_dir: Path,
    image_size: tuple[int, int],
    *,
    progress: Progress | None = None,
    on_damaged: Callable[[str], None] | None = None,
    check_crc: bool = True,
) -> ClipArrays:
    """Every clip of ``logs`` with its front images at ``image_size`` = (height, width).

    A log's first load decodes its clip images into ``cache_dir``; later loads of the same
    unchanged file map the cache. ``progress(done, total)`` is called with 0 first, then after
    each log. With ``on_damaged``, a log that cannot be read is handed to it (its located
    error) and left out, as the CLI's other commands skip bad logs; without it, it is raised.
    ``check_crc`` off skips the logs' checksums (--no-crc-check).
    """
    size = _image_size(image_size)
    paths = tuple(Path(p) for p in logs)
    if not paths:
        raise DatasetError("no logs given")
    seen: dict[Path, Path] = {}
    for path in paths:
        resolved = path.resolve()
        if resolved in seen:
            # The same clips twice would sit on both sides of a train/val split.
            raise DatasetError(f"{path}: listed twice (also as {seen[resolved]})")
        seen[resolved] = path
    decoder = SchemaDecoder()
    parts: list[tuple[dict[str, Any], np.ndarray, _LogColumns]] = []
    if progress is not None:
        progress(0, len(paths))
    read: list[Path] = []
    for done, path in enumerate(paths, start=1):
        try:
            parts.append(_load_log(path, Path(cache_dir), size, decoder, check_crc))
            read.append(path)
        except LogReadError as exc:
            if on_damaged is None:
                raise
            on_damaged(str(exc))
        if progress is not None:
            progress(done, len(paths))
    if not parts:
        raise DatasetError(f"no readable log among {', '.join(map(str, paths))}")
    paths = tuple(read)
    if len(parts) == 1:
        images = parts[0][1]
    else:
        images = image_cache.concatenated(
            Path(cache_dir), [(key, imgs) for key, imgs, _ in parts], size
        )
    return _assemble(images, [columns for _, _, columns in parts], paths, size)


CLIP_TOPICS: tuple[str, ...] = tuple(_TOPICS)  # what one clip is built from


def clip_from_messages(
    source: Path,
    group: Sequence[tuple[Schema | None, Channel, Message]],
    image_size: tuple[int, int],
    decoder: SchemaDecoder,
) -> ClipArrays | None:
    """The clip of one timestamp's messages (a live replay's), or None when the group holds no
    /label/clip. ``source`` only names the origin in errors."""
    size = _image_size(image_size)
    clips: list[_Clip] = []
    _add_clip(source, list(group), size, decoder, clips)
    if not clips:
        return None
    return _assemble(np.stack([c.images for c in clips]), [_columns(clips)], (source,), size)


def sequence_windows(
    clips: ClipArrays, length: int, *, stride: int | None = None, require_future: bool = True
) -> list[np.ndarray]:
    """Runs of up to ``length`` clips with consecutive clip indices in one log, one every
    ``stride`` clips (default ``length``: each clip in exactly one window). A run shorter than
    ``length``, and the end of a longer one, give a shorter window, so no clip is lost. With
    ``require_future`` only clips with a future take part (a missing one breaks the run)."""
    if length < 1:
        raise ValueError(f"window length must be at least 1, got {length}")
    step = length if stride is None else stride
    if step < 1:
        raise ValueError(f"stride must be at least 1, got {step}")
    candidates = np.flatnonzero(clips.has_future) if require_future else np.arange(len(clips))
    candidates = candidates[np.lexsort((clips.clip_index[candidates], clips.log_index[candidates]))]
    windows: list[np.ndarray] = []
    for run in _consecutive_runs(clips, candidates):
        for start in range(0, len(run), step):
            windows.append(run[start : start + length])
            if start + length >= len(run):
                break
    return windows


def clips_in_windows(clips: ClipArrays, windows: Sequence[tuple[Path, int, int]]) -> np.ndarray:
    """Sorted positions of the clips whose log (by resolved path) and log time fall in
    ``[start_ns, end_ns]`` of any window; windows on logs not in ``clips`` select nothing."""
    by_log: dict[Path, list[int]] = {}
    for index, path in enumerate(clips.log_paths):
        by_log.setdefault(Path(path).resolve(), []).append(index)
    sorted_by_log: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    picked: list[np.ndarray] = []
    for log, start_ns, end_ns in windows:
        for log_index in by_log.get(Path(log).resolve(), []):
            if log_index not in sorted_by_log:
                members = np.flatnonzero(clips.log_index == log_index)
                members = members[np.argsort(clips.time_ns[members], kind="stable")]
                sorted_by_log[log_index] = (members, clips.time_ns[members])
            members, times = sorted_by_log[log_index]
            lo = np.searchsorted(times, int(start_ns), side="left")
            hi = np.searchsorted(times, int(end_ns), side="right")
            picked.append(members[lo:hi])
    if not picked:
        return np.zeros(0, dtype=np.int64)
    return np.unique(np.concatenate(picked)).astype(np.int64)


def split_by_log(
    clips: ClipArrays, val_fraction: float, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """(train, val) positions, split by whole sequences: all logs of one sequence id (a log
    and its relabelled copy, or several cuts of it) fall on the same side.

    Sequences are ranked by a hash of (seed, sequence id), so the split depends neither on the
    order nor on the location of the logs, and adding logs moves no existing sequence across.
    With ``val_fraction`` > 0 and at least two sequences, val gets at least one and train keeps
    at least one; 0 puts everything in train.
    """
    if not 0.0 <= val_fraction < 1.0:
        raise ValueError(f"val_fraction must be in [0, 1), got {val_fraction}")
    unit_of_log = {
        int(i): _sequence_id(clips.frame_names[first], clips.log_paths[int(i)])
        for i, first in zip(*np.unique(clips.log_index, return_index=True), strict=True)
    }
    ranked = sorted(
        set(unit_of_log.values()), key=lambda s: hashlib.sha256(f"{seed}/{s}".encode()).hexdigest()
    )
    count = round(val_fraction * len(ranked))
    if val_fraction > 0 and len(ranked) >= 2:
        count = min(max(count, 1), len(ranked) - 1)
    chosen = set(ranked[:count])
    val_mask = np.isin(clips.log_index, [i for i, unit in unit_of_log.items() if unit in chosen])
    return np.flatnonzero(~val_mask).astype(np.int64), np.flatnonzero(val_mask).astype(np.int64)


# --- reading one log --------------------------------------------------------------------------


@dataclass(frozen=True)
class _LogColumns:
    """One log's clips, sorted by clip index: everything but the images."""

    time_ns: np.ndarray
    clip_index: np.ndarray
    past: np.ndarray
    future: np.ndarray
    has_future: np.ndarray
    pose: np.ndarray
    route: np.ndarray
    intent: np.ndarray
    pseudo_label: np.ndarray
    frame_names: tuple[str, ...]
    cot_texts: tuple[str, ...]
    vqa: tuple[tuple[tuple[str, str], ...], ...]
    lon_actions: tuple[str, ...]
    lat_actions: tuple[str, ...]
    counterfactual_group: tuple[str, ...]
    counterfactual_variant: tuple[str, ...]
    counterfactual_decision: np.ndarray
    digests: tuple[str, ...]

    def to_json(self) -> dict[str, Any]:
        # float32 -> Python float -> JSON -> float32 is exact, and so is float64 via repr.
        return {
            "time_ns": self.time_ns.tolist(),
            "clip_index": self.clip_index.tolist(),
            "past": self.past.tolist(),
            "future": self.future.tolist(),
            "has_future": self.has_future.tolist(),
            "pose": self.pose.tolist(),
            "route": self.route.tolist(),
            "intent": self.intent.tolist(),
            "pseudo_label": self.pseudo_label.tolist(),
            "frame_names": list(self.frame_names),
            "cot_texts": list(self.cot_texts),
            "vqa": [[list(pair) for pair in pairs] for pairs in self.vqa],
            "lon_actions": list(self.lon_actions),
            "lat_actions": list(self.lat_actions),
            "counterfactual_group": list(self.counterfactual_group),
            "counterfactual_variant": list(self.counterfactual_variant),
            "counterfactual_decision": self.counterfactual_decision.tolist(),
            "digests": list(self.digests),
        }

    @staticmethod
    def from_json(meta: dict[str, Any]) -> _LogColumns:
        n = int(meta["clips"])
        columns = _LogColumns(
            time_ns=np.asarray(meta["time_ns"], dtype=np.int64).reshape(n),
            clip_index=np.asarray(meta["clip_index"], dtype=np.int64).reshape(n),
            past=np.asarray(meta["past"], dtype=np.float32).reshape(n, PAST_STEPS, 6),
            future=np.asarray(meta["future"], dtype=np.float32).reshape(n, FUTURE_STEPS, 2),
            has_future=np.asarray(meta["has_future"], dtype=bool).reshape(n),
            pose=np.asarray(meta["pose"], dtype=np.float64).reshape(n, 3),
            route=np.asarray(meta["route"], dtype=np.int64).reshape(n),
            intent=np.asarray(meta["intent"], dtype=np.int64).reshape(n),
            pseudo_label=np.asarray(meta["pseudo_label"], dtype=bool).reshape(n),
            frame_names=tuple(str(s) for s in meta["frame_names"]),
            cot_texts=tuple(str(s) for s in meta["cot_texts"]),
            vqa=tuple(tuple((str(q), str(a)) for q, a in pairs) for pairs in meta["vqa"]),
            lon_actions=tuple(str(s) for s in meta["lon_actions"]),
            lat_actions=tuple(str(s) for s in meta["lat_actions"]),
            counterfactual_group=tuple(str(s) for s in meta["counterfactual_group"]),
            counterfactual_variant=tuple(str(s) for s in meta["counterfactual_variant"]),
            counterfactual_decision=np.asarray(meta["counterfactual_decision"], dtype=bool).reshape(
                n
            ),
            digests=tuple(str(s) for s in meta["digests"]),
        )
        texts = (columns.frame_names, columns.cot_texts, columns.vqa, columns.lon_actions)
        others = (columns.lat_actions, columns.counterfactual_group, columns.counterfactual_variant)
        if any(len(t) != n for t in (*texts, *others, columns.digests)):
            raise ValueError("metadata columns of different lengths")
        return columns


@dataclass(frozen=True)
class _Clip:
    time_ns: int
    clip_index: int
    frame_name: str
    past: np.ndarray  # (16, 6) float32
    future: np.ndarray  # (20, 2) float32
    has_future: bool
    pose: tuple[float, float, float]
    route: int
    intent: int
    pseudo_label: bool
    cot_text: str
    vqa: tuple[tuple[str, str], ...]
    lon_action: str
    lat_action: str
    counterfactual_group: str
    counterfactual_variant: str
    counterfactual_decision: bool
    images: np.ndarray  # (3, H, W, 3) uint8

    def digest(self) -> str:
        """What the planner consumes of this clip, hashed (images at the cached size)."""
        text = json.dumps(
            [
                self.frame_name,
                self.clip_index,
                self.time_ns,
                self.has_future,
                self.route,
                self.intent,
                self.pseudo_label,
                self.cot_text,
                self.vqa,
                self.lon_action,
                self.lat_action,
                self.counterfactual_group,
                self.counterfactual_variant,
                self.counterfactual_decision,
            ]
        )
        h = hashlib.sha256(text.encode())
        for array in (self.past, self.future, np.asarray(self.pose, np.float64), self.images):
            h.update(np.ascontiguousarray(array).tobytes())
        return h.hexdigest()


def _load_log(
    path: Path,
    cache_dir: Path,
    size: tuple[int, int],
    decoder: SchemaDecoder,
    check_crc: bool = True,
) -> tuple[dict[str, Any], np.ndarray, _LogColumns]:
    if not path.is_file():
        raise DatasetError(f"{path}: no such log file")
    entry = image_cache.log_entry(cache_dir, path, size)
    cached = _cached(entry)
    if cached is None:
        images, columns = _read_log(path, size, decoder, check_crc)
        image_cache.write_entry(entry, images, columns.to_json())
        cached = _cached(entry)
        if cached is None:
            raise DatasetError(f"{path}: the cache entry {entry.meta_path} did not read back")
    return entry.key, cached[0], cached[1]


def _cached(entry: image_cache.CacheEntry) -> tuple[np.ndarray, _LogColumns] | None:
    found = image_cache.read_entry(entry)
    if found is None:
        return None
    images, meta = found
    try:
        return images, _LogColumns.from_json(meta)
    except (KeyError, ValueError, TypeError):
        return None  # a damaged entry is rebuilt


def _read_log(
    path: Path, size: tuple[int, int], decoder: SchemaDecoder, check_crc: bool = True
) -> tuple[np.ndarray, _LogColumns]:
    try:
        summary = read_summary(path, check_crc=check_crc)
    except LogError as exc:
        raise LogReadError(str(exc)) from exc
    counts = summary.statistics.channel_message_counts
    if not any(
        c.topic == topics.LABEL_CLIP and counts.get(cid, 0) for cid, c in summary.channels.items()
    ):
        raise DatasetError(
            f"{path}: no {topics.LABEL_CLIP} messages (convert or annotate it with an annotator)"
        )
    clips: list[_Clip] = []
    group: list[tuple[Schema | None, Channel, Message]] = []
    try:
        for schema, channel, message in iter_raw_messages(
            summary, topics=_TOPICS, check_crc=check_crc
        ):
            # All messages of a frame share its log time; keep one frame's worth at a time.
            if group and message.log_time != group[0][2].log_time:
                _add_clip(path, group, size, decoder, clips)
                group = []
            group.append((schema, channel, message))
        if group:
            _add_clip(path, group, size, decoder, clips)
    except LogError as exc:
        raise LogReadError(str(exc)) from exc
    clips.sort(key=lambda c: c.clip_index)
    for before, after in itertools.pairwise(clips):
        if before.clip_index == after.clip_index:
            raise DatasetError(
                f"{path}: clip index {after.clip_index} twice ({before.frame_name}, "
                f"{after.frame_name})"
            )
    return np.stack([c.images for c in clips]), _columns(clips)


def _add_clip(
    path: Path,
    group: list[tuple[Schema | None, Channel, Message]],
    size: tuple[int, int],
    decoder: SchemaDecoder,
    clips: list[_Clip],
) -> None:
    by_topic: dict[str, list[tuple[Schema | None, Message]]] = {}
    for schema, channel, message in group:
        by_topic.setdefault(channel.topic, []).append((schema, message))
    labels = by_topic.get(topics.LABEL_CLIP, [])
    if not labels:
        return
    t = group[0][2].log_time
    if len(labels) > 1:
        raise DatasetError(f"{path}: {len(labels)} {topics.LABEL_CLIP} messages at t={t} ns")
    label = _decode(path, decoder, topics.LABEL_CLIP, *labels[0], at=f"at t={t} ns")
    where = f"{path}: clip {label.clip_index} (frame {label.frame_name}, t={t} ns)"
    images = []
    for topic in _IMAGE_TOPICS:
        found = by_topic.get(topic)
        if not found:
            raise DatasetError(f"{where}: no {topic} message at the clip's log time")
        image = _decode(path, decoder, topic, *found[0], at=f"frame {label.frame_name}")
        try:
            images.append(image_cache.decode_image(bytes(image.data), size))
        except ImageDecodeError as exc:
            raise DatasetError(f"{where}: {topic}: {exc}") from exc
    clips.append(
        _Clip(
            time_ns=t,
            clip_index=int(label.clip_index),
            frame_name=str(label.frame_name),
            past=_past(where, label.past),
            future=_future(where, label.future),
            has_future=len(label.future.pos_x) > 0,
            pose=_pose(where, path, decoder, by_topic.get(topics.TF, [])),
            route=_route(where, label.route_command),
            intent=_intent(where, label.intent, int(label.intent_index)),
            pseudo_label=int(label.intent_index) < 0
            or (label.intent_source == "rules" and bool(label.needs_llm)),
            cot_text=str(label.cot_text),
            vqa=tuple((str(p.question), str(p.answer)) for p in label.vqa),
            lon_action=str(label.lon_action),
            lat_action=str(label.lat_action),
            # Logs written before counterfactual groups existed have no such fields.
            counterfactual_group=str(getattr(label, "counterfactual_group", "")),
            counterfactual_variant=str(getattr(label, "counterfactual_variant", "")),
            counterfactual_decision=bool(getattr(label, "counterfactual_decision", False)),
            images=np.stack(images),
        )
    )


def _decode(
    path: Path,
    decoder: SchemaDecoder,
    topic: str,
    schema: Schema | None,
    message: Message,
    *,
    at: str,
) -> Any:
    """A ``topic`` message decoded; one that does not is a DatasetError saying where it is."""
    try:
        return decode_or_raise(decoder, path, topic, schema, message.data)
    except LogError as exc:
        raise DatasetError(f"{exc} ({at})") from None


def _past(where: str, past: Any) -> np.ndarray:
    columns = []
    for name in PAST_FIELDS:
        values = np.asarray(getattr(past, name), dtype=np.float32)
        if len(values) == 0 and name.startswith("accel"):
            values = np.zeros(PAST_STEPS, dtype=np.float32)  # optional in WOD-E2E
        if len(values) != PAST_STEPS:
            raise DatasetError(
                f"{where}: past.{name} has {len(values)} values, expected {PAST_STEPS}"
            )
        columns.append(values)
    return np.stack(columns, axis=1)


def _future(where: str, future: Any) -> np.ndarray:
    x = np.asarray(future.pos_x, dtype=np.float32)
    y = np.asarray(future.pos_y, dtype=np.float32)
    if len(x) == 0 and len(y) == 0:
        return np.zeros((FUTURE_STEPS, 2), dtype=np.float32)  # the test split has none
    if len(x) != FUTURE_STEPS or len(y) != FUTURE_STEPS:
        raise DatasetError(
            f"{where}: future has {len(x)} x and {len(y)} y values, expected {FUTURE_STEPS}"
        )
    return np.stack([x, y], axis=1)


def _pose(
    where: str, path: Path, decoder: SchemaDecoder, found: list[tuple[Schema | None, Message]]
) -> tuple[float, float, float]:
    for schema, message in found:
        tf = _decode(path, decoder, topics.TF, schema, message, at=where)
        for transform in tf.transforms:
            if (transform.header.frame_id, transform.child_frame_id) == (
                topics.ODOM_FRAME,
                topics.BASE_FRAME,
            ):
                t, q = transform.transform.translation, transform.transform.rotation
                yaw = math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y**2 + q.z**2))
                return (float(t.x), float(t.y), yaw)
    raise DatasetError(
        f"{where}: no {topics.ODOM_FRAME} -> {topics.BASE_FRAME} transform on {topics.TF}"
    )


def _route(where: str, name: str) -> int:
    if name not in _ROUTE_INDEX:
        raise DatasetError(f"{where}: unknown route command {name!r}")
    return _ROUTE_INDEX[name]


def _intent(where: str, name: str, index: int) -> int:
    expected = INTENT_INDEX.get(name, -1) if name else -1
    if name and name not in INTENT_INDEX:
        raise DatasetError(f"{where}: unknown intent {name!r}")
    if index != expected or not -1 <= index < len(INTENTS):
        raise DatasetError(f"{where}: intent {name!r} with intent_index {index}")
    return index


def _columns(clips: list[_Clip]) -> _LogColumns:
    return _LogColumns(
        time_ns=np.array([c.time_ns for c in clips], dtype=np.int64),
        clip_index=np.array([c.clip_index for c in clips], dtype=np.int64),
        past=np.stack([c.past for c in clips]).astype(np.float32),
        future=np.stack([c.future for c in clips]).astype(np.float32),
        has_future=np.array([c.has_future for c in clips], dtype=bool),
        pose=np.array([c.pose for c in clips], dtype=np.float64),
        route=np.array([c.route for c in clips], dtype=np.int64),
        intent=np.array([c.intent for c in clips], dtype=np.int64),
        pseudo_label=np.array([c.pseudo_label for c in clips], dtype=bool),
        frame_names=tuple(c.frame_name for c in clips),
        cot_texts=tuple(c.cot_text for c in clips),
        vqa=tuple(c.vqa for c in clips),
        lon_actions=tuple(c.lon_action for c in clips),
        lat_actions=tuple(c.lat_action for c in clips),
        counterfactual_group=tuple(c.counterfactual_group for c in clips),
        counterfactual_variant=tuple(c.counterfactual_variant for c in clips),
        counterfactual_decision=np.array([c.counterfactual_decision for c in clips], dtype=bool),
        digests=tuple(c.digest() for c in clips),
    )


# --- assembling -------------------------------------------------------------------------------


def _assemble(
    images: np.ndarray,
    parts: list[_LogColumns],
    paths: tuple[Path, ...],
    size: tuple[int, int],
) -> ClipArrays:
    def cat(name: str) -> np.ndarray:
        return np.concatenate([getattr(p, name) for p in parts])

    def joined(name: str) -> tuple[Any, ...]:
        return tuple(item for p in parts for item in getattr(p, name))

    past = cat("past")
    log_index = np.concatenate(
        [np.full(len(p.time_ns), i, dtype=np.int64) for i, p in enumerate(parts)]
    )
    digests = joined("digests")
    return ClipArrays(
        images=images,
        past=past,
        future=cat("future"),
        has_future=cat("has_future"),
        pose=cat("pose"),
        time_ns=cat("time_ns"),
        route=cat("route"),
        intent=cat("intent"),
        pseudo_label=cat("pseudo_label"),
        speed=np.hypot(past[:, -1, 2], past[:, -1, 3]).astype(np.float32),
        log_index=log_index,
        clip_index=cat("clip_index"),
        frame_names=joined("frame_names"),
        cot_texts=joined("cot_texts"),
        vqa=joined("vqa"),
        lon_actions=joined("lon_actions"),
        lat_actions=joined("lat_actions"),
        counterfactual_group=joined("counterfactual_group"),
        counterfactual_variant=joined("counterfactual_variant"),
        counterfactual_decision=cat("counterfactual_decision"),
        log_paths=paths,
        data_hash=_data_hash(size, log_index, digests),
        clip_digests=digests,
    )


def _data_hash(size: Sequence[int], log_index: np.ndarray, digests: Sequence[str]) -> str:
    """Over the clips in order, which of them share a log, and the image size; not over file
    paths, so moving or renaming the logs keeps the hash."""
    height, width = (int(v) for v in size)
    h = hashlib.sha256(f"silog-planner-data/{image_cache.CACHE_VERSION}/{height}x{width}".encode())
    _, group = np.unique(log_index, return_inverse=True)
    for number, digest in zip(group.tolist(), digests, strict=True):
        h.update(number.to_bytes(8, "little") + bytes.fromhex(digest))
    return h.hexdigest()


def _consecutive_runs(clips: ClipArrays, ordered: np.ndarray) -> list[np.ndarray]:
    if len(ordered) == 0:
        return []
    logs, index = clips.log_index[ordered], clips.clip_index[ordered]
    breaks = np.flatnonzero((np.diff(logs) != 0) | (np.diff(index) != 1)) + 1
    return np.split(ordered, breaks)


def _positions(indices: np.ndarray, n: int) -> np.ndarray:
    values = np.asarray(indices)
    if values.dtype == bool:
        if values.shape != (n,):
            raise ValueError(f"a boolean mask of {values.shape} for {n} clips")
        return np.flatnonzero(values).astype(np.int64)
    if values.size and not np.issubdtype(values.dtype, np.integer):
        raise ValueError(f"clip positions must be integers, got {values.dtype}")
    picked = np.sort(values.astype(np.int64).reshape(-1))
    if picked.size and (picked[0] < 0 or picked[-1] >= n):
        raise ValueError(f"clip positions out of range 0..{n - 1}")
    if picked.size > 1 and np.any(np.diff(picked) == 0):
        raise ValueError("clip positions repeat")
    return picked


def _image_size(image_size: tuple[int, int]) -> tuple[int, int]:
    size = tuple(image_size)
    if len(size) != 2 or not all(
        isinstance(v, int | np.integer) and not isinstance(v, bool) and v > 0 for v in size
    ):
        raise ValueError(f"image_size must be (height, width) in pixels, got {image_size!r}")
    return int(size[0]), int(size[1])


def _sequence_id(frame_name: str, log: Path) -> str:
    try:
        return split_frame_name(frame_name)[0]
    except ValueError:
        return str(Path(log).resolve())  # a log whose names are not in WOD form: its own group
