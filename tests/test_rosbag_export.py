"""`silog export rosbag2` on real files: a synthetic validation sequence converted to a log,
exported as rosbag2 bags in both storages, and read back through rosbags (its rosbag2 Reader
and AnyReader), the official mcap reader and sqlite3, the layers `ros2 bag` itself reads."""

from __future__ import annotations

import json
import os
import shutil
import sqlite3
import subprocess
from collections import defaultdict
from io import StringIO
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner, Result
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from ruamel.yaml import YAML

import silog.converters.rosbag.to_rosbag2 as to_rosbag2
from silog.cli import main
from silog.converters.rosbag.to_rosbag2 import (
    BagExistsError,
    Rosbag2Options,
    RosbagExportError,
    export_rosbag2,
)
from silog.log_reader import LogError, iter_raw_messages, read_summary
from silog.logformat import topics
from silog.logformat.taxonomy import INTENTS
from silog.schema_decoder import SchemaDecoder

LATCHED = {topics.TF_STATIC} | {
    f"/camera/{c}/camera_info"
    for c in (
        "front",
        "front_left",
        "front_right",
        "side_left",
        "side_right",
        "rear_left",
        "rear",
        "rear_right",
    )
}
INFINITE = {"sec": 9223372036, "nsec": 854775807}
VIEWER_CHECK = Path(__file__).resolve().parent.parent / "tools" / "viewer_check"


def _cli(*args: str) -> Result:
    return CliRunner().invoke(main, list(args), catch_exceptions=False)


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("rosbag")
    synth = _cli(
        "synth", "wod", "--out", str(root / "data"), "--split", "val", "--sequences", "1",
        "--frames", "20", "--image-size", "160x120",
    )  # fmt: skip
    assert synth.exit_code == 0, synth.output
    convert = _cli("convert", "wod", str(root / "data"), "--out", str(root / "logs"))
    assert convert.exit_code == 0, convert.output
    (path,) = sorted((root / "logs").glob("*.mcap"))
    return path


@pytest.fixture(scope="module")
def source(log: Path) -> dict[str, list[tuple[int, bytes]]]:
    """Per topic, the source's (log time, bytes) in log-time order."""
    messages: dict[str, list[tuple[int, bytes]]] = defaultdict(list)
    for _, channel, message in iter_raw_messages(log):
        messages[channel.topic].append((message.log_time, bytes(message.data)))
    return dict(messages)


def _types(log: Path) -> dict[str, str]:
    summary = read_summary(log)
    return {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}


def _export(*args: str) -> dict[str, Any]:
    result = _cli("export", "rosbag2", *args, "--json")
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)


def _metadata(bag: Path) -> dict[str, Any]:
    return YAML(typ="safe").load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]


STORAGES = [("mcap", "none"), ("sqlite3", "none"), ("mcap", "zstd"), ("sqlite3", "zstd")]


@pytest.mark.parametrize(("storage", "compression"), STORAGES, ids="-".join)
def test_bag_holds_every_message_unchanged(
    log: Path,
    source: dict[str, list[tuple[int, bytes]]],
    tmp_path: Path,
    storage: str,
    compression: str,
) -> None:
    bag = tmp_path / "bag"
    report = _export(
        str(log), "--out", str(bag), "--storage", storage, "--compression", compression
    )
    (written,) = report["bags"]
    assert written["bag"] == str(bag) and written["messages"] == sum(map(len, source.values()))

    with Reader(bag) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == _types(log)
        assert len(reader.connections) == len(source)  # one connection per topic
        got: dict[str, list[tuple[int, bytes]]] = defaultdict(list)
        times = []
        for connection, timestamp, data in reader.messages():
            got[connection.topic].append((timestamp, bytes(data)))
            times.append(timestamp)
    assert got == source
    assert times == sorted(times)

    # AnyReader builds its type store from the definitions stored in the bag and checks each
    # connection's type hash against them; every message must then decode.
    with AnyReader([bag]) as reader:
        decoded = defaultdict(int)
        for connection, timestamp, data in reader.messages():
            message = reader.deserialize(data, connection.msgtype)
            stamp = getattr(message, "header", None)
            if stamp is not None:
                assert stamp.stamp.sec * 10**9 + stamp.stamp.nanosec == timestamp
            decoded[connection.topic] += 1
    assert decoded == {topic: len(messages) for topic, messages in source.items()}


