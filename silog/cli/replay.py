"""`silog replay`, `silog record`, `silog echo`, `silog zenoh doctor`."""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from silog.cli.common import (
    EXIT_FAILURE,
    EXIT_USAGE,
    err,
    fail,
    main,
    out,
    progress_bar,
    stop_on_signals,
    zenoh_options,
    zenoh_session,
)
from silog.cli.logs import LogProblems, read_logs
from silog.replay.clock import MAX_RATE, MIN_RATE, UNPACED, parse_rate, rate_label
from silog.windows import Window, read_windows

if TYPE_CHECKING:
    from silog.replay.zenoh_config import ZenohSettings


def _rate(_ctx: Any, _param: Any, rate: str) -> float:
    try:
        return parse_rate(rate)
    except ValueError as exc:
        raise click.BadParameter(str(exc)) from None


def _finite(_ctx: Any, _param: Any, value: float | None) -> float | None:
    """click's FloatRange lets nan through, and nan or inf would break the schedule."""
    if value is not None and not math.isfinite(value):
        raise click.BadParameter(f"{value} is not a finite number")
    return value


def _windows_on(windows_file: Path, logs: tuple[Path, ...]) -> list[Window]:
    """The windows of ``windows_file`` that lie on ``logs`` (a query's windows file usually
    spans many more logs than one replay is given)."""
    windows = read_windows(windows_file)
    given = {log.resolve() for log in logs}
    kept = [w for w in windows if Path(w.log).resolve() in given]  # click checked the logs
    if not kept:
        named = ", ".join(sorted({Path(w.log).name for w in windows})[:5]) or "none"
        fail(
            f"{windows_file}: none of its {len(windows)} windows is on the given logs "
            f"(it names {named}{', ...' if len({w.log for w in windows}) > 5 else ''})",
            EXIT_USAGE,
        )
    if len(kept) < len(windows):
        err.print(f"playing the {len(kept)} of {len(windows)} windows that are on the given logs")
    return kept


