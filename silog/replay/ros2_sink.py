"""Publishing a replay the way an rmw_zenoh_cpp node does, so ROS 2 nodes see the log's topics.

One node (a liveliness token ``NN``), one Zenoh publisher and one ``MP`` token per topic, on the
keys and with the attachment of ``ros2_keys``. The payload is the stored CDR bytes unchanged:
ROS 2 logs store exactly what rmw serializes, encapsulation header included. Static topics
(``/tf_static``, camera infos) are TRANSIENT_LOCAL: an advanced publisher with a cache, as
rmw_zenoh declares them, so a node that starts late still gets them. docs/ROS2.md has the format.
"""

from __future__ import annotations

import secrets
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import zenoh
import zenoh.ext
from mcap.records import Schema

from silog.replay.player import Send, send_nothing
from silog.replay.ros2_keys import (
    NodeIdentity,
    Qos,
    Ros2NameError,
    Ros2SchemaError,
    attachment,
    check_node_name,
    data_key,
    dds_type_name,
    normalize_namespace,
    qualified_topic,
    type_hash,
)
from silog.replay.source import LogMessage
from silog.replay.zenoh_sink import (
    CLOCK_TOPIC,
    LATCHED_SUFFIXES,
    clock_cdr,
    clock_due,
    clock_schema,
    wait_matching,
    with_clock,
)

DEFAULT_NODE_NAME = "silog_replay"
# rclcpp's default publisher QoS, and tf2_ros' static broadcaster QoS for the latched topics.
STREAM_QOS = Qos(depth=10)
LATCHED_QOS = Qos(transient_local=True, depth=1)
# rmw_zenoh's sporadic heartbeat for RELIABLE + TRANSIENT_LOCAL publishers (500 ms).
HEARTBEAT_S = 0.5
_CDR_HEADERS = (b"\x00\x00", b"\x00\x01")  # CDR big / little endian, as ROS 2 serializes


@dataclass(frozen=True)
class Ros2Settings:
    domain: int = 0
    namespace: str = "/"  # topics are published under it
    node_name: str = DEFAULT_NODE_NAME
    best_effort: bool = False

    def __post_init__(self) -> None:
        if not 0 <= self.domain <= 232:  # the ROS 2 domain id range (REP 2000's DDS limit)
            raise Ros2NameError(f"domain {self.domain} is not between 0 and 232")
        check_node_name(self.node_name)
        object.__setattr__(self, "namespace", normalize_namespace(self.namespace))


@dataclass
class Ros2Topic:
    log_topic: str
    name: str  # the ROS 2 topic: the log's, under the namespace
    ros_type: str
    dds_type: str
    type_hash: str
    key: str
    token_key: str
    qos: Qos
    gid: bytes
    publisher: Any  # zenoh.Publisher, or zenoh.ext.AdvancedPublisher when TRANSIENT_LOCAL
    token: zenoh.LivelinessToken
    sequence: int = 0  # of the last message sent; rmw_zenoh's first is 1


