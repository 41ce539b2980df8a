"""The planner inside a replay: ``silog replay --plan``.

A sink that forwards every message to the real sink and, whenever one timestamp's messages
form a clip (its /label/clip, the three front images and the odom pose), plans it on the spot
and publishes the plan channels right after, stamped with the clip's log time. Each log keeps
its own streaming memory; a seek or a loop back in time starts that memory afresh.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from mcap.records import Channel, Message, Schema

from silog.logformat.messages import schema_text, serialize
from silog.planner.dataset import CLIP_TOPICS, clip_from_messages
from silog.planner.inference import StreamingPlanner
from silog.planner.plan_log import PlanRunInfo, plan_messages, plan_topics
from silog.planner.results import ClipPlan
from silog.replay.player import Send, Sink, send_nothing
from silog.replay.source import LogMessage
from silog.schema_decoder import SchemaDecoder

# Channel ids of the plan topics, far from any a log's own writer hands out.
_FIRST_PLAN_CHANNEL = 1 << 15


def plan_schema(typename: str, number: int = 0) -> Schema:
    return Schema(id=number, data=schema_text(typename).encode(), encoding="ros2msg", name=typename)


def plan_channels(run: str) -> list[tuple[str, Schema, str]]:
    """(topic, schema, message encoding) of the channels a live plan run sends on (a replay
    plans without the intent sweep), for a sink to declare before the first clip: a Foxglove
    client subscribes to a channel only once it is advertised, and would miss its first
    message otherwise."""
    return [(topic, plan_schema(typename), "cdr") for topic, typename in plan_topics(run)]


@dataclass
class _Pending:
    log_time: int = -1
    messages: list[tuple[Schema | None, Channel, Message]] = field(default_factory=list)


class PlanningSink:
    def __init__(
        self,
        inner: Sink,
        make_planner: Callable[[], StreamingPlanner],
        info: PlanRunInfo,
        log_paths: list[Path],
        forward: Callable[[str], bool] = lambda _topic: True,
    ) -> None:
        """``forward`` says which log topics go on to ``inner``; the planner sees the clip
        topics whether or not they are forwarded."""
        self.inner = inner
        self._forward = forward
        self.drops_known = inner.drops_known
        self._make_planner = make_planner
        self._planners: dict[int, StreamingPlanner] = {}
        self._info = info
        self._paths = log_paths
        self._decoder = SchemaDecoder()
        self._pending: dict[int, _Pending] = {}
        self._last_time: dict[int, int] = {}
        self._channels: dict[str, tuple[Schema, Channel]] = {}
        self._plan_senders: dict[str, Send] = {}
        # Per plan topic, from 0 as a log's writer numbers a channel: a receiver counts the
        # gaps in a topic's sequence numbers as messages lost.
        self._sequences: dict[str, int] = {}
        self.plans: list[ClipPlan] = []

    def sender(self, item: LogMessage) -> Send:
        forward = self.inner.sender(item) if self._forward(item.channel.topic) else send_nothing

        def send(item: LogMessage) -> bool:
            delivered = forward(item)
            self._observe(item)
            return delivered

        return send

    def _observe(self, item: LogMessage) -> None:
        log = item.log_index
        if item.log_time < self._last_time.get(log, -1):
            self._planner(log).reset()  # seek or loop: history no longer precedes this clip
            self._pending.pop(log, None)
        self._last_time[log] = item.log_time
        if item.channel.topic not in CLIP_TOPICS:
            return
        pending = self._pending.setdefault(log, _Pending())
        if pending.log_time != item.log_time:
            pending.log_time, pending.messages = item.log_time, []
        pending.messages.append((item.schema, item.channel, item.message))
        topics_seen = {channel.topic for _, channel, _ in pending.messages}
        if topics_seen == set(CLIP_TOPICS):
            self._plan(log, pending.messages)
            pending.messages = []

    def _planner(self, log: int) -> StreamingPlanner:
        planner = self._planners.get(log)
        if planner is None:
            planner = self._planners[log] = self._make_planner()
        return planner

    def _plan(self, log: int, group: list[tuple[Schema | None, Channel, Message]]) -> None:
        clips = clip_from_messages(
            self._paths[log], group, self._planner(log).model.config.image_size, self._decoder
        )
        if clips is None:
            return
        plan = self._planner(log).plan_clip(clips, 0)
        self.plans.append(plan)
        for topic, typename, message in plan_messages(plan, self._info):
            schema, channel = self._channel(topic, typename)
            sequence = self._sequences[topic] = self._sequences.get(topic, -1) + 1
            item = LogMessage(
                log_time=plan.log_time_ns,
                log_index=log,
                position=0,
                schema=schema,
                channel=channel,
                data=serialize(message, typename),
                publish_time=plan.log_time_ns,
                sequence=sequence,
            )
            send = self._plan_senders.get(topic)
            if send is None:
                send = self._plan_senders[topic] = self.inner.sender(item)
            send(item)

    def _channel(self, topic: str, typename: str) -> tuple[Schema, Channel]:
        found = self._channels.get(topic)
        if found is None:
            number = _FIRST_PLAN_CHANNEL + len(self._channels)
            schema = plan_schema(typename, number)
            channel = Channel(
                id=number, topic=topic, message_encoding="cdr", metadata={}, schema_id=number
            )
            found = self._channels[topic] = (schema, channel)
        return found