@main.command()
@click.argument(
    "logs", nargs=-1, required=True, type=click.Path(exists=True, dir_okay=False, path_type=Path)
)
@click.option(
    "--rate",
    default="1",
    show_default=True,
    callback=_rate,
    help=f"Speed, {MIN_RATE:g} to {MAX_RATE:g} times real time, or max: as fast as the "
    "subscribers take it.",
)
@click.option("--loop", is_flag=True, help="Start over at the end.")
@click.option(
    "--start", "start_s", type=float, callback=_finite, help="Seconds after the first message."
)
@click.option(
    "--end", "end_s", type=float, callback=_finite, help="Seconds after the first message."
)
@click.option("--topics", help="Only topics matching this regex.")
@click.option("--exclude", help="Leave out topics matching this regex.")
@click.option(
    "--windows",
    "windows_file",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    help="Play only these clip windows (silog query --windows-out).",
)
@click.option("--paused", is_flag=True, help="Start paused (resume, step or seek to go on).")
@click.option(
    "--clock",
    "clock_hz",
    type=click.FloatRange(min=0.1, max=1000),
    callback=_finite,
    is_flag=False,
    flag_value=100.0,
    default=None,
    help="Publish /clock (rosgraph_msgs/Clock): log time at message times, at most HZ per "
    "second of log time (default 100).",
)
@click.option(
    "--publish",
    type=click.Choice(["none", "zenoh"]),
    default="none",
    show_default=True,
    help="Where messages go; none only schedules them.",
)
@click.option("--key-prefix", help="Zenoh key prefix (default silog/<first log's name>).")
@click.option(
    "--ros2",
    is_flag=True,
    help="Publish as a ROS 2 node on rmw_zenoh keys, with its attachment and liveliness "
    "tokens (implies --publish zenoh; see docs/ROS2.md).",
)
@click.option(
    "--domain",
    type=int,
    help="ROS 2 domain id for --ros2 (default $ROS_DOMAIN_ID, else 0).",
)
@click.option("--ros2-namespace", help="Namespace of the --ros2 node; topics go under it.")
@click.option("--ros2-node-name", help="Node name for --ros2 (default silog_replay).")
@click.option("--best-effort", is_flag=True, help="Drop instead of blocking when congested.")
@click.option(
    "--no-crc-check",
    is_flag=True,
    help="Skip the checksums (the summary's and data section's before the replay starts, a "
    "chunk's before its messages go out; skipping saves ~0.1 s per GB).",
)
@click.option(
    "--strict",
    is_flag=True,
    help="Stop at a damaged or cut-short log instead of skipping it or playing what it holds.",
)
@click.option(
    "--wait-subscribers",
    type=click.FloatRange(min=0),
    callback=_finite,
    default=0.0,
    help="Seconds to wait for a subscriber on every topic before playing.",
)
@click.option("--plan", is_flag=True, help="Run the planner live on every 2 Hz clip.")
@click.option(
    "--checkpoint",
    type=click.Path(exists=True, path_type=Path),
    help="Planner checkpoint for --plan.",
)
@click.option("--run", "run_name", default="live", show_default=True, help="Plan run name.")
@click.option("--distilled", is_flag=True, help="Plan with the distilled one-pass embedder.")
@click.option("--intent", "forced_intent", help="Force this intent for every clip.")
@click.option("--device", help="torch device for --plan (default: cuda when present).")
@zenoh_options
@click.option("--json", "as_json", is_flag=True, help="Print the timing report as JSON.")
def replay(
    logs: tuple[Path, ...],
    rate: float,
    loop: bool,
    start_s: float | None,
    end_s: float | None,
    topics: str | None,
    exclude: str | None,
    windows_file: Path | None,
    paused: bool,
    clock_hz: float | None,
    publish: str,
    key_prefix: str | None,
    ros2: bool,
    domain: int | None,
    ros2_namespace: str | None,
    ros2_node_name: str | None,
    best_effort: bool,
    no_crc_check: bool,
    strict: bool,
    wait_subscribers: float,
    zenoh_settings: ZenohSettings,
    plan: bool,
    checkpoint: Path | None,
    run_name: str,
    distilled: bool,
    forced_intent: str | None,
    device: str | None,
    as_json: bool,
) -> None:
    """Replay logs in log-time order on a monotonic schedule, optionally onto Zenoh, and
    report the timing fidelity. Control it live through <prefix>/@control."""
    from silog.log_reader import LogError
    from silog.replay.clock import ReplayClock
    from silog.replay.player import ReplayOptions, ReplayRangeError, plan_segments
    from silog.replay.player import replay as run_replay
    from silog.replay.source import TopicFilter, time_range
    from silog.windows import WindowFileError

    problems = LogProblems(strict=strict)
    summaries = read_logs(logs, problems, check_crc=not no_crc_check)
    logs = tuple(summaries)
    if all(summary.empty for summary in summaries.values()):
        # Valid logs with no message (only metadata or attachments): nothing to do, no failure.
        err.print(f"nothing to replay: {', '.join(map(str, logs))} holds no messages")
        if as_json:
            click.echo(json.dumps({"messages": 0, "empty": True, **problems.to_json()}))
        problems.exit()
        return
    try:
        topic_filter = TopicFilter(
            re.compile(topics) if topics else None, re.compile(exclude) if exclude else None
        )
        windows = _windows_on(windows_file, logs) if windows_file else None
        first_ns, last_ns = time_range(list(logs), check_crc=not no_crc_check)
    except re.error as exc:
        fail(f"bad topic regex: {exc}", EXIT_USAGE)
    except (WindowFileError, LogError) as exc:
        fail(str(exc))
    if plan != (checkpoint is not None):
        fail("--plan and --checkpoint go together", EXIT_USAGE)
    ros2_settings = _ros2_settings(ros2, domain, ros2_namespace, ros2_node_name, best_effort)
    if ros2_settings is not None:
        if key_prefix:
            fail("--key-prefix does not apply to --ros2: the keys are rmw_zenoh's", EXIT_USAGE)
        publish = "zenoh"
    clock = ReplayClock(rate, paused=paused)
    read_filter = _with_clip_topics(topic_filter) if plan else topic_filter
    options = ReplayOptions(
        rate=rate,
        loop=loop,
        start_s=start_s,
        end_s=end_s,
        topics=read_filter,
        windows=windows,
        check_crc=not no_crc_check,
    )
    try:  # a range that holds nothing, or a window on a log that is not there, fails up front
        segments = plan_segments(list(logs), options)
        channels = _channels(list(summaries.values()), topic_filter) if publish == "zenoh" else []
    except ReplayRangeError as exc:
        fail(str(exc), EXIT_USAGE)
    except LogError as exc:
        fail(str(exc))
    prefix = None
    if publish == "zenoh" and ros2_settings is None:
        prefix = _key_prefix(key_prefix, logs[0], [topic for topic, _, _ in channels])
    # Before the first wait: Ctrl-C ends a subscriber wait, a paused replay and a long gap.
    stop = stop_on_signals(clock.stop)
    clock_period_ns = round(1e9 / clock_hz) if clock_hz else None
    # Every way out closes the publishers and the session: an open session with callback
    # queryables would keep the process from exiting.
    with contextlib.ExitStack() as resources:
        sink: Any = _NullSink()
        if publish == "zenoh":
            session = zenoh_session(zenoh_settings)
            resources.callback(session.close)
            with _zenoh_errors("cannot publish on Zenoh"):
                if ros2_settings is not None:
                    from silog.replay.ros2_sink import Ros2Sink

                    sink = Ros2Sink(session, ros2_settings, clock_period_ns=clock_period_ns)
                else:
                    from silog.replay.zenoh_sink import ZenohSink

                    sink = ZenohSink(
                        session,
                        prefix,
                        clock,
                        best_effort=best_effort,
                        start_ns=first_ns,
                        clock_period_ns=clock_period_ns,
                    )
                resources.callback(_close_transport, sink)
                # Every channel up front, so subscribers (and ROS 2 nodes) see the whole graph
                # before the first message.
                for topic, schema, encoding in channels:
                    sink.declare(topic, schema, encoding)
            if ros2_settings is not None:
                reported = set(sink.skipped)
                _print_ros2_graph(sink, ros2_settings)
            else:
                err.print(f"publishing on {prefix}/** (control: {prefix}/@control)")
            waited = (
                sink.wait_for_subscribers(wait_subscribers, stop.is_set)
                if wait_subscribers
                else True
            )
            if not waited and not stop.is_set():
                err.print("[yellow]not every topic has a subscriber yet; playing anyway[/]")
        planning = None
        transport = sink
        if checkpoint is not None:
            planning = sink = _planning_sink(
                sink,
                checkpoint,
                run_name,
                distilled,
                forced_intent,
                device,
                list(logs),
                topic_filter,
            )
        total = max(last_ns - first_ns, 1)
        with progress_bar() as bar:
            task = bar.add_task("replay", total=round(total / 1e9, 1), rate="")

            last_update = [0.0]

            def on_progress(t: int, _start: int, _end: int, lag_ms: float) -> None:
                now = time.monotonic()
                if now - last_update[0] < 0.1:  # a bar update per message would cost ~10 %
                    return
                last_update[0] = now
                bar.update(
                    task,
                    completed=round((t - first_ns) / 1e9, 1),
                    rate=f"x{rate_label(clock.status().rate)} lag {lag_ms:5.1f} ms",
                )

            try:
                with _zenoh_errors("publishing failed"), _keyboard_controls(clock):
                    report = run_replay(
                        list(logs),
                        sink,
                        clock,
                        options,
                        on_progress=on_progress,
                        segments=segments,
                    )
            except (LogError, ValueError) as exc:
                fail(f"replay failed: {exc}")
    if ros2_settings is not None:
        for topic in set(transport.skipped) - reported:  # topics the planner added
            err.print(f"[yellow]not published {topic}: {transport.skipped[topic]}[/]")
        if transport.malformed:
            err.print(f"[yellow]left out {transport.malformed} messages without a CDR header[/]")
    if report.messages == 0 and not stop.is_set():
        err.print(
            "[yellow]warning:[/] no message played: nothing in these logs matches the "
            "--topics/--exclude, --start/--end or --windows given"
        )
    summary_json = report.to_json()
    if planning is not None:
        summary_json["plan"] = _plan_summary(planning, run_name)
    if as_json:
        click.echo(json.dumps(summary_json, indent=2))
    else:
        err.print(
            f"{summary_json['messages']} messages in {summary_json['wall_s']} s "
            f"({summary_json['msgs_per_s']} msg/s, {summary_json['mb_per_s']} MB/s); "
            f"lag p50 {summary_json['lag_p50_ms']} ms, p99 {summary_json['lag_p99_ms']} ms, "
            f"max {summary_json['lag_max_ms']} ms; drops {summary_json['drops']}, "
            f"blocked puts {summary_json['blocked_puts']}"
        )
        if planning is not None:
            plan_json = summary_json["plan"]
            err.print(
                f"planned {plan_json['clips']} clips as run {run_name!r}: CoT "
                f"{plan_json['cot_ms_mean']} ms, action head {plan_json['action_ms_mean']} ms "
                f"per clip; intent parse failures {plan_json['parse_failures']}"
            )
    problems.exit()


