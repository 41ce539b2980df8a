"""silog logs to rosbag2 bags (``silog export rosbag2``).

A bag is a directory with ``metadata.yaml`` and one storage file (MCAP or SQLite), written with
rosbags' rosbag2 writer. Every message keeps its CDR bytes; its log time becomes the bag
timestamp. Each topic is one connection whose message definition is the log's own schema text
(the type followed by its ``MSG:`` dependencies, the format ``ros2 bag record`` stores), with the
REP-2016 type hash computed from that text, so the custom ``silog_msgs`` types travel with the
bag and any rosbag2 reader can decode them without installed packages.

Bags appear under their final name only when complete: each is written inside a temp directory
beside its target and renamed into place. An existing target is never touched.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import (
    CompressionFormat,
    CompressionMode,
    StoragePlugin,
    Writer,
    WriterError,
)
from rosbags.typesys import Stores, TypesysError, get_types_from_msg, get_typestore

from silog import __version__
from silog.log_reader import LogError, iter_raw_messages, read_summary
from silog.logformat import topics
from silog.replay.source import TopicFilter

STORAGES = ("mcap", "sqlite3")
COMPRESSIONS = ("none", "zstd")
# 8 is the newest layout Humble's rosbag2 can parse (QoS policies as integers inside a YAML
# string); Iron, Jazzy and later read it too. 9 is what Jazzy's `ros2 bag record` writes.
BAG_VERSIONS = (8, 9)

_PLUGINS = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
_STORAGE_SUFFIX = {"mcap": ".mcap", "sqlite3": ".db3"}
_PROGRESS_EVERY = 256  # messages between progress callbacks: cheap, yet smooth for big logs

# RMW_DURATION_INFINITE as rosbag2 stores it for a publisher that sets no deadline, lifespan or
# lease (what `ros2 bag record` writes for ordinary publishers).
_INFINITE = QosTime(9223372036, 854775807)


class RosbagExportError(Exception):
    """A log that cannot become a rosbag2 bag, or a bag that could not be written."""


class BagExistsError(RosbagExportError):
    """An output bag directory exists already; bags are never overwritten."""


def is_latched(topic: str, msgtype: str) -> bool:
    """Topics a late subscriber must still get: static transforms and camera infos, the same
    set ``silog replay`` serves on ``@latched``."""
    return (
        topic == topics.TF_STATIC
        or topic.endswith("/camera_info")
        or msgtype == topics.CAMERA_INFO_TYPE
    )


def offered_qos(latched: bool) -> Qos:
    """The offer ``ros2 bag record`` stores for a reliable publisher: history and depth are
    unknown (DDS discovery does not carry them), durations infinite; latched topics offer
    transient-local durability so ``ros2 bag play`` republishes them latched."""
    return Qos(
        history=QosHistory.UNKNOWN,
        depth=0,
        reliability=QosReliability.RELIABLE,
        durability=QosDurability.TRANSIENT_LOCAL if latched else QosDurability.VOLATILE,
        deadline=_INFINITE,
        lifespan=_INFINITE,
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=_INFINITE,
        avoid_ros_namespace_conventions=False,
    )


@dataclass(frozen=True)
class Rosbag2Options:
    storage: str = "mcap"
    # zstd: MCAP chunk compression (random access stays), SQLite whole-file compression (the
    # only kinds rosbag2 reads for each storage without per-message overhead).
    compression: str = "none"
    bag_version: int = 8
    topic_filter: TopicFilter = field(default_factory=TopicFilter)

    def __post_init__(self) -> None:
        if self.storage not in STORAGES:
            raise ValueError(f"storage {self.storage!r}: choose one of {', '.join(STORAGES)}")
        if self.compression not in COMPRESSIONS:
            raise ValueError(
                f"compression {self.compression!r}: choose one of {', '.join(COMPRESSIONS)}"
            )
        if self.bag_version not in BAG_VERSIONS:
            raise ValueError(f"bag version {self.bag_version}: choose 8 or 9")


@dataclass(frozen=True)
class TopicPlan:
    topic: str
    msgtype: str  # pkg/msg/Type
    msgdef: str  # the log's schema text, verbatim
    rihs01: str
    latched: bool
    channel_ids: tuple[int, ...]
    messages: int


@dataclass
class _TopicDraft:
    """A topic while its channels are gathered (a log may split one topic over channels)."""

    msgtype: str
    channel_ids: list[int] = field(default_factory=list)
    messages: int = 0


@dataclass(frozen=True)
class BagPlan:
    """What one log becomes, settled before anything is written."""

    source: Path
    target: Path
    topics: tuple[TopicPlan, ...]
    metadata: dict[str, dict[str, str]]

    @property
    def messages(self) -> int:
        return sum(t.messages for t in self.topics)


@dataclass(frozen=True)
class ExportedBag:
    source: Path
    bag: Path
    files: tuple[str, ...]
    storage: str
    compression: str
    bag_version: int
    messages: int
    start_ns: int
    end_ns: int
    topic_counts: dict[str, int]
    topics: tuple[TopicPlan, ...]

    def to_json(self) -> dict[str, Any]:
        return {
            "source": str(self.source),
            "bag": str(self.bag),
            "files": list(self.files),
            "storage": self.storage,
            "compression": self.compression,
            "bag_version": self.bag_version,
            "messages": self.messages,
            "start_ns": self.start_ns,
            "end_ns": self.end_ns,
            "duration_ns": self.end_ns - self.start_ns,
            "topics": [
                {
                    "topic": t.topic,
                    "type": t.msgtype,
                    "count": self.topic_counts.get(t.topic, 0),
                    "durability": "transient_local" if t.latched else "volatile",
                    "type_description_hash": t.rihs01,
                }
                for t in self.topics
            ],
        }


def ros2_type_name(name: str) -> str:
    """``pkg/Type`` -> ``pkg/msg/Type``: rosbag2 stores the full interface name."""
    parts = name.split("/")
    return f"{parts[0]}/msg/{parts[-1]}" if len(parts) == 2 else name


def type_hash(msgtype: str, msgdef: str) -> str:
    """The RIHS01 type hash of ``msgtype`` from its definition text alone; equal to the hash
    a ROS install computes when the definitions are the standard ones."""
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(msgdef, msgtype))
    return store.hash_rihs01(msgtype)


def bag_targets(logs: Sequence[Path], out: Path) -> list[tuple[Path, Path]]:
    """(source log, bag directory) pairs. One log file given: ``out`` is its bag. Several, or
    a directory of logs: one bag per log at ``out/<log stem>``."""
    sources: list[Path] = []
    expanded = False
    for log in logs:
        if log.is_dir():
            found = sorted(log.glob("*.mcap"))
            if not found:
                raise RosbagExportError(f"{log}: no .mcap logs in this directory")
            sources += found
            expanded = True
        else:
            sources.append(log)
    # A log named twice (a file and its directory, overlapping globs) is exported once.
    unique: dict[Path, Path] = {}
    for source in sources:
        unique.setdefault(source.resolve(), source)
    sources = list(unique.values())
    if not sources:
        raise RosbagExportError("no logs given")
    if len(sources) == 1 and not expanded:
        return [(sources[0], out)]
    if out.exists() and not out.is_dir():
        raise RosbagExportError(f"{out}: exists and is not a directory")
    pairs = [(source, out / source.stem) for source in sources]
    seen: dict[Path, Path] = {}
    for source, target in pairs:
        if target in seen:
            raise RosbagExportError(
                f"{seen[target]} and {source} would both become the bag {target}"
            )
        seen[target] = source
    return pairs


def plan_bag(source: Path, target: Path, topic_filter: TopicFilter | None = None) -> BagPlan:
    """Check that ``source`` is a complete silog-style MCAP (ROS 2 CDR channels with
    ``ros2msg`` schemas) and decide every connection of its bag."""
    keep = topic_filter or TopicFilter()
    try:
        summary = read_summary(source)
    except LogError as exc:
        raise RosbagExportError(str(exc)) from exc
    if summary.warning is not None:
        # A bag of half a log would look whole to ROS tools; the user decides, by recovering.
        raise RosbagExportError(
            f"{summary.warning}; not a complete MCAP file: write a complete copy with "
            "`silog export recover` first"
        )
    counts = summary.statistics.channel_message_counts
    definitions: dict[str, str] = {}
    chosen: dict[str, _TopicDraft] = {}
    for channel in sorted(summary.channels.values(), key=lambda c: c.id):
        if not keep(channel.topic):
            continue
        where = f"{source}: topic {channel.topic}"
        schema = summary.schemas.get(channel.schema_id)
        if schema is None:
            raise RosbagExportError(f"{where} has no schema; a bag connection needs a type")
        if channel.message_encoding != "cdr":
            raise RosbagExportError(
                f"{where} is {channel.message_encoding!r}-encoded; rosbag2 needs CDR"
            )
        if schema.encoding != "ros2msg":
            raise RosbagExportError(
                f"{where}: schema encoding {schema.encoding!r} (only ros2msg is exported)"
            )
        msgtype = ros2_type_name(schema.name)
        try:
            text = schema.data.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise RosbagExportError(f"{where}: schema text is not UTF-8 ({exc})") from exc
        # A bag stores one definition per type name (rosbag2 keys definitions by type), so two
        # versions of one type in a log cannot both travel.
        if definitions.setdefault(msgtype, text) != text:
            raise RosbagExportError(f"{source}: two different definitions of {msgtype}")
        draft = chosen.setdefault(channel.topic, _TopicDraft(msgtype))
        if draft.msgtype != msgtype:
            raise RosbagExportError(
                f"{where} carries both {draft.msgtype} and {msgtype}; a rosbag2 topic has one type"
            )
        draft.channel_ids.append(channel.id)
        draft.messages += counts.get(channel.id, 0)
    if not chosen:
        raise RosbagExportError(f"{source}: --topics/--exclude leave no topic to export")
    hashes: dict[str, str] = {}
    for msgtype, text in definitions.items():
        try:
            hashes[msgtype] = type_hash(msgtype, text)
        except (TypesysError, KeyError, ValueError) as exc:
            raise RosbagExportError(
                f"{source}: cannot parse the schema of {msgtype}: {exc}"
            ) from exc
    planned = tuple(
        TopicPlan(
            topic=topic,
            msgtype=draft.msgtype,
            msgdef=definitions[draft.msgtype],
            rihs01=hashes[draft.msgtype],
            latched=is_latched(topic, draft.msgtype),
            channel_ids=tuple(draft.channel_ids),
            messages=draft.messages,
        )
        for topic, draft in chosen.items()
    )
    return BagPlan(source=source, target=target, topics=planned, metadata=summary.metadata)


def plan_export(logs: Sequence[Path], out: Path, options: Rosbag2Options) -> list[BagPlan]:
    """Every bag of an export, checked in full before the first is written: no existing
    target, every source complete and exportable."""
    pairs = bag_targets(logs, out)
    existing = [target for _, target in pairs if target.exists() or target.is_symlink()]
    if existing:
        # The first and a count: the error stays one line however many bags a directory has.
        more = f" and {len(existing) - 1} more" if len(existing) > 1 else ""
        raise BagExistsError(f"output exists already, not overwriting: {existing[0]}{more}")
    return [plan_bag(source, target, options.topic_filter) for source, target in pairs]


def write_bag(
    plan: BagPlan, options: Rosbag2Options, on_messages: Callable[[int], None] | None = None
) -> ExportedBag:
    """Write one planned bag; ``on_messages(n)`` reports progress as messages are copied."""
    target = plan.target
    if target.exists() or target.is_symlink():
        raise BagExistsError(f"output exists already, not overwriting: {target}")
    created = _make_parents(target.parent)
    try:
        staging = Path(
            tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".partial", dir=target.parent)
        )
    except BaseException:
        _remove_empty(created)
        raise
    try:
        # The storage file is named after the bag directory, so the bag is built under its
        # final name inside the staging directory and only the directory is renamed.
        built = staging / target.name
        counts, first_ns, last_ns = _write(plan, built, options, on_messages)
        _fsync_tree(built)
        if target.exists() or target.is_symlink():
            raise BagExistsError(f"output appeared while writing, not overwriting: {target}")
        os.rename(built, target)
        _fsync_dir(target.parent)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        _remove_empty(created)
        raise
    staging.rmdir()
    return ExportedBag(
        source=plan.source,
        bag=target,
        files=tuple(sorted(p.name for p in target.iterdir())),
        storage=options.storage,
        compression=options.compression,
        bag_version=options.bag_version,
        messages=sum(counts.values()),
        start_ns=first_ns,
        end_ns=last_ns,
        topic_counts=counts,
        topics=plan.topics,
    )


def export_rosbag2(
    logs: Sequence[Path],
    out: Path,
    options: Rosbag2Options | None = None,
    on_messages: Callable[[int], None] | None = None,
) -> list[ExportedBag]:
    """Each log as a rosbag2 bag (see :func:`bag_targets` for where they go)."""
    options = options or Rosbag2Options()
    return [write_bag(plan, options, on_messages) for plan in plan_export(logs, out, options)]


def _write(
    plan: BagPlan,
    path: Path,
    options: Rosbag2Options,
    on_messages: Callable[[int], None] | None,
) -> tuple[dict[str, int], int, int]:
    writer = Writer(path, version=options.bag_version, storage_plugin=_PLUGINS[options.storage])
    if options.compression == "zstd":
        mode = CompressionMode.STORAGE if options.storage == "mcap" else CompressionMode.FILE
        writer.set_compression(mode, CompressionFormat.ZSTD)
    writer.set_custom_data("silog.source", plan.source.name)
    writer.set_custom_data("silog.version", __version__)
    writer.set_custom_data("silog.metadata", json.dumps(plan.metadata, sort_keys=True))
    counts = {t.topic: 0 for t in plan.topics}
    first_ns, last_ns = 0, 0
    written = pending = 0
    try:
        with writer:
            connections = {}
            for topic in plan.topics:
                connection = writer.add_connection(
                    topic.topic,
                    topic.msgtype,
                    msgdef=topic.msgdef,
                    rihs01=topic.rihs01,
                    serialization_format="cdr",
                    offered_qos_profiles=[offered_qos(topic.latched)],
                )
                for channel_id in topic.channel_ids:
                    connections[channel_id] = connection
            selected = list(counts)
            for _schema, channel, message in iter_raw_messages(plan.source, topics=selected):
                connection = connections.get(channel.id)
                if connection is None:
                    raise RosbagExportError(
                        f"{plan.source}: message on channel {channel.id} ({channel.topic}) "
                        "that the summary does not list"
                    )
                writer.write(connection, message.log_time, message.data)
                if written == 0:
                    first_ns = message.log_time  # messages come in log-time order
                last_ns = message.log_time
                counts[channel.topic] += 1
                written += 1
                pending += 1
                if on_messages is not None and pending >= _PROGRESS_EVERY:
                    on_messages(pending)
                    pending = 0
    except LogError as exc:
        raise RosbagExportError(str(exc)) from exc
    except WriterError as exc:
        raise RosbagExportError(f"{path}: {exc}") from exc
    if on_messages is not None and pending:
        on_messages(pending)
    return counts, first_ns, last_ns


def _make_parents(path: Path) -> list[Path]:
    """Create ``path`` and its missing ancestors; the ones created, deepest first, so a failed
    export can take back exactly what it made."""
    missing = []
    while not path.exists():
        missing.append(path)
        path = path.parent
    for directory in reversed(missing):
        directory.mkdir(exist_ok=True)
    return missing


def _remove_empty(directories: list[Path]) -> None:
    for directory in directories:
        try:
            directory.rmdir()
        except OSError:
            return  # not empty (another bag, someone else's file): keep it and its parents


def _fsync_tree(path: Path) -> None:
    """Flush the bag's files before the rename publishes it, so a crash cannot leave a bag
    under its final name whose storage is incomplete."""
    for child in path.iterdir():
        with open(child, "rb") as stream:
            os.fsync(stream.fileno())
    _fsync_dir(path)


def _fsync_dir(path: Path) -> None:
    descriptor = os.open(path, os.O_RDONLY)
    try:
        os.fsync(descriptor)
    finally:
        os.close(descriptor)
