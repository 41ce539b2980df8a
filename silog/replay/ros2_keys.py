"""The names rmw_zenoh puts on the wire: data keys, liveliness tokens, QoS strings, attachments.

Everything here follows rmw_zenoh_cpp 0.2.4+ (Jazzy) / 0.6.0+ (Kilted, Rolling); docs/ROS2.md has
the exact layout and the upstream files and commits it was read from. Plain functions of strings
and numbers, so the format can be tested without a network.
"""

from __future__ import annotations

import re
import struct
from dataclasses import dataclass
from functools import cache

from rosbags.typesys import Stores, TypesysError, get_typestore

from silog.schema_decoder import types_from_schema_text

ADMIN_SPACE = "@ros2_lv"
NODE = "NN"
PUBLISHER = "MP"
GID_SIZE = 16  # RMW_GID_STORAGE_SIZE

# rmw/types.h enum values, as rmw_zenoh writes them into the QoS string.
RELIABLE, BEST_EFFORT = 1, 2
TRANSIENT_LOCAL, VOLATILE = 1, 2
KEEP_LAST = 1
# rmw_zenoh's defaults (qos.cpp): a QoS field equal to its default is left empty in the token.
DEFAULT_RELIABILITY = RELIABLE
DEFAULT_DURABILITY = VOLATILE
DEFAULT_HISTORY = KEEP_LAST
DEFAULT_DEPTH = 42

_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_TYPE = re.compile(r"(?P<pkg>[A-Za-z][A-Za-z0-9_]*)/(?:msg/)?(?P<name>[A-Za-z][A-Za-z0-9_]*)")
# Sequence (varint 16) then the 16 bytes: how zenoh-ext serializes std::array<uint8_t, 16>.
_ATTACHMENT = struct.Struct(f"<qqB{GID_SIZE}s")


class Ros2NameError(ValueError):
    """A topic, namespace, node or type name that ROS 2 (and so rmw_zenoh) would not accept."""


class Ros2SchemaError(ValueError):
    """A schema text rosbags cannot turn into a type (so there is no type hash for it)."""


@dataclass(frozen=True)
class Qos:
    """The QoS a publisher advertises; only what a replay can honour."""

    reliable: bool = True
    transient_local: bool = False
    depth: int = 10

    def keyexpr(self) -> str:
        """rmw_zenoh's compact QoS string (liveliness_utils.cpp ``qos_to_keyexpr``):
        ``<reliability>:<durability>:<history>,<depth>:<deadline s>,<ns>:<lifespan s>,<ns>:
        <liveliness>,<lease s>,<ns>``, each field empty when it equals rmw_zenoh's default. A
        replay never sets deadline, lifespan or liveliness, so those stay empty."""
        reliability = RELIABLE if self.reliable else BEST_EFFORT
        durability = TRANSIENT_LOCAL if self.transient_local else VOLATILE
        history = _unless_default(KEEP_LAST, DEFAULT_HISTORY)
        depth = _unless_default(self.depth, DEFAULT_DEPTH)
        return (
            f"{_unless_default(reliability, DEFAULT_RELIABILITY)}"
            f":{_unless_default(durability, DEFAULT_DURABILITY)}"
            f":{history},{depth}"
            ":,:,:,,"
        )


def _unless_default(value: int, default: int) -> str:
    return "" if value == default else str(value)


def mangle(name: str) -> str:
    """A ROS name as one key chunk: every ``/`` becomes ``%``; the empty name is ``%`` too, as
    rmw_zenoh never sends an empty chunk."""
    return name.replace("/", "%") or "%"


def check_node_name(name: str) -> str:
    if _NAME.fullmatch(name) is None:
        raise Ros2NameError(f"node name {name!r}: use letters, digits and '_', not a digit first")
    return name


def normalize_namespace(namespace: str) -> str:
    """``robot1``, ``/robot1/`` -> ``/robot1``; the empty namespace is ``/``."""
    parts = namespace.strip("/").split("/") if namespace.strip("/") else []
    for part in parts:
        if _NAME.fullmatch(part) is None:
            raise Ros2NameError(
                f"namespace {namespace!r}: segment {part!r} is not a ROS name "
                "(letters, digits and '_', not a digit first)"
            )
    return "/" + "/".join(parts)