LINGER_S = 0.5


def _ros2_settings(
    ros2: bool,
    domain: int | None,
    namespace: str | None,
    node_name: str | None,
    best_effort: bool,
) -> Any:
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


def _channels(summaries: list[Any], topic_filter: Any) -> list[tuple[str, Any, str]]:
    """(topic, schema, message encoding) of every selected channel, a topic's first kept."""
    channels: dict[str, tuple[str, Any, str]] = {}
    for summary in summaries:
        for channel in summary.channels.values():
            if topic_filter(channel.topic) and channel.topic not in channels:
                schema = summary.schemas.get(channel.schema_id)
                channels[channel.topic] = (channel.topic, schema, channel.message_encoding)
    return list(channels.values())


def _key_prefix(key_prefix: str | None, log: Path, topics: list[str]) -> str:
    """The --key-prefix (default silog/<log name>), checked with every topic's key under it
    before a session opens: zenoh would refuse a bad one only at its first declaration."""
    from silog.replay.zenoh_sink import topic_key

    if key_prefix is not None:
        prefix = key_prefix.strip("/")
        _check_key(prefix, f"--key-prefix {key_prefix!r}")
    else:
        prefix = f"silog/{log.stem}"
        _check_key(prefix, f"the default key prefix {prefix!r} (from {log.name})", "--key-prefix")
    for topic in topics:
        _check_key(topic_key(prefix, topic), f"topic {topic!r}", "--exclude to leave it out")
    return prefix


