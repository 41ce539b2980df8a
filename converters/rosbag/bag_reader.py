"""A bag opened with rosbags: its paths and format, its messages and their decoding with storage
failures as :class:`~silog.converters.rosbag.errors.BagReadError`, and each message's time."""

from __future__ import annotations

import sqlite3
import struct
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.interfaces import Connection
from rosbags.rosbag1 import ReaderError as Ros1ReaderError
from rosbags.rosbag2 import ReaderError as Ros2ReaderError
from rosbags.typesys import Stores, get_typestore

from silog.converters.rosbag.errors import BadMessageError, BagReadError, clock_text
from silog.converters.rosbag.mapping import BagMapping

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
def open_bag(paths: list[Path], label: str) -> Iterator[AnyReader]:
    try:
        reader = AnyReader(paths, default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except (FileNotFoundError, *_READ_ERRORS) as exc:
        raise BagReadError(f"{label}: cannot open the bag: {exc}") from exc
    try:
        yield reader
    finally:
        reader.close()


def read_messages(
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


class BagContext:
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