@pytest.mark.parametrize("version", ["8", "9"])
def test_metadata_yaml_counts_duration_types_and_qos(
    log: Path, source: dict[str, list[tuple[int, bytes]]], tmp_path: Path, version: str
) -> None:
    bag = tmp_path / "bag"
    _export(str(log), "--out", str(bag), "--bag-version", version)
    meta = _metadata(bag)
    first = min(t for messages in source.values() for t, _ in messages)
    last = max(t for messages in source.values() for t, _ in messages)
    assert meta["version"] == int(version)
    assert meta["storage_identifier"] == "mcap"
    assert meta["relative_file_paths"] == ["bag.mcap"] and (bag / "bag.mcap").is_file()
    assert meta["message_count"] == sum(map(len, source.values()))
    assert meta["starting_time"]["nanoseconds_since_epoch"] == first
    assert meta["duration"]["nanoseconds"] == last - first == 1_900_000_000
    assert meta["files"][0]["message_count"] == meta["message_count"]
    assert meta["custom_data"]["silog.source"] == log.name
    assert json.loads(meta["custom_data"]["silog.metadata"])["wod"]["split"] == "val"

    jazzy = get_typestore(Stores.ROS2_JAZZY)
    types = _types(log)
    listed = {}
    for entry in meta["topics_with_message_count"]:
        topic = entry["topic_metadata"]
        listed[topic["name"]] = entry["message_count"]
        assert topic["type"] == types[topic["name"]]
        assert topic["serialization_format"] == "cdr"
        if topic["type"] in jazzy.fielddefs:
            # The hash from the log's own text is the one a ROS install computes.
            assert topic["type_description_hash"] == jazzy.hash_rihs01(topic["type"])
        else:
            assert topic["type_description_hash"].startswith("RIHS01_")
        qos = topic["offered_qos_profiles"]
        # v8 stores the profiles as a YAML string of integer policies (Humble can parse it),
        # v9 as a YAML list of policy names (as Jazzy's recorder writes).
        profiles = YAML(typ="safe").load(StringIO(qos)) if version == "8" else qos
        (profile,) = profiles
        latched = topic["name"] in LATCHED
        if version == "8":
            assert profile["reliability"] == 1 and profile["history"] == 3
            assert profile["durability"] == (1 if latched else 2) and profile["liveliness"] == 1
        else:
            assert profile["reliability"] == "reliable" and profile["history"] == "unknown"
            assert profile["durability"] == ("transient_local" if latched else "volatile")
        for duration in ("deadline", "lifespan", "liveliness_lease_duration"):
            assert profile[duration] == INFINITE
    assert listed == {topic: len(messages) for topic, messages in source.items()}
    with Reader(bag) as reader:
        assert reader.message_count == meta["message_count"]
        assert {c.topic: c.msgcount for c in reader.connections} == listed
        qos = {c.topic: c.ext.offered_qos_profiles[0].durability.name for c in reader.connections}
        assert {t for t, d in qos.items() if d == "TRANSIENT_LOCAL"} == LATCHED


def test_storage_files_carry_what_rosbag2_plugins_read(log: Path, tmp_path: Path) -> None:
    summary = read_summary(log)
    schemas = {s.name: s.data for s in summary.schemas.values()}

    mcap_bag = tmp_path / "m"
    _export(str(log), "--out", str(mcap_bag))
    with open(mcap_bag / "m.mcap", "rb") as stream:
        reader = make_reader(stream, validate_crcs=True)
        header = reader.get_header()
        bag_summary = reader.get_summary()
        assert bag_summary is not None
        records = {m.name: m.metadata for m in reader.iter_metadata()}
        assert sum(1 for _ in reader.iter_messages()) == summary.statistics.message_count
    assert header.profile == "ros2"
    assert {s.name: (s.encoding, s.data) for s in bag_summary.schemas.values()} == {
        name: ("ros2msg", data) for name, data in schemas.items()
    }
    for channel in bag_summary.channels.values():
        assert channel.message_encoding == "cdr"
        assert "offered_qos_profiles" in channel.metadata
    # rosbag2's MCAP plugin takes the metadata version (how to parse the QoS) from here.
    serialized = YAML(typ="safe").load(records["rosbag2"]["serialized_metadata"])
    assert serialized["version"] == 8

    sqlite_bag = tmp_path / "s"
    _export(str(log), "--out", str(sqlite_bag), "--storage", "sqlite3")
    db = sqlite3.connect(sqlite_bag / "s.db3")
    try:
        assert db.execute("SELECT schema_version FROM schema").fetchone() == (4,)
        definitions = {
            name: (encoding, text.encode())
            for name, encoding, text in db.execute(
                "SELECT topic_type, encoding, encoded_message_definition FROM message_definitions"
            )
        }
        assert definitions == {name: ("ros2msg", data) for name, data in schemas.items()}
        topic_rows = db.execute("SELECT name, type, serialization_format FROM topics").fetchall()
        assert {name: kind for name, kind, _ in topic_rows} == _types(log)
        assert db.execute("SELECT count(*) FROM messages").fetchone() == (
            summary.statistics.message_count,
        )
    finally:
        db.close()