def _check_key(key: str, what: str, remedy: str | None = None, *, wildcards: bool = False) -> None:
    """``key`` as a Zenoh key expression (with ``wildcards``) or a plain key; else a usage
    error naming ``what`` and the ``remedy``."""
    import zenoh

    from silog.replay.zenoh_config import describe_zenoh_error

    try:
        zenoh.KeyExpr(key)
        problem = None if wildcards or "*" not in key else "a key to publish on has no wildcards"
    except zenoh.ZError as exc:
        problem = re.sub(r"^Invalid Key Expr `.*?`: ", "", describe_zenoh_error(exc))
    if problem is not None:
        hint = f"; pass {remedy}" if remedy else ""
        fail(f"{what} is not a valid Zenoh key ({problem}){hint}", EXIT_USAGE)


def _receiver_prefix(key_expr: str, prefix: str | None) -> str | None:
    """Check KEY_EXPR and the replay's prefix of `silog record`/`silog echo` before a session
    opens; the prefix as given (None: the Receiver derives it)."""
    from silog.replay.record import prefix_of

    _check_key(key_expr, f"KEY_EXPR {key_expr!r}", wildcards=True)
    effective = (prefix or prefix_of(key_expr)).strip("/")
    if not effective:
        fail(f"cannot tell the replay's key prefix from {key_expr!r}: pass --prefix", EXIT_USAGE)
    _check_key(effective, f"the key prefix {effective!r}", "--prefix")
    return prefix


@contextlib.contextmanager
def _zenoh_errors(what: str) -> Iterator[None]:
    """zenoh.ZError (a declaration or query zenoh refuses) as a one-line error."""
    import zenoh

    from silog.replay.zenoh_config import describe_zenoh_error

    try:
        yield
    except zenoh.ZError as exc:
        fail(f"{what}: {describe_zenoh_error(exc)}")


def _close_transport(transport: Any) -> None:
    time.sleep(LINGER_S)  # zenoh drops what is still queued when a session closes
    transport.close()


def _print_ros2_graph(sink: Any, settings: Any) -> None:
    """What a --ros2 replay publishes, and the channels that cannot be ROS 2 topics."""
    for topic, reason in sink.skipped.items():
        err.print(f"[yellow]not publishing {topic}: {reason}[/]")
    node = settings.namespace.rstrip("/") + "/" + settings.node_name
    err.print(
        f"publishing {len(sink.topics)} topics as ROS 2 node {node} on domain {settings.domain} "
        f"(rmw_zenoh keys {settings.domain}/<topic>/<type>/<hash>)"
    )


def _with_clip_topics(topic_filter: Any) -> Any:
    """The read filter of a planning replay: the user's topics plus what a clip is made of."""
    from dataclasses import replace

    from silog.planner.dataset import CLIP_TOPICS

    return replace(topic_filter, always=frozenset(CLIP_TOPICS))


