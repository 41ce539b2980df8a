"""`silog replay --ros2`: rmw_zenoh's wire format, checked by a subscriber in another process.

The subscriber (``python -m tests.test_ros2_zenoh``) is written from docs/ROS2.md alone, not
from silog's encoder: it parses keys, attachments and liveliness tokens itself and decodes the
CDR payloads with rosbags from the log's schema text. It takes the replay directly (a peer
connected to it) or, as in rmw_zenoh's standard deployment, through a router (tests.rmw_zenoh:
both configured as rmw_zenoh's default files). Everything stays on loopback, multicast off.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import struct
import subprocess
import sys
import threading
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import pytest
import zenoh
import zenoh.ext
from mcap.reader import make_reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from silog.replay.zenoh_config import (
    ZenohConfigError,
    ZenohSettings,
    build_config,
    free_loopback_port,
    open_session,
    read_back,
    through_router,
)
from tests.rmw_zenoh import TRAP_ID, open_config, session_config

SILOG = [sys.executable, "-m", "silog"]
SUBSCRIBER = [sys.executable, "-m", "tests.test_ros2_zenoh"]
RMW_ZENOH = [sys.executable, "-m", "tests.rmw_zenoh"]
ROOT = Path(__file__).resolve().parent.parent

KEY = re.compile(
    r"^(?P<domain>\d+)/(?P<topic>.+)/(?P<pkg>\w+)::msg::dds_::(?P<type>\w+)_"
    r"/(?P<hash>RIHS01_[0-9a-f]{64})$"
)
_TOKEN_HEAD = r"^@ros2_lv/(?P<domain>\d+)/(?P<zid>[0-9a-f]+)/(?P<nid>\d+)/(?P<id>\d+)"
_TOKEN_NODE = r"/(?P<enclave>[^/]+)/(?P<ns>[^/]+)/(?P<node>[^/]+)"
NODE_TOKEN = re.compile(_TOKEN_HEAD + "/NN" + _TOKEN_NODE + "$")
PUB_TOKEN = re.compile(
    _TOKEN_HEAD
    + "/MP"
    + _TOKEN_NODE
    + r"/(?P<topic>[^/]+)/(?P<type>[^/]+)/(?P<hash>[^/]+)/(?P<qos>[^/]+)$"
)
VOLATILE_QOS = "::,10:,:,:,,"  # reliable, volatile, keep last 10: only the depth differs from 42
LATCHED_QOS = ":1:,1:,:,:,,"  # transient local (1), keep last 1


# ----------------------------------------------------------------------------- the subscriber


def _varint(data: bytes, offset: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        byte = data[offset]
        offset += 1
        value |= (byte & 0x7F) << shift
        if byte < 0x80:
            return value, offset
        shift += 7


def parse_attachment(data: bytes) -> tuple[int, int, bytes]:
    """int64 LE sequence number, int64 LE source timestamp, varint length + GID bytes."""
    sequence, timestamp = struct.unpack_from("<qq", data)
    length, offset = _varint(data, 16)
    gid = data[offset : offset + length]
    assert offset + length == len(data), "trailing bytes after the GID"
    return sequence, timestamp, gid


def schema_types(name: str, text: str) -> dict[str, Any]:
    """rosbags type definitions from MCAP ros2msg text (main type, then MSG: sections)."""
    types: dict[str, Any] = {}
    for number, section in enumerate(text.split("=" * 80)):
        lines = section.strip("\n").splitlines()
        if number:
            name = lines[0].removeprefix("MSG:").strip()
            lines = lines[1:]
        if name.count("/") == 1:
            package, short = name.split("/")
            name = f"{package}/msg/{short}"
        types.update(get_types_from_msg("\n".join(lines), name))
    return types


def log_schemas(log: Path) -> dict[str, str]:
    with open(log, "rb") as stream:
        summary = make_reader(stream).get_summary()
    return {s.name: s.data.decode() for s in summary.schemas.values()}


def play_ros2(log: Path, endpoint: str) -> subprocess.CompletedProcess[str]:
    """``silog replay LOG --ros2`` connected to ``endpoint``, once its subscribers are there."""
    command = [*SILOG, "replay", str(log), "--ros2", "--connect", endpoint, "--json"]
    return subprocess.run(
        [*command, "--wait-subscribers", "10", "--rate", "5"],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
        env={k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"},  # so domain 0
    )


def subscribe(args: argparse.Namespace) -> dict[str, Any]:
    if args.router:  # a node's default rmw_zenoh session behind the router
        session = open_config(session_config(args.router))
    elif args.listen:
        session = open_session(ZenohSettings(listen=[args.listen]))
    else:
        session = open_session(ZenohSettings(connect=[args.connect]))
    zid = str(session.zid())
    lock = threading.Lock()
    samples: list[tuple[str, str, bytes, bytes | None]] = []
    tokens: list[tuple[str, str]] = []
    first = threading.Event()

    def on_sample(origin: str) -> Any:
        def callback(sample: zenoh.Sample) -> None:
            attachment = sample.attachment.to_bytes() if sample.attachment is not None else None
            with lock:
                samples.append(
                    (origin, str(sample.key_expr), sample.payload.to_bytes(), attachment)
                )
            first.set()

        return callback

    def on_token(sample: zenoh.Sample) -> None:
        with lock:
            kind = "PUT" if sample.kind == zenoh.SampleKind.PUT else "DELETE"
            tokens.append((kind, str(sample.key_expr)))

    lv_key = f"@ros2_lv/{args.domain}/**"
    keep = [
        session.liveliness().declare_subscriber(lv_key, on_token, history=True),
        session.declare_subscriber(args.key, on_sample("live")),
    ]
    if args.history_key:  # what rmw_zenoh declares for a TRANSIENT_LOCAL subscription
        keep.append(
            zenoh.ext.declare_advanced_subscriber(
                session,
                args.history_key,
                on_sample("history"),
                history=zenoh.ext.HistoryConfig(detect_late_publishers=True, max_samples=1),
            )
        )
    print("ready", flush=True)
    deadline = time.monotonic() + args.timeout
    queried: list[str] = []
    last_count, last_change = 0, time.monotonic()
    while time.monotonic() < deadline:
        with lock:
            count = sum(origin == "live" for origin, *_ in samples)
            live_tokens = {key for kind, key in tokens if kind == "PUT"}
        # Asked again until the answer holds every token seen live: through a router a token's
        # declaration can reach the subscriber before the router answers queries with it.
        if first.is_set() and not live_tokens <= set(queried):
            queried = [
                str(r.ok.key_expr) for r in session.liveliness().get(lv_key, timeout=2) if r.ok
            ]
        if count != last_count:
            last_count, last_change = count, time.monotonic()
        if args.expect and count >= args.expect and queried:
            break
        if count and time.monotonic() - last_change > args.idle and queried:
            break
        time.sleep(0.02)
    for entity in keep:
        entity.undeclare()
    session.close()
    return {"zid": zid, **decode(samples, tokens, queried, log_schemas(Path(args.log)))}


def decode(
    samples: list[tuple[str, str, bytes, bytes | None]],
    tokens: list[tuple[str, str]],
    queried: list[str],
    schemas: dict[str, str],
) -> dict[str, Any]:
    stores: dict[str, Any] = {}
    messages = []
    for origin, key, payload, attachment in samples:
        match = KEY.match(key)
        assert match is not None, f"not an rmw_zenoh data key: {key}"
        ros_type = f"{match['pkg']}/msg/{match['type']}"
        if ros_type not in stores and ros_type in schemas:
            store = stores[ros_type] = get_typestore(Stores.EMPTY)
            store.register(schema_types(ros_type, schemas[ros_type]))
        elif ros_type not in stores:  # not in the log (/clock): as installed on a ROS 2 machine
            stores[ros_type] = get_typestore(Stores.ROS2_JAZZY)
        store = stores[ros_type]
        store.deserialize_cdr(payload, ros_type)  # raises when the bytes are wrong
        assert attachment is not None, f"{key}: no attachment (rmw_zenoh drops such samples)"
        sequence, timestamp, gid = parse_attachment(attachment)
        messages.append(
            {
                "origin": origin,
                "key": key,
                "domain": int(match["domain"]),
                "topic": "/" + match["topic"],
                "type": ros_type,
                "hash": match["hash"],
                "hash_of_schema": store.hash_rihs01(ros_type),
                "seq": sequence,
                "ts": timestamp,
                "gid": gid.hex(),
                "sha256": hashlib.sha256(payload).hexdigest(),
                "header": payload[:4].hex(),
            }
        )
    return {"messages": messages, "tokens": tokens, "queried": queried}


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--listen")
    parser.add_argument("--connect")
    parser.add_argument("--router", help="connect to this router as rmw_zenoh's nodes do")
    parser.add_argument("--domain", type=int, default=0)
    parser.add_argument("--key", required=True)
    parser.add_argument("--history-key")
    parser.add_argument("--log", required=True)
    parser.add_argument("--expect", type=int, default=0)
    parser.add_argument("--idle", type=float, default=1.5)
    parser.add_argument("--timeout", type=float, default=20.0)
    print(json.dumps(subscribe(parser.parse_args(argv))), flush=True)
    return 0


# ----------------------------------------------------------------------------- the tests


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("ros2")
    shards, logs = tmp / "shards", tmp / "logs"
    synth = ["wod", "--out", str(shards), "--split", "val", "--sequences", "1"]
    synth += ["--frames", "20", "--image-size", "160x120"]
    subprocess.run([*SILOG, "synth", *synth], check=True, capture_output=True, cwd=ROOT)
    convert = [*SILOG, "convert", "wod", str(shards), "--out", str(logs)]
    subprocess.run(convert, check=True, capture_output=True, cwd=ROOT)
    (path,) = logs.rglob("*.mcap")
    return path


def log_messages(path: Path) -> dict[str, list[tuple[str, str]]]:
    """Per topic, (schema name, sha256 of the data) in log-time order."""
    by_topic: dict[str, list[tuple[str, str]]] = defaultdict(list)
    with open(path, "rb") as stream:
        for schema, channel, message in make_reader(stream).iter_messages(log_time_order=True):
            by_topic[channel.topic].append((schema.name, hashlib.sha256(message.data).hexdigest()))
    return dict(by_topic)


def start_subscriber(*args: str) -> subprocess.Popen:
    process = subprocess.Popen(
        [*SUBSCRIBER, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT
    )
    assert process.stdout is not None
    line = process.stdout.readline()
    assert line.strip() == "ready", process.stderr.read() if process.stderr else line
    return process


def finish(process: subprocess.Popen) -> dict[str, Any]:
    out, err = process.communicate(timeout=30)
    assert process.returncode == 0, err
    return json.loads(out.strip().splitlines()[-1])


def test_a_ros2_subscriber_gets_every_message_with_rmw_zenoh_keys_and_attachments(
    log: Path,
) -> None:
    port = free_loopback_port()
    expected = log_messages(log)
    total = sum(len(rows) for rows in expected.values())
    listen = f"tcp/127.0.0.1:{port}"
    subscriber = start_subscriber(
        *f"--listen {listen} --key 0/** --log {log} --expect {total}".split()
    )
    started = time.time_ns()
    played = play_ros2(log, listen)
    ended = time.time_ns()
    assert played.returncode == 0, played.stderr
    assert json.loads(played.stdout)["messages"] == total
    result = finish(subscriber)
    messages = result["messages"]

    # Every message, bytes unchanged, in order per topic, on a key named after its topic.
    got: dict[str, list[tuple[str, str]]] = defaultdict(list)
    for m in messages:
        got[m["topic"]].append((m["type"], m["sha256"]))
    assert dict(got) == expected
    assert {m["header"] for m in messages} == {"00010000"}  # CDR little endian, as stored
    assert {m["domain"] for m in messages} == {0}
    jazzy = get_typestore(Stores.ROS2_JAZZY)
    for m in messages:
        assert m["hash"] == m["hash_of_schema"]  # the log's own definition
        if m["type"] in jazzy.fielddefs:  # a standard type: the Jazzy hash a ROS node has
            assert m["hash"] == jazzy.hash_rihs01(m["type"])
    assert any(m["type"] == "sensor_msgs/msg/CompressedImage" for m in messages)

    # Attachments: per publisher 1, 2, 3, ..., send times, one 16-byte GID each.
    by_key: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for m in messages:
        by_key[m["key"]].append(m)
    gids = set()
    for rows in by_key.values():
        assert [r["seq"] for r in rows] == list(range(1, len(rows) + 1))
        stamps = [r["ts"] for r in rows]
        assert stamps == sorted(stamps) and started <= stamps[0] and stamps[-1] <= ended
        assert len({r["gid"] for r in rows}) == 1 and len(bytes.fromhex(rows[0]["gid"])) == 16
        gids.add(rows[0]["gid"])
    assert len(gids) == len(by_key) == len(expected)

    # Liveliness: the node and one publisher per topic, from history and from a get.
    puts = {key for kind, key in result["tokens"] if kind == "PUT"}
    assert set(result["queried"]) == puts
    nodes = [NODE_TOKEN.match(k) for k in puts if "/NN/" in k]
    assert len(nodes) == 1 and nodes[0] is not None
    node = nodes[0]
    assert (node["domain"], node["nid"], node["id"]) == ("0", "0", "0")
    assert (node["enclave"], node["ns"], node["node"]) == ("%", "%", "silog_replay")
    publishers = [PUB_TOKEN.match(k) for k in puts if "/MP/" in k]
    assert len(publishers) == len(puts) - 1 == len(expected)
    by_topic = {}
    for token in publishers:
        assert token is not None
        assert token["zid"] == node["zid"] and token["nid"] == "0" and token["ns"] == "%"
        by_topic[token["topic"].replace("%", "/")] = token
    assert set(by_topic) == set(expected)
    assert len({t["id"] for t in publishers}) == len(publishers)  # entity ids are unique
    image = by_topic["/camera/front/image"]
    assert image["topic"] == "%camera%front%image"
    assert image["type"] == "sensor_msgs::msg::dds_::CompressedImage_"
    assert image["qos"] == VOLATILE_QOS
    assert by_topic["/tf_static"]["qos"] == by_topic["/camera/rear/camera_info"]["qos"]
    assert by_topic["/tf_static"]["qos"] == LATCHED_QOS
    for topic, token in by_topic.items():  # the token names the data key's type and hash
        key = next(m for m in messages if m["topic"] == topic)
        assert key["key"].endswith(f"/{token['type']}/{token['hash']}")


def start_rmw_zenoh(role: str, endpoint: str) -> subprocess.Popen:
    """The router, or the trap peer, of tests.rmw_zenoh; stdin closed ends it."""
    process = subprocess.Popen(
        [*RMW_ZENOH, role, endpoint],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    assert process.stdout is not None
    line = process.stdout.readline()
    assert line.strip() == "ready", process.stderr.read() if process.stderr else line
    return process


def stop_rmw_zenoh(process: subprocess.Popen) -> str:
    out, err = process.communicate(timeout=20)  # closes stdin
    assert process.returncode == 0, err
    return out


def test_a_node_behind_an_rmw_zenoh_router_gets_every_message_and_token(log: Path) -> None:
    router = f"tcp/127.0.0.1:{free_loopback_port()}"
    expected = log_messages(log)
    total = sum(len(rows) for rows in expected.values())
    processes = [start_rmw_zenoh("router", router)]
    try:
        # A peer every autoconnecting peer dials once gossip names it: the replay must not.
        processes.append(start_rmw_zenoh("trap", router))
        subscriber = start_subscriber(
            *f"--router {router} --key 0/** --log {log} --expect {total}".split()
        )
        played = play_ros2(log, router)
        assert played.returncode == 0, played.stderr
        result = finish(subscriber)
        dialled_trap = json.loads(stop_rmw_zenoh(processes.pop()))
    finally:
        for process in processes:
            stop_rmw_zenoh(process)
    sent = json.loads(played.stdout)["messages"]
    messages = result["messages"]
    puts = {key for kind, key in result["tokens"] if kind == "PUT"}
    print(f"router: {len(messages)} of {sent} messages received, {len(puts)} tokens seen")
    assert sent == total and len(messages) == total
    got: dict[str, list[tuple[str, str]]] = defaultdict(list)
    for m in messages:
        got[m["topic"]].append((m["type"], m["sha256"]))
    assert dict(got) == expected  # every message, bytes unchanged, in order per topic
    by_key: dict[str, list[int]] = defaultdict(list)
    for m in messages:
        by_key[m["key"]].append(m["seq"])
    assert all(seqs == list(range(1, len(seqs) + 1)) for seqs in by_key.values())
    # The node and one publisher per topic, live and from a get.
    assert set(result["queried"]) == puts and len(puts) == len(expected) + 1
    node = next(match for k in puts if (match := NODE_TOKEN.match(k)))
    publishers = {m["topic"].replace("%", "/") for k in puts if (m := PUB_TOKEN.match(k))}
    assert publishers == set(expected)
    assert "no Zenoh router" not in played.stderr
    # Gossip named the trap to both; the node dialled it, the replay (loopback only) did not.
    assert result["zid"] in dialled_trap and node["zid"] not in dialled_trap
    assert int(node["zid"], 16) % 2**64 == 0  # zenoh orders it below any random id
    assert TRAP_ID not in (node["zid"], result["zid"])


def test_ros2_sessions_default_to_the_router_on_loopback(log: Path) -> None:
    effective = read_back(build_config(through_router(ZenohSettings())))
    assert effective["connect/endpoints"] == ["tcp/127.0.0.1:7447"]
    assert effective["listen/endpoints"] == ["tcp/127.0.0.1:0"]
    assert effective["scouting/multicast/enabled"] is False
    assert effective["scouting/gossip/enabled"] is True
    assert effective["scouting/gossip/autoconnect"] == {"peer": []}  # dials nothing gossip names
    allowed = read_back(build_config(through_router(ZenohSettings(allow_network=True))))
    assert allowed["scouting/gossip/autoconnect"] == {"peer": ["router", "peer"]}
    told = through_router(ZenohSettings(connect=["tcp/127.0.0.1:7500"]))
    assert told.connect == ["tcp/127.0.0.1:7500"] and told.listen == ["tcp/127.0.0.1:0"]
    # Nobody on the endpoint: one line says so a few seconds in, and the replay goes on.
    nobody = f"tcp/127.0.0.1:{free_loopback_port()}"
    played = subprocess.run(
        [*SILOG, "replay", str(log), "--ros2", "--connect", nobody, "--rate", "0.5"],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
    )
    assert played.returncode == 0, played.stderr
    warnings = [line for line in played.stderr.splitlines() if "no Zenoh router" in line]
    assert len(warnings) == 1 and nobody in warnings[0], played.stderr


def test_domain_namespace_node_name_and_a_late_transient_local_subscriber(log: Path) -> None:
    port = free_loopback_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    options = "--domain 7 --ros2-namespace robot1 --ros2-node-name replayer --rate 0.5 --clock 2"
    replay = [*SILOG, "replay", str(log), "--ros2", "--listen", endpoint, *options.split()]
    player = subprocess.Popen(
        [*replay, "--topics", "^/(tf_static|ego/state)$"],
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    try:
        assert player.stderr is not None
        line = player.stderr.readline()  # declared: /tf_static (t = 0) is sent right after
        assert "ROS 2 node /robot1/replayer on domain 7" in line, line
        time.sleep(0.5)
        subscriber = start_subscriber(
            *f"--connect {endpoint} --domain 7 --key ** --log {log} --idle 0.6".split(),
            *["--history-key", "7/robot1/tf_static/**"],
        )
        result = finish(subscriber)
    finally:
        player.terminate()
        player.wait(timeout=20)
    messages = result["messages"]
    assert messages and all(m["key"].startswith("7/") for m in messages)
    # The log's topics under the namespace; /clock stays global for use_sim_time nodes.
    assert {m["topic"] for m in messages} == {"/robot1/tf_static", "/robot1/ego/state", "/clock"}
    clock = [m for m in messages if m["topic"] == "/clock"]
    assert (
        clock[0]["type"] == "rosgraph_msgs/msg/Clock"
        and clock[0]["hash"] == clock[0]["hash_of_schema"]
    )
    static = [m for m in messages if m["topic"] == "/robot1/tf_static"]
    assert [m["origin"] for m in static] == ["history"]  # joined late: from the publisher's cache
    assert static[0]["seq"] == 1
    puts = {key for kind, key in result["tokens"] if kind == "PUT"}
    assert all(k.startswith("@ros2_lv/7/") for k in puts)
    node = next(NODE_TOKEN.match(k) for k in puts if "/NN/" in k)
    assert node is not None and (node["ns"], node["node"]) == ("%robot1", "replayer")
    topics = {m["topic"] for k in puts if (m := PUB_TOKEN.match(k))}
    assert topics == {"%robot1%tf_static", "%robot1%ego%state", "%clock"}


def test_format_helpers_against_zenoh_and_rosbags() -> None:
    from silog.replay import ros2_keys

    gid = bytes(range(16))
    serialized = zenoh.ext.z_serialize((zenoh.ext.Int64(7), zenoh.ext.Int64(-3), gid))
    assert ros2_keys.attachment(7, -3, gid) == serialized.to_bytes()
    assert len(serialized.to_bytes()) == 33 and serialized.to_bytes()[16] == 16
    assert parse_attachment(ros2_keys.attachment(7, -3, gid)) == (7, -3, gid)
    # std_msgs/msg/String as the log would store it: the hash every distribution has
    # (docs/design.md's example key ends in this hash).
    string_hash = ros2_keys.type_hash("std_msgs/msg/String", "string data\n")
    assert string_hash == get_typestore(Stores.ROS2_JAZZY).hash_rihs01("std_msgs/msg/String")
    assert string_hash == get_typestore(Stores.ROS2_HUMBLE).hash_rihs01("std_msgs/msg/String")
    assert string_hash.startswith("RIHS01_df668c") and string_hash.endswith("1a18")
    assert ros2_keys.dds_type_name("std_msgs/msg/String") == "std_msgs::msg::dds_::String_"
    assert ros2_keys.data_key(0, "/chatter", "std_msgs::msg::dds_::String_", string_hash) == (
        f"0/chatter/std_msgs::msg::dds_::String_/{string_hash}"
    )
    assert ros2_keys.qualified_topic("/robot1", "/chatter") == "/robot1/chatter"
    assert ros2_keys.mangle("/robot1/chatter") == "%robot1%chatter" and ros2_keys.mangle("") == "%"
    assert ros2_keys.Qos(depth=7).keyexpr() == "::,7:,:,:,,"  # the reference's example
    assert ros2_keys.Qos(reliable=False, depth=42).keyexpr() == "2::,:,:,:,,"
    for bad in ("/camera/front-left", "/a//b", "/1abc"):
        with pytest.raises(ros2_keys.Ros2NameError):
            ros2_keys.qualified_topic("/", bad)


def test_channels_that_cannot_be_ros2_topics_are_left_out() -> None:
    from mcap.records import Channel, Message, Schema

    from silog.replay.ros2_sink import Ros2Settings, Ros2Sink
    from silog.replay.source import LogMessage

    session = open_session(ZenohSettings(listen=[f"tcp/127.0.0.1:{free_loopback_port()}"]))
    sink = Ros2Sink(session, Ros2Settings())
    try:
        text = Schema(id=1, name="std_msgs/msg/String", encoding="ros2msg", data=b"string data\n")
        json_schema = Schema(id=2, name="Thing", encoding="jsonschema", data=b"{}")
        bad = Schema(id=3, name="a/msg/B", encoding="ros2msg", data=b"pkg/Missing x\n")
        assert sink.declare("/chatter", text, "cdr") is not None
        assert sink.declare("/json", json_schema, "json") is None
        assert sink.declare("/front-left", text, "cdr") is None
        assert sink.declare("/bad", bad, "cdr") is None
        assert set(sink.skipped) == {"/json", "/front-left", "/bad"}
        channel = Channel(id=1, topic="/chatter", message_encoding="cdr", metadata={}, schema_id=1)
        for data in (b"\x00\x01\x00\x00\x03\x00\x00\x00hi\x00", b"{}"):
            message = Message(channel_id=1, sequence=0, log_time=0, publish_time=0, data=data)
            item = LogMessage.from_record(0, text, channel, message)
            assert sink.sender(item)(item)
        assert sink.malformed == 1 and sink.topics["/chatter"].sequence == 1
    finally:
        sink.close()
        session.close()


def test_domain_from_the_environment_and_bad_options(
    log: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from silog.cli.replay_sinks import ros2_settings

    monkeypatch.setenv("ROS_DOMAIN_ID", "7")
    assert ros2_settings(True, None, None, None, False).domain == 7
    assert ros2_settings(True, 3, "/a/b/", "n", False).namespace == "/a/b"
    monkeypatch.delenv("ROS_DOMAIN_ID")
    assert ros2_settings(True, None, None, None, False).domain == 0
    for extra, message in (
        (["--ros2", "--ros2-node-name", "bad-name"], "node name"),
        (["--ros2", "--domain", "300"], "between 0 and 232"),
        (["--ros2", "--key-prefix", "x"], "--key-prefix"),
        (["--domain", "3"], "need --ros2"),
    ):
        result = subprocess.run(
            [*SILOG, "replay", str(log), *extra], capture_output=True, text=True, cwd=ROOT
        )
        assert result.returncode == 2 and message in result.stderr, result.stderr


def test_non_loopback_endpoints_are_still_refused(log: Path) -> None:
    for endpoint in ("--listen=tcp/0.0.0.0:7447", "--connect=tcp/192.168.1.20:7447"):
        result = subprocess.run(
            [*SILOG, "replay", str(log), "--ros2", endpoint],
            capture_output=True,
            text=True,
            cwd=ROOT,
        )  # refused
        assert result.returncode == 2 and "not on loopback" in result.stderr, result.stderr
    with pytest.raises(ZenohConfigError, match="only tcp"):
        build_config(ZenohSettings(listen=["udp/127.0.0.1:7447"]))  # refused
    config = build_config(ZenohSettings(connect=["tcp/127.0.0.1:7447"]))
    assert json.loads(config.get_json("scouting/multicast/enabled")) is False


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
