"""Where `silog replay` sends its messages: nowhere (only scheduled), a Zenoh publisher per
topic, a ROS 2 node on rmw_zenoh keys, a Foxglove WebSocket server, and the live planner in
front of any of them."""

from __future__ import annotations

import contextlib
import os
import threading
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from silog.cli.common import EXIT_USAGE, err, fail, zenoh_session
from silog.cli.zenoh_keys import zenoh_errors

if TYPE_CHECKING:
    from silog.replay.clock import ReplayClock
    from silog.replay.ros2_sink import Ros2Settings
    from silog.replay.source import TopicFilter
    from silog.replay.zenoh_config import ZenohSettings

# (topic, schema, message encoding) of a channel to publish.
Channel = tuple[str, Any, str]


class NullSink:
    """Sends nothing: the replay only keeps its schedule."""

    drops_known = True

    def sender(self, item: Any) -> Callable[[Any], bool]:
        from silog.replay.player import send_nothing

        return send_nothing


def ros2_settings(
    ros2: bool,
    domain: int | None,
    namespace: str | None,
    node_name: str | None,
    best_effort: bool,
) -> Ros2Settings | None:
    """The --ros2 node's settings (None without --ros2); the domain falls back on
    $ROS_DOMAIN_ID as in ROS 2."""
    if not ros2:
        if domain is not None or namespace is not None or node_name is not None:
            fail("--domain, --ros2-namespace and --ros2-node-name need --ros2", EXIT_USAGE)
        return None
    from silog.replay.ros2_keys import Ros2NameError
    from silog.replay.ros2_sink import DEFAULT_NODE_NAME, Ros2Settings

    if domain is None:
        text = os.environ.get("ROS_DOMAIN_ID", "").strip()
        if text and not text.isdigit():
            fail(f"ROS_DOMAIN_ID={text!r} is not a domain id", EXIT_USAGE)
        domain = int(text) if text else 0
    try:
        return Ros2Settings(
            domain=domain,
            namespace=namespace or "/",
            node_name=node_name or DEFAULT_NODE_NAME,
            best_effort=best_effort,
        )
    except Ros2NameError as exc:
        fail(str(exc), EXIT_USAGE)


def channels(summaries: list[Any], topic_filter: TopicFilter) -> list[Channel]:
    """(topic, schema, message encoding) of every selected channel, a topic's first kept."""
    found: dict[str, Channel] = {}
    for summary in summaries:
        for channel in summary.channels.values():
            if topic_filter(channel.topic) and channel.topic not in found:
                schema = summary.schemas.get(channel.schema_id)
                found[channel.topic] = (channel.topic, schema, channel.message_encoding)
    return list(found.values())


def zenoh_transport(
    resources: contextlib.ExitStack,
    zenoh_settings: ZenohSettings,
    ros2: Ros2Settings | None,
    prefix: str | None,
    clock: ReplayClock,
    declared: list[Channel],
    *,
    best_effort: bool,
    start_ns: int,
    clock_period_ns: int | None,
    wait_subscribers: float,
    stop: threading.Event,
    sources: list[tuple[str, dict[str, dict[str, str]]]],
) -> tuple[Any, set[str]]:
    """The Zenoh sink (a ROS 2 node with ``ros2``, else publishers under ``prefix``) with every
    channel declared up front, once the subscribers are there or ``wait_subscribers`` is over;
    it and its session close with ``resources``. Also the topics it already said it leaves
    out. ``sources``: each log's file name and metadata records, served to recorders."""
    session = zenoh_session(zenoh_settings)
    resources.callback(session.close)
    sink: Any
    with zenoh_errors("cannot publish on Zenoh"):
        if ros2 is not None:
            from silog.replay.ros2_sink import Ros2Sink

            sink = Ros2Sink(session, ros2, clock_period_ns=clock_period_ns)
        else:
            from silog.replay.zenoh_sink import ZenohSink

            sink = ZenohSink(
                session,
                prefix,
                clock,
                best_effort=best_effort,
                start_ns=start_ns,
                clock_period_ns=clock_period_ns,
                sources=sources,
            )
        resources.callback(close_transport, sink, session)
        # Every channel up front, so subscribers (and ROS 2 nodes) see the whole graph before
        # the first message.
        for topic, schema, encoding in declared:
            sink.declare(topic, schema, encoding)
    reported: set[str] = set()
    if ros2 is not None:
        reported = set(sink.skipped)
        print_ros2_graph(sink, ros2, zenoh_settings)
        watch_reach(resources, session, zenoh_settings)
    else:
        err.print(f"publishing on {prefix}/** (control: {prefix}/@control)")
    waited = sink.wait_for_subscribers(wait_subscribers, stop.is_set) if wait_subscribers else True
    if not waited and not stop.is_set():
        err.print("[yellow]not every topic has a subscriber yet; playing anyway[/]")
    return sink, reported


def foxglove_transport(
    resources: contextlib.ExitStack,
    declared: list[Channel],
    *,
    port: int | None,
    clock_period_ns: int | None,
    wait_subscribers: float,
    stop: threading.Event,
) -> Any:
    """The Foxglove WebSocket server with every channel advertised up front, once a client
    subscribes to each or ``wait_subscribers`` is over; it stops with ``resources``."""
    from silog.replay.foxglove_sink import DEFAULT_PORT, HOST, FoxgloveSink

    port = DEFAULT_PORT if port is None else port
    try:
        sink = FoxgloveSink(declared, port, clock_period_ns=clock_period_ns)
    except RuntimeError as exc:  # the SDK's error for a port in use
        fail(f"cannot start the Foxglove server on {HOST}:{port}: {exc}")
    resources.callback(sink.close)
    err.print(
        f"serving {len(declared)} topics to Foxglove on ws://{HOST}:{sink.port}",
        highlight=False,
    )
    waited = sink.wait_for_subscribers(wait_subscribers, stop.is_set) if wait_subscribers else True
    if not waited and not stop.is_set():
        err.print("[yellow]not every topic has a subscriber yet; playing anyway[/]")
    return sink


