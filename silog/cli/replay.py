"""`silog replay`, `silog record`, `silog echo`, `silog zenoh doctor`."""

from __future__ import annotations

import contextlib
import json
import math
import re
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from silog.cli import replay_sinks as sinks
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
from silog.cli.zenoh_keys import checked_key_prefix, receiver_prefix, zenoh_errors
from silog.replay.clock import MAX_RATE, MIN_RATE, parse_rate, rate_label
from silog.replay.keyboard import keyboard_controls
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
    type=click.Choice(["none", "zenoh", "foxglove"]),
    default="none",
    show_default=True,
    help="Where messages go: Zenoh, a Foxglove WebSocket server on 127.0.0.1 (open "
    "ws://127.0.0.1:PORT in Foxglove or Lichtblick), or none: only scheduled.",
)
@click.option(
    "--foxglove-port",
    type=click.IntRange(min=0, max=65535),
    help="Port of the --publish foxglove server (default 8765; 0: any free one).",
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
    foxglove_port: int | None,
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
    """Replay logs in log-time order on a monotonic schedule, optionally onto Zenoh or to
    Foxglove, and report the timing fidelity. Control it live through <prefix>/@control (Zenoh)
    or the keys on a terminal."""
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
    if foxglove_port is not None and publish != "foxglove":
        fail("--foxglove-port needs --publish foxglove", EXIT_USAGE)
    if publish == "foxglove" and (ros2 or key_prefix):
        fail("--ros2 and --key-prefix are Zenoh's: not with --publish foxglove", EXIT_USAGE)
    ros2_settings = sinks.ros2_settings(ros2, domain, ros2_namespace, ros2_node_name, best_effort)
    if ros2_settings is not None:
        if key_prefix:
            fail("--key-prefix does not apply to --ros2: the keys are rmw_zenoh's", EXIT_USAGE)
        from silog.replay.zenoh_config import through_router

        publish = "zenoh"
        zenoh_settings = through_router(zenoh_settings)
    clock = ReplayClock(rate, paused=paused)
    read_filter = sinks.with_clip_topics(topic_filter) if plan else topic_filter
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
        channels = (
            sinks.channels(list(summaries.values()), topic_filter) if publish != "none" else []
        )
    except ReplayRangeError as exc:
        fail(str(exc), EXIT_USAGE)
    except LogError as exc:
        fail(str(exc))
    if plan and publish != "none":  # before the first clip, so that no subscriber misses it
        channels += sinks.plan_channels(run_name)
    prefix = None
    if publish == "zenoh" and ros2_settings is None:
        prefix = checked_key_prefix(key_prefix, logs[0], [topic for topic, _, _ in channels])
    # Before the first wait: Ctrl-C ends a subscriber wait, a paused replay and a long gap.
    stop = stop_on_signals(clock.stop)
    clock_period_ns = round(1e9 / clock_hz) if clock_hz else None
    # Every way out closes the publishers and the session: an open session with callback
    # queryables would keep the process from exiting.
    with contextlib.ExitStack() as resources:
        sink: Any = sinks.NullSink()
        reported: set[str] = set()
        if publish == "zenoh":
            sink, reported = sinks.zenoh_transport(
                resources,
                zenoh_settings,
                ros2_settings,
                prefix,
                clock,
                channels,
                best_effort=best_effort,
                start_ns=first_ns,
                clock_period_ns=clock_period_ns,
                wait_subscribers=wait_subscribers,
                stop=stop,
                sources=[(path.name, summary.metadata) for path, summary in summaries.items()],
            )
        elif publish == "foxglove":
            sink = sinks.foxglove_transport(
                resources,
                channels,
                port=foxglove_port,
                clock_period_ns=clock_period_ns,
                wait_subscribers=wait_subscribers,
                stop=stop,
            )
        planning = None
        transport = sink
        if checkpoint is not None:
            planning = sink = sinks.planning_sink(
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
                with zenoh_errors("publishing failed"), keyboard_controls(clock):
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
        sinks.print_ros2_leftovers(transport, reported)
    if report.messages == 0 and not stop.is_set():
        err.print(
            "[yellow]warning:[/] no message played: nothing in these logs matches the "
            "--topics/--exclude, --start/--end or --windows given"
        )
    summary_json = report.to_json()
    if planning is not None:
        summary_json["plan"] = sinks.plan_summary(planning, run_name)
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

    prefix = receiver_prefix(key_expr, prefix)
    if not out.parent.is_dir():
        fail(f"--out {out}: there is no folder {out.parent}", EXIT_USAGE)
    stop = stop_on_signals()
    with contextlib.ExitStack() as resources, zenoh_errors(f"cannot record {key_expr}"):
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
    from silog.replay.record import Receiver, describe
    from silog.schema_decoder import SchemaDecoder

    prefix = receiver_prefix(key_expr, prefix)
    stop = stop_on_signals()
    with contextlib.ExitStack() as resources, zenoh_errors(f"cannot echo {key_expr}"):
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
                    schemas[item.topic] = receiver.refresh_schemas().get(item.topic)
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
    from silog.replay.zenoh_config import ZenohConfigError, build_config, read_back
    from silog.replay.zenoh_self_check import self_check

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
    with zenoh_errors("self-check"):
        check = self_check(zenoh_session, shared_memory=zenoh_settings.shared_memory)
    result = {"effective": effective, "self_check": check.to_json()}
    if as_json:
        click.echo(json.dumps(result, indent=2))
    else:
        for name, value in result["effective"].items():
            out.print(f"{name}: {value}", highlight=False)
        state = "ok" if check.ok else "FAILED"
        out.print(
            f"self-check on {check.endpoint}: {state} ({check.seconds:.3f} s)", highlight=False
        )
    if not check.ok:
        sys.exit(EXIT_FAILURE)