def _planning_sink(
    sink: Any,
    checkpoint: Path,
    run_name: str,
    distilled: bool,
    forced_intent: str | None,
    device: str | None,
    logs: list[Path],
    topic_filter: Any,
) -> Any:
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


def _plan_summary(planning: Any, run_name: str) -> dict[str, Any]:
    plans = planning.plans
    count = max(len(plans), 1)
    return {
        "run": run_name,
        "clips": len(plans),
        "parse_failures": sum(not p.parse_ok for p in plans),
        "cot_ms_mean": round(sum(p.cot_latency_ms for p in plans) / count, 2),
        "action_ms_mean": round(sum(p.action_latency_ms for p in plans) / count, 2),
    }


class _NullSink:
    drops_known = True

    def sender(self, item: Any) -> Callable[[Any], bool]:
        from silog.replay.player import send_nothing

        return send_nothing


def _next_rate(rate: float, faster: bool) -> float:
    """Up doubles the rate and down halves it, within [0.01, MAX_RATE]; down from max goes to
    MAX_RATE."""
    if rate == UNPACED:
        return UNPACED if faster else MAX_RATE
    return min(max(rate * (2.0 if faster else 0.5), 0.01), MAX_RATE)


def _keyboard_controls(clock: Any) -> Any:
    """Space pauses/resumes, right arrow steps, up/down double/halve the rate (on a tty)."""
    import threading

    if not sys.stdin.isatty():
        return contextlib.nullcontext()

    @contextlib.contextmanager
    def controls() -> Any:
        import select
        import termios
        import tty

        fd = sys.stdin.fileno()
        saved = termios.tcgetattr(fd)
        done = threading.Event()

        def read_keys() -> None:
            buffer = ""
            while not done.is_set():
                if not select.select([fd], [], [], 0.1)[0]:
                    continue
                buffer += os.read(fd, 8).decode(errors="ignore")
                while buffer:
                    if buffer.startswith(" "):
                        clock.toggle()
                        buffer = buffer[1:]
                    elif buffer.startswith("\x1b[C"):
                        clock.step()
                        buffer = buffer[3:]
                    elif buffer.startswith(("\x1b[A", "\x1b[B")):
                        faster = buffer.startswith("\x1b[A")
                        clock.set_rate(_next_rate(clock.status().rate, faster))
                        buffer = buffer[3:]
                    elif buffer.startswith("\x1b") and len(buffer) < 3:
                        break
                    else:
                        buffer = buffer[1:]

        tty.setcbreak(fd)
        thread = threading.Thread(target=read_keys, daemon=True)
        thread.start()
        try:
            yield
        finally:
            done.set()
            thread.join()
            termios.tcsetattr(fd, termios.TCSADRAIN, saved)

    return controls()


@main.command()
@click.argument("key_expr")
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), required=True)
@click.option(
    "--idle",
    "idle_s",
    type=click.FloatRange(min=0),
    help="Stop after this many seconds without a message (once the first has arrived).",
)
@click.option("--count", "max_messages", type=click.IntRange(min=1), help="Stop after N.")
@click.option("--prefix", help="The replay's key prefix (default: the first two chunks).")
@zenoh_options
def record(
    key_expr: str,
    out: Path,
    idle_s: float | None,
    max_messages: int | None,
    prefix: str | None,
    zenoh_settings: ZenohSettings,
) -> None:
    """Record a live stream (e.g. 'silog/demo/**') into an MCAP file with the sender's schemas;
    Ctrl-C finishes the file."""
    from silog.replay.record import record as run_record

    prefix = _receiver_prefix(key_expr, prefix)
    if not out.parent.is_dir():
        fail(f"--out {out}: there is no folder {out.parent}", EXIT_USAGE)
    stop = stop_on_signals()
    with contextlib.ExitStack() as resources, _zenoh_errors(f"cannot record {key_expr}"):
        session = zenoh_session(zenoh_settings)
        resources.callback(session.close)
        try:
            count, missing = run_record(
                session,
                key_expr,
                out,
                idle_s=idle_s,
                max_messages=max_messages,
                stop=stop.is_set,
                prefix=prefix,
            )
        except OSError as exc:
            fail(f"cannot write {out}: {exc}")
    gaps = f"; {missing} missing (gaps in sequence numbers)" if missing else ""
    err.print(f"{count} messages recorded into {out}{gaps}")