@pytest.mark.parametrize("compression", ["none", "zstd"])
def test_mcap_storage_reads_in_another_mcap_implementation(
    log: Path, source: dict[str, list[tuple[int, bytes]]], tmp_path: Path, compression: str
) -> None:
    """rosbags wrote the storage file; the TypeScript MCAP reader and ROS 2 message parser
    Foxglove uses must index it, parse every stored definition and decode every message."""
    node = shutil.which("node")
    if node is None or not (VIEWER_CHECK / "node_modules" / "@mcap" / "core").is_dir():
        if os.environ.get("CI"):
            pytest.fail("CI must run the viewer check: node and `bash scripts/setup.sh` needed")
        pytest.skip("node or tools/viewer_check/node_modules missing (run scripts/setup.sh)")
    bag = tmp_path / "bag"
    _export(str(log), "--out", str(bag), "--compression", compression)
    result = subprocess.run(
        [node, str(VIEWER_CHECK / "check.mjs"), str(bag / "bag.mcap")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout)["counts"] == {t: len(m) for t, m in source.items()}


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_custom_types_decode_from_the_bags_definitions_alone(
    log: Path, tmp_path: Path, storage: str
) -> None:
    bag = tmp_path / "bag"
    _export(str(log), "--out", str(bag), "--storage", storage)
    decoder = SchemaDecoder()
    expected = {
        channel.topic: [
            decoder.decode(schema.name, schema.data.decode(), message.data)
            for schema, _, message in iter_raw_messages(log, topics=[channel.topic])
            if schema is not None
        ]
        for channel in read_summary(log).channels.values()
        if channel.topic in (topics.LABEL_CLIP, topics.EGO_STATE)
    }
    with Reader(bag) as reader:
        wanted = [c for c in reader.connections if c.topic in expected]
        assert {c.msgtype for c in wanted} == {
            "silog_msgs/msg/ClipLabel",
            "silog_msgs/msg/EgoState",
        }
        for connection in wanted:
            # Nothing but the bag: an empty store and the connection's message definition.
            store = get_typestore(Stores.EMPTY)
            store.register(get_types_from_msg(connection.msgdef.data, connection.msgtype))
            assert store.hash_rihs01(connection.msgtype) == connection.digest
            got = [
                store.deserialize_cdr(data, connection.msgtype)
                for _, _, data in reader.messages(connections=[connection])
            ]
            want = expected[connection.topic]
            assert len(got) == len(want) > 0
            for a, b in zip(got, want, strict=True):
                assert a.header.stamp.sec == b.header.stamp.sec
                assert a.frame_name == b.frame_name and a.frame_name.count("-") == 1
                assert list(a.past.pos_x) == list(b.past.pos_x) and len(a.past.pos_x) == 16
                if connection.topic == topics.LABEL_CLIP:
                    assert a.intent == b.intent and a.intent in INTENTS
                    assert a.cot_perceive == b.cot_perceive and a.clip_index == b.clip_index
                else:
                    assert a.speed == b.speed and a.frame_index == b.frame_index


def test_topic_filters(
    log: Path, source: dict[str, list[tuple[int, bytes]]], tmp_path: Path
) -> None:
    bag = tmp_path / "bag"
    report = _export(
        str(log), "--out", str(bag), "--topics", "^/(ego|label|tf)", "--exclude", "future|^/tf$"
    )
    kept = {"/ego/state", "/ego/marker", "/label/clip", "/tf_static"}
    assert {t["topic"] for t in report["bags"][0]["topics"]} == kept
    with Reader(bag) as reader:
        assert {c.topic for c in reader.connections} == kept
        assert reader.message_count == sum(len(source[t]) for t in kept)
    durability = {t["topic"]: t["durability"] for t in report["bags"][0]["topics"]}
    assert durability["/tf_static"] == "transient_local"
    assert durability["/ego/state"] == "volatile"

    nothing = _cli(
        "export", "rosbag2", str(log), "--out", str(tmp_path / "none"), "--topics", "^/x"
    )
    assert nothing.exit_code == 1 and "leave no topic" in nothing.output
    assert not (tmp_path / "none").exists()
    bad = _cli("export", "rosbag2", str(log), "--out", str(tmp_path / "bad"), "--topics", "(")
    assert bad.exit_code == 2


def test_several_logs_one_bag_each(log: Path, tmp_path: Path) -> None:
    logs = tmp_path / "logs"
    logs.mkdir()
    shutil.copy(log, logs / "a.mcap")
    shutil.copy(log, logs / "b.mcap")
    report = _export(str(logs / "a.mcap"), str(logs / "b.mcap"), "--out", str(tmp_path / "bags"))
    assert [b["bag"] for b in report["bags"]] == [str(tmp_path / "bags" / n) for n in "ab"]
    for name in "ab":
        assert _metadata(tmp_path / "bags" / name)["relative_file_paths"] == [f"{name}.mcap"]
    # A directory of logs gives the same layout, even holding a single log.
    (logs / "b.mcap").unlink()
    report = _export(str(logs), "--out", str(tmp_path / "dir"))
    assert [b["bag"] for b in report["bags"]] == [str(tmp_path / "dir" / "a")]


def test_refuses_an_existing_output(log: Path, tmp_path: Path) -> None:
    existing = tmp_path / "bag"
    existing.mkdir()
    (existing / "keep.txt").write_text("mine")
    result = _cli("export", "rosbag2", str(log), "--out", str(existing))
    assert result.exit_code == 1 and "exists already" in result.output
    assert [p.name for p in existing.iterdir()] == ["keep.txt"]
    empty = tmp_path / "empty"
    empty.mkdir()
    assert _cli("export", "rosbag2", str(log), "--out", str(empty)).exit_code == 1
    assert list(empty.iterdir()) == []

    # Several logs: one existing bag stops the export before any bag is written.
    shutil.copy(log, tmp_path / "a.mcap")
    shutil.copy(log, tmp_path / "b.mcap")
    (tmp_path / "bags" / "b").mkdir(parents=True)
    args = [str(tmp_path / "a.mcap"), str(tmp_path / "b.mcap"), "--out", str(tmp_path / "bags")]
    assert _cli("export", "rosbag2", *args).exit_code == 1
    assert [p.name for p in (tmp_path / "bags").iterdir()] == ["b"]
    with pytest.raises(BagExistsError):
        export_rosbag2([tmp_path / "a.mcap", tmp_path / "b.mcap"], tmp_path / "bags")


def test_truncated_source_is_refused_and_nothing_is_left(log: Path, tmp_path: Path) -> None:
    data = log.read_bytes()
    broken = tmp_path / "in" / "broken.mcap"
    broken.parent.mkdir()
    broken.write_bytes(data[: len(data) // 2])
    out = tmp_path / "out"
    result = _cli("export", "rosbag2", str(broken), "--out", str(out / "bag"))
    assert result.exit_code == 1
    assert "not a complete MCAP" in result.output and str(broken) in result.output
    assert not out.exists()
    with pytest.raises(RosbagExportError, match="not a complete MCAP"):
        export_rosbag2([broken], out / "bag")


def test_a_failure_while_writing_leaves_nothing_behind(
    log: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def failing(path: Path, topics: list[str] | None = None) -> Any:
        for number, item in enumerate(iter_raw_messages(path, topics)):
            if number == 100:
                raise LogError(f"{path}: chunk decompression failed")
            yield item

    monkeypatch.setattr(to_rosbag2, "iter_raw_messages", failing)
    for storage in ("mcap", "sqlite3"):
        with pytest.raises(RosbagExportError, match="chunk decompression failed"):
            export_rosbag2(
                [log], tmp_path / "new" / "dirs" / "bag", Rosbag2Options(storage=storage)
            )
        assert list(tmp_path.iterdir()) == []  # no bag, no staging, not even the new parents
