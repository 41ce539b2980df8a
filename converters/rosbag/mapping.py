"""The mapping file of ``silog convert rosbag``: which of a bag's topics become which silog topics.

A YAML document (docs/ROSBAG.md has the format and a complete example). Unknown keys are
errors, so a typo cannot silently drop a camera or the ego motion source.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import yaml

DEFAULT_FRAME_RATE_HZ = 10.0
DEFAULT_JPEG_QUALITY = 90
STAMP_SOURCES = ("header", "receive")

# A camera name becomes a topic segment and a frame id (/camera/<name>/image,
# camera_<name>_optical).
_CAMERA_NAME = re.compile(r"[a-z][a-z0-9_]*")
# A sequence id becomes a file name and the head of every frame name "<id>-<index>".
_SEQUENCE_ID = re.compile(r"[A-Za-z0-9_.][A-Za-z0-9_.-]*")
_TOP_KEYS = {
    "sequence_id",
    "frame_rate",
    "clock_camera",
    "stamps",
    "jpeg_quality",
    "cameras",
    "ego",
    "tf",
    "tf_static",
    "route",
}
_CAMERA_KEYS = {"topic", "camera_info"}
_EGO_KEYS = {"odometry", "pose", "frame"}


class MappingError(ValueError):
    """A mapping file that cannot be used; the message names the file and the key."""


@dataclass(frozen=True)
class CameraMapping:
    name: str  # silog camera name: /camera/<name>/image
    topic: str  # sensor_msgs/CompressedImage or sensor_msgs/Image
    camera_info: str | None = None  # sensor_msgs/CameraInfo


@dataclass(frozen=True)
class BagMapping:
    cameras: tuple[CameraMapping, ...]
    clock_camera: str
    odometry: str | None = None  # nav_msgs/Odometry: the ego motion source ...
    pose: str | None = None  # ... or geometry_msgs/PoseStamped (exactly one of the two)
    ego_frame: str | None = None  # the bag's ego frame in tf; default: odometry child frame
    tf: str | None = None
    tf_static: str | None = None
    route: str | None = None  # std_msgs/String with a routing command name
    frame_rate_hz: float = DEFAULT_FRAME_RATE_HZ
    sequence_id: str | None = None  # default: the bag's name
    stamps: str = "header"  # which time orders messages: header.stamp or the bag's receive time
    jpeg_quality: int = DEFAULT_JPEG_QUALITY

    @property
    def ego_topic(self) -> str:
        topic = self.odometry or self.pose
        assert topic is not None
        return topic

    @property
    def ego_type(self) -> str:
        return "nav_msgs/msg/Odometry" if self.odometry else "geometry_msgs/msg/PoseStamped"

    def camera(self, name: str) -> CameraMapping:
        return next(c for c in self.cameras if c.name == name)

    def to_json(self) -> str:
        """The mapping as stored in a log's metadata (sorted keys, so equal mappings match)."""
        return json.dumps(asdict(self), sort_keys=True)


def load_mapping(path: Path) -> BagMapping:
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise MappingError(f"{path}: cannot read the mapping file: {exc}") from exc
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise MappingError(f"{path}:{line}: not UTF-8 (byte {exc.start} of the file)") from None
    try:
        data = yaml.load(text, Loader=_StrictLoader)  # a SafeLoader: plain data only
    except _DuplicateKeyError as exc:
        raise MappingError(f"{path}:{exc.line}: {exc.key}: key given twice") from None
    except yaml.YAMLError as exc:
        raise MappingError(f"{path}: not valid YAML: {exc}") from exc
    except RecursionError:
        raise MappingError(f"{path}: nested too deeply") from None
    return parse_mapping(data, str(path))


class _DuplicateKeyError(yaml.YAMLError):
    def __init__(self, key: object, line: int) -> None:
        self.key, self.line = key, line
        super().__init__(f"{key}: key given twice (line {line})")