@main.command()
@click.argument("key_expr")
@click.option("--decode", is_flag=True, help="Decode with the schemas the replay serves.")
@click.option("--json", "as_json", is_flag=True, help="One JSON object per message.")
@click.option("--count", "max_messages", type=click.IntRange(min=1), help="Stop after N.")
@click.option("--prefix", help="The replay's key prefix (default: the first two chunks).")
@zenoh_options
def echo(
    key_expr: str,
    decode: bool,
    as_json: bool,
    max_messages: int | None,
    prefix: str | None,
    zenoh_settings: ZenohSettings,
) -> None:
    """Print live messages of a replay (e.g. 'silog/demo/ego/state')."""
    from silog.replay.record import Receiver, describe, fetch_schemas
    from silog.schema_decoder import SchemaDecoder

    prefix = _receiver_prefix(key_expr, prefix)
    stop = stop_on_signals()
    with contextlib.ExitStack() as resources, _zenoh_errors(f"cannot echo {key_expr}"):
        session = zenoh_session(zenoh_settings)
        resources.callback(session.close)
        receiver = Receiver(session, key_expr, prefix=prefix)
        resources.callback(receiver.close)
        schemas = dict(receiver.schemas)
        decoder = SchemaDecoder()
        messages = receiver.messages(idle_s=None, stop=stop.is_set)
        for shown, item in enumerate(messages, start=1):
            decoded = None
            if decode:
                if item.topic not in schemas:  # a topic that appeared after we started
                    schemas[item.topic] = fetch_schemas(session, receiver.prefix).get(item.topic)
                schema = schemas[item.topic]
                # Only ros2msg text decodes here; other encodings are shown as sizes.
                if schema and schema.get("encoding") == "ros2msg" and "text" in schema:
                    decoded = decoder.decode(schema["schema"], schema["text"], item.data)
            view = describe(item, decoded)
            if as_json:
                click.echo(json.dumps(view, default=str))
            else:
                out.print(
                    f"{view['topic']}  t={view['t']:.3f}  seq={view['seq']}  "
                    f"{view['schema']}  {view['bytes']} B",
                    highlight=False,
                )
                if decoded is not None:
                    out.print(view["message"], highlight=False)
            if max_messages is not None and shown >= max_messages:
                break


@main.group()
def zenoh() -> None:
    """Zenoh helpers."""


@zenoh.command("doctor")
@zenoh_options
@click.option("--json", "as_json", is_flag=True)
def zenoh_doctor(
    zenoh_settings: ZenohSettings,
    as_json: bool,
) -> None:
    """Print the session settings replay, record and echo would use (read back from the
    config they would open), and run a pub/sub self-check on loopback."""
    import threading

    from silog.replay.zenoh_config import (
        ZenohConfigError,
        ZenohSettings,
        build_config,
        free_loopback_port,
        read_back,
    )

    try:
        config = build_config(zenoh_settings)  # refused as replay would refuse it, nothing opened
    except ZenohConfigError as exc:
        fail(str(exc), EXIT_USAGE)
    config_file = zenoh_settings.config_file
    effective = {
        **read_back(config),
        "config_file": str(config_file) if config_file else None,
        "allow_network": zenoh_settings.allow_network,
    }
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    got = threading.Event()
    key = "silog/doctor/self-check"
    with contextlib.ExitStack() as resources, _zenoh_errors("self-check"):
        shared_memory = zenoh_settings.shared_memory
        publisher_session = zenoh_session(
            ZenohSettings(listen=[endpoint], shared_memory=shared_memory)
        )
        resources.callback(publisher_session.close)
        subscriber_session = zenoh_session(
            ZenohSettings(connect=[endpoint], shared_memory=shared_memory)
        )
        resources.callback(subscriber_session.close)
        subscriber = subscriber_session.declare_subscriber(key, lambda _sample: got.set())
        resources.callback(subscriber.undeclare)
        started = time.monotonic()
        while not got.is_set() and time.monotonic() - started < 5.0:
            publisher_session.put(key, b"ping")
            got.wait(0.05)
        latency = time.monotonic() - started
    result = {
        "effective": effective,
        "self_check": {"endpoint": endpoint, "ok": got.is_set(), "seconds": round(latency, 3)},
    }
    if as_json:
        click.echo(json.dumps(result, indent=2))
    else:
        for name, value in result["effective"].items():
            out.print(f"{name}: {value}", highlight=False)
        state = "ok" if got.is_set() else "FAILED"
        out.print(f"self-check on {endpoint}: {state} ({latency:.3f} s)", highlight=False)
    if not got.is_set():
        sys.exit(EXIT_FAILURE)