def close_transport(transport: Any, session: Any) -> None:
    """Undeclare the sink once no recorder is still joining (asking the queryables it is
    about to undeclare). The puts need no wait: closing a Zenoh 1.x session, next, drains its
    transmission queues (each link's TX task writes every queued batch before the link
    closes), so it returns when the last puts are on the wire."""
    from silog.replay.joining import wait_joiners

    if not wait_joiners(session):
        err.print("[yellow]a recorder was still joining when the replay ended[/]")
    transport.close()


def print_ros2_graph(sink: Any, settings: Ros2Settings, zenoh_settings: ZenohSettings) -> None:
    """What a --ros2 replay publishes, and the channels that cannot be ROS 2 topics."""
    from rich.markup import escape  # here: `silog echo --help` must not import rich

    for topic, reason in sink.skipped.items():
        err.print(f"[yellow]not publishing {topic}: {reason}[/]")
    node = settings.namespace.rstrip("/") + "/" + settings.node_name
    err.print(
        f"publishing {len(sink.topics)} topics as ROS 2 node {node} on domain {settings.domain} "
        f"(rmw_zenoh keys {settings.domain}/<topic>/<type>/<hash>), "
        f"{escape(_endpoints(zenoh_settings))}",
        highlight=False,
        soft_wrap=True,  # one line, however long, for whoever reads the log
    )


def watch_reach(
    resources: contextlib.ExitStack, session: Any, zenoh_settings: ZenohSettings
) -> None:
    """A warning, a few seconds in, when the session has reached no router and no peer; the
    watch ends before the session closes."""
    from rich.markup import escape

    from silog.replay.reach import REACH_TIMEOUT_S, ReachWatch, reaches_anyone

    def warn() -> None:
        err.print(
            f"[yellow]warning:[/] no Zenoh router or ROS 2 node reached in {REACH_TIMEOUT_S:g} s "
            f"({escape(_endpoints(zenoh_settings))}): start the router (ros2 run rmw_zenoh_cpp "
            "rmw_zenohd) or pass --connect; playing anyway",
            highlight=False,
            soft_wrap=True,
        )

    watch = ReachWatch(lambda: reaches_anyone(session), warn)
    resources.callback(watch.close)


def _endpoints(settings: ZenohSettings) -> str:
    if settings.config_file is not None and not (settings.connect or settings.listen):
        return f"endpoints from {settings.config_file}"
    parts = [f"connecting to {', '.join(settings.connect)}"] if settings.connect else []
    parts += [f"listening on {', '.join(settings.listen)}"] if settings.listen else []
    return "; ".join(parts) or "no endpoint"


def print_ros2_leftovers(transport: Any, reported: set[str]) -> None:
    """After a --ros2 replay: the topics the planner added that could not be published, and the
    messages left out for want of a CDR header."""
    for topic in set(transport.skipped) - reported:
        err.print(f"[yellow]not published {topic}: {transport.skipped[topic]}[/]")
    if transport.malformed:
        err.print(f"[yellow]left out {transport.malformed} messages without a CDR header[/]")


def with_clip_topics(topic_filter: TopicFilter) -> TopicFilter:
    """The read filter of a planning replay: the user's topics plus what a clip is made of."""
    from dataclasses import replace

    from silog.planner.dataset import CLIP_TOPICS

    return replace(topic_filter, always=frozenset(CLIP_TOPICS))


def plan_channels(run_name: str) -> list[Channel]:
    """The live plan run's channels, declared with the log's before the replay starts."""
    from silog.logformat.topics import InvalidRunName
    from silog.planner.live import plan_channels

    try:
        return plan_channels(run_name)
    except InvalidRunName as exc:
        fail(str(exc), EXIT_USAGE)


def planning_sink(
    sink: Any,
    checkpoint: Path,
    run_name: str,
    distilled: bool,
    forced_intent: str | None,
    device: str | None,
    logs: list[Path],
    topic_filter: TopicFilter,
) -> Any:
    """The live planner in front of ``sink``: it plans every 2 Hz clip as run ``run_name`` and
    passes the messages of ``topic_filter``'s topics on to ``sink``."""
    from silog.cli.planner import open_plan_run
    from silog.planner.inference import StreamingPlanner
    from silog.planner.live import PlanningSink

    loaded, settings, info, device = open_plan_run(
        checkpoint,
        run_name,
        device,
        {"live": True},
        distilled=distilled,
        forced_intent=forced_intent,
    )
    err.print(f"planning live as run {run_name!r} with {loaded.path} ({loaded.sha256[:12]})")
    return PlanningSink(
        sink, lambda: StreamingPlanner(loaded, settings, device), info, logs, topic_filter
    )


def plan_summary(planning: Any, run_name: str) -> dict[str, Any]:
    plans = planning.plans
    count = max(len(plans), 1)
    return {
        "run": run_name,
        "clips": len(plans),
        "parse_failures": sum(not p.parse_ok for p in plans),
        "cot_ms_mean": round(sum(p.cot_latency_ms for p in plans) / count, 2),
        "action_ms_mean": round(sum(p.action_latency_ms for p in plans) / count, 2),
    }