class _StrictLoader(yaml.SafeLoader):
    """SafeLoader that refuses a key given twice in one mapping: PyYAML would let the second
    ``cameras:`` silently replace the first."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        seen: set[object] = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)  # type: ignore[no-untyped-call]
            try:
                duplicate = key in seen
            except TypeError:  # an unhashable key: the base class reports it
                continue
            if duplicate:
                raise _DuplicateKeyError(key, key_node.start_mark.line + 1)
            seen.add(key)
        return super().construct_mapping(node, deep=deep)


def parse_mapping(data: object, source: str = "<mapping>") -> BagMapping:
    """A :class:`BagMapping` from the decoded YAML document; ``source`` names it in errors."""
    top = _mapping(data, source, "the document")
    _no_unknown_keys(top, _TOP_KEYS, source, "")
    cameras = _cameras(top.get("cameras"), source)
    clock = top.get("clock_camera", cameras[0].name)
    if not isinstance(clock, str) or clock not in {c.name for c in cameras}:
        raise MappingError(
            f"{source}: clock_camera {clock!r} is not one of the mapped cameras "
            f"({', '.join(c.name for c in cameras)})"
        )
    ego = _mapping(top.get("ego"), source, "ego")
    _no_unknown_keys(ego, _EGO_KEYS, source, "ego.")
    odometry = _optional_topic(ego, "odometry", source, "ego.")
    pose = _optional_topic(ego, "pose", source, "ego.")
    if (odometry is None) == (pose is None):
        raise MappingError(
            f"{source}: ego needs exactly one motion source: 'odometry' (nav_msgs/Odometry) "
            "or 'pose' (geometry_msgs/PoseStamped)"
        )
    return BagMapping(
        cameras=cameras,
        clock_camera=clock,
        odometry=odometry,
        pose=pose,
        ego_frame=_optional_name(ego, "frame", source, "ego."),
        tf=_optional_topic(top, "tf", source, ""),
        tf_static=_optional_topic(top, "tf_static", source, ""),
        route=_optional_topic(top, "route", source, ""),
        frame_rate_hz=_frame_rate(top.get("frame_rate", DEFAULT_FRAME_RATE_HZ), source),
        sequence_id=_sequence_id(top.get("sequence_id"), source),
        stamps=_choice(top.get("stamps", "header"), STAMP_SOURCES, source, "stamps"),
        jpeg_quality=_jpeg_quality(top.get("jpeg_quality", DEFAULT_JPEG_QUALITY), source),
    )


def valid_sequence_id(value: str) -> bool:
    return _SEQUENCE_ID.fullmatch(value) is not None


def sanitized_sequence_id(name: str) -> str:
    """A bag name made usable as a sequence id (characters outside [A-Za-z0-9_.-] -> '_')."""
    cleaned = re.sub(r"[^A-Za-z0-9_.-]", "_", name).lstrip("-") or "bag"
    return cleaned


def _cameras(value: object, source: str) -> tuple[CameraMapping, ...]:
    entries = _mapping(value, source, "cameras")
    if not entries:
        raise MappingError(f"{source}: cameras maps no camera (at least one is the frame clock)")
    cameras = []
    for name, entry in entries.items():
        if not isinstance(name, str) or _CAMERA_NAME.fullmatch(name) is None:
            raise MappingError(
                f"{source}: camera name {name!r} must be lower-case letters, digits and '_' "
                "(it becomes /camera/<name>/image)"
            )
        if isinstance(entry, str):
            entry = {"topic": entry}
        entry = _mapping(entry, source, f"cameras.{name}")
        _no_unknown_keys(entry, _CAMERA_KEYS, source, f"cameras.{name}.")
        topic = _optional_topic(entry, "topic", source, f"cameras.{name}.")
        if topic is None:
            raise MappingError(f"{source}: cameras.{name} needs a 'topic'")
        info = _optional_topic(entry, "camera_info", source, f"cameras.{name}.")
        cameras.append(CameraMapping(name, topic, info))
    topics = [c.topic for c in cameras]
    duplicate = next((t for t in topics if topics.count(t) > 1), None)
    if duplicate is not None:
        raise MappingError(f"{source}: topic {duplicate} is mapped to two cameras")
    return tuple(cameras)


def _mapping(value: object, source: str, what: str) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        kind = "missing" if value is None else f"a {type(value).__name__}"
        raise MappingError(f"{source}: {what} must be a mapping of keys to values, it is {kind}")
    return value


def _no_unknown_keys(entries: Mapping[str, Any], known: set[str], source: str, prefix: str) -> None:
    unknown = sorted(str(k) for k in entries if k not in known)
    if unknown:
        raise MappingError(
            f"{source}: unknown key {prefix}{unknown[0]} (known: {', '.join(sorted(known))})"
        )


def _optional_topic(entries: Mapping[str, Any], key: str, source: str, prefix: str) -> str | None:
    value = entries.get(key)
    if value is None:
        return None
    if not isinstance(value, str) or not value.strip():
        raise MappingError(f"{source}: {prefix}{key} must be a topic name, got {value!r}")
    topic = value.strip()
    # ROS 1 topics may be written without the leading slash; bags store them with it.
    return topic if topic.startswith("/") else f"/{topic}"


def _optional_name(entries: Mapping[str, Any], key: str, source: str, prefix: str) -> str | None:
    value = entries.get(key)
    if value is None:
        return None
    if not isinstance(value, str) or not value.strip("/ "):
        raise MappingError(f"{source}: {prefix}{key} must be a frame id, got {value!r}")
    return value.strip().lstrip("/")


def _frame_rate(value: object, source: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise MappingError(f"{source}: frame_rate must be a number of Hz, got {value!r}")
    rate = float(value)
    if not math.isfinite(rate) or not 0.0 < rate <= 100.0:
        raise MappingError(f"{source}: frame_rate must be in (0, 100] Hz, got {value!r}")
    return rate


def _sequence_id(value: object, source: str) -> str | None:
    if value is None:
        return None
    text = str(value)
    if not valid_sequence_id(text):
        raise MappingError(
            f"{source}: sequence_id {value!r} may hold only letters, digits, '_', '.' and '-' "
            "(it names the log file and every frame)"
        )
    return text


def _choice(value: object, choices: tuple[str, ...], source: str, key: str) -> str:
    if value not in choices:
        raise MappingError(f"{source}: {key} must be one of {', '.join(choices)}, got {value!r}")
    return str(value)


def _jpeg_quality(value: object, source: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= 100:
        raise MappingError(f"{source}: jpeg_quality must be an integer 1-100, got {value!r}")
    return value