class Ros2Sink:
    def __init__(
        self,
        session: zenoh.Session,
        settings: Ros2Settings,
        *,
        clock_period_ns: int | None = None,
    ) -> None:
        self.session = session
        self.settings = settings
        self.drops_known = not settings.best_effort
        # The context's first entity is the node (id 0); publishers count on from 1.
        self.identity = NodeIdentity(
            domain=settings.domain,
            zid=str(session.zid()),
            node_id=0,
            namespace=settings.namespace,
            name=settings.node_name,
        )
        self._next_entity_id = 1
        self.topics: dict[str, Ros2Topic] = {}
        self.skipped: dict[str, str] = {}  # log topic -> why it is not published
        self.malformed = 0  # messages left out because they are not CDR
        self.clock_period_ns = clock_period_ns
        self._last_clock: int | None = None
        self._node_token = session.liveliness().declare_token(self.identity.node_token())

    def sender(self, item: LogMessage) -> Send:
        """The function that publishes messages of ``item``'s topic (the topic's first schema
        decides its ROS 2 type)."""
        topic = item.channel.topic
        entry = self.topics.get(topic)
        if entry is None:
            entry = self.declare(topic, item.schema, item.channel.message_encoding)

        def send(item: LogMessage) -> bool:
            data = item.data
            if len(data) < 4 or data[:2] not in _CDR_HEADERS:
                self.malformed += 1
                return True
            self._put(entry, data)
            return True  # with BLOCK nothing is lost; best-effort drops are counted by receivers

        chosen = send if entry is not None else send_nothing  # not a ROS 2 topic
        return with_clock(chosen, self.clock_period_ns, self._publish_clock)

    def _put(self, entry: Ros2Topic, data: bytes) -> None:
        entry.sequence += 1
        # The source timestamp is when it is sent, as rmw_zenoh stamps it; log time is in the
        # messages' headers (and on /clock with --clock).
        meta = attachment(entry.sequence, time.time_ns(), entry.gid)
        entry.publisher.put(data, attachment=meta)

    def _publish_clock(self, log_time: int) -> None:
        if not clock_due(self._last_clock, log_time, self.clock_period_ns):
            return
        self._last_clock = log_time
        entry = self.topics.get(CLOCK_TOPIC)
        if entry is None:
            entry = self.declare(CLOCK_TOPIC, clock_schema(), "cdr")
        if entry is not None:
            self._put(entry, clock_cdr(log_time))

    def declare(self, topic: str, schema: Schema | None, message_encoding: str) -> Ros2Topic | None:
        """The topic's publisher and token; None (and a reason in ``skipped``) when the topic
        cannot be a ROS 2 topic."""
        existing = self.topics.get(topic)
        if existing is not None or topic in self.skipped:
            return existing
        if schema is None or schema.encoding != "ros2msg" or message_encoding != "cdr":
            found = f"{schema.encoding if schema else 'no schema'}/{message_encoding}"
            self.skipped[topic] = f"not a ros2msg/cdr channel ({found})"
            return None
        try:
            # /clock stays global: nodes with use_sim_time subscribe to /clock whatever their
            # namespace.
            namespace = "/" if topic == CLOCK_TOPIC else self.settings.namespace
            name = qualified_topic(namespace, topic)
            dds_type = dds_type_name(schema.name)
            hash_ = type_hash(schema.name, schema.data.decode())
        except (Ros2NameError, Ros2SchemaError) as exc:
            self.skipped[topic] = str(exc)
            return None
        except UnicodeDecodeError:
            self.skipped[topic] = "its ros2msg schema is not UTF-8 text"
            return None
        latched = topic.endswith(LATCHED_SUFFIXES)
        qos = LATCHED_QOS if latched else STREAM_QOS
        if self.settings.best_effort:
            qos = Qos(reliable=False, transient_local=qos.transient_local, depth=qos.depth)
        key = data_key(self.settings.domain, name, dds_type, hash_)
        entity_id = self._next_entity_id
        self._next_entity_id += 1
        token_key = self.identity.publisher_token(entity_id, name, dds_type, hash_, qos)
        entry = Ros2Topic(
            log_topic=topic,
            name=name,
            ros_type=schema.name,
            dds_type=dds_type,
            type_hash=hash_,
            key=key,
            token_key=token_key,
            qos=qos,
            # A random GID per publisher, fixed for its life: receivers tell publishers apart by
            # it (rmw_zenoh counts lost messages per GID).
            gid=secrets.token_bytes(16),
            publisher=self._declare_publisher(key, qos),
            token=self.session.liveliness().declare_token(token_key),
        )
        self.topics[topic] = entry
        return entry

    def _declare_publisher(self, key: str, qos: Qos) -> Any:
        control = zenoh.CongestionControl.BLOCK if qos.reliable else zenoh.CongestionControl.DROP
        reliability = zenoh.Reliability.RELIABLE if qos.reliable else zenoh.Reliability.BEST_EFFORT
        if not qos.transient_local:
            return self.session.declare_publisher(
                key, congestion_control=control, reliability=reliability
            )
        # What rmw_zenoh declares for TRANSIENT_LOCAL: a cache of `depth` samples that late
        # subscribers query, publisher detection so they know to, and miss detection when
        # reliable so they can recover a lost last sample.
        return zenoh.ext.declare_advanced_publisher(
            self.session,
            key,
            congestion_control=control,
            reliability=reliability,
            cache=zenoh.ext.CacheConfig(max_samples=qos.depth),
            publisher_detection=True,
            sample_miss_detection=zenoh.ext.MissDetectionConfig(
                heartbeat=None, sporadic_heartbeat=HEARTBEAT_S
            )
            if qos.reliable
            else None,
        )

    def wait_for_subscribers(
        self, timeout_s: float, stop: Callable[[], bool] = lambda: False
    ) -> bool:
        """Block until every volatile topic has a matching subscriber (or the timeout). Latched
        topics are not waited for: their cache serves whoever subscribes later."""
        plain = [t.publisher for t in self.topics.values() if not t.qos.transient_local]
        return wait_matching(plain, timeout_s, stop)

    def close(self) -> None:
        # Tokens first: the ROS graph should never list a publisher whose key is already gone.
        for entry in self.topics.values():
            entry.token.undeclare()
        for entry in self.topics.values():
            entry.publisher.undeclare()
        self._node_token.undeclare()