def qualified_topic(namespace: str, topic: str) -> str:
    """The topic a log channel gets under the node's namespace (``/`` leaves it as it is)."""
    parts = topic.strip("/").split("/") if topic.strip("/") else []
    if not parts or any(_NAME.fullmatch(part) is None for part in parts):
        raise Ros2NameError(
            f"topic {topic!r} is not a ROS 2 topic name "
            "(segments of letters, digits and '_', not a digit first)"
        )
    prefix = "" if namespace == "/" else namespace
    return f"{prefix}/{'/'.join(parts)}"


def dds_type_name(ros_type: str) -> str:
    """``std_msgs/msg/String`` -> ``std_msgs::msg::dds_::String_`` (the name rmw_zenoh gets from
    the fastrtps type support, used in keys and tokens)."""
    match = _TYPE.fullmatch(ros_type)
    if match is None:
        raise Ros2NameError(f"type {ros_type!r} is not like pkg/msg/Type")
    return f"{match['pkg']}::msg::dds_::{match['name']}_"


def ros_type_name(ros_type: str) -> str:
    """``pkg/Type`` or ``pkg/msg/Type`` -> ``pkg/msg/Type``."""
    match = _TYPE.fullmatch(ros_type)
    if match is None:
        raise Ros2NameError(f"type {ros_type!r} is not like pkg/msg/Type")
    return f"{match['pkg']}/msg/{match['name']}"


@cache
def type_hash(ros_type: str, schema_text: str) -> str:
    """``RIHS01_<sha256 hex>`` (REP 2016) of the type as the log defines it.

    The log's own definition, not an installed one: the hash must describe the bytes being sent,
    and a ROS 2 node only matches the key when its definition is the same.
    """
    store = get_typestore(Stores.EMPTY)
    try:
        store.register(types_from_schema_text(ros_type, schema_text))
        return store.hash_rihs01(ros_type_name(ros_type))
    except (TypesysError, KeyError, ValueError) as exc:  # a bad or incomplete definition
        raise Ros2SchemaError(f"schema {ros_type}: {exc}") from None


def data_key(domain: int, topic: str, dds_type: str, hash_: str) -> str:
    """``<domain>/<topic without leading or trailing slash>/<dds type>/<type hash>``."""
    return f"{domain}/{topic.strip('/')}/{dds_type}/{hash_}"


@dataclass(frozen=True)
class NodeIdentity:
    """What every token of one node starts with."""

    domain: int
    zid: str  # the Zenoh session id as Zenoh prints it (lowercase hex)
    node_id: int
    namespace: str = "/"
    name: str = "silog_replay"
    enclave: str = "/"

    def _prefix(self, entity_id: int, kind: str) -> str:
        return (
            f"{ADMIN_SPACE}/{self.domain}/{self.zid}/{self.node_id}/{entity_id}/{kind}"
            f"/{mangle(self.enclave)}/{mangle(self.namespace)}/{mangle(self.name)}"
        )

    def node_token(self) -> str:
        """``@ros2_lv/<domain>/<zid>/<node id>/<node id>/NN/<enclave>/<namespace>/<node>``."""
        return self._prefix(self.node_id, NODE)

    def publisher_token(
        self, entity_id: int, topic: str, dds_type: str, hash_: str, qos: Qos
    ) -> str:
        """The node's prefix with ``<entity id>/MP`` then ``/<topic>/<type>/<hash>/<qos>``."""
        return (
            f"{self._prefix(entity_id, PUBLISHER)}"
            f"/{mangle(topic)}/{mangle(dds_type)}/{mangle(hash_)}/{qos.keyexpr()}"
        )


def attachment(sequence: int, source_timestamp_ns: int, gid: bytes) -> bytes:
    """33 bytes: int64 LE sequence number, int64 LE source timestamp (ns since the epoch), then
    the GID as zenoh-ext serializes a 16-byte array: its length as a varint (one byte, 16)
    followed by the bytes. Equal to ``zenoh.ext.z_serialize((Int64(seq), Int64(ts), gid))``,
    packed directly: it costs about an eighth of a z_serialize call per message."""
    if len(gid) != GID_SIZE:
        raise ValueError(f"a GID is {GID_SIZE} bytes, not {len(gid)}")
    return _ATTACHMENT.pack(sequence, source_timestamp_ns, GID_SIZE, gid)
