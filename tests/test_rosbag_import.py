"""``silog convert rosbag``: real ROS 1 and ROS 2 bags written with rosbags' writers, converted,
and read back against the analytic motion they were made from."""

from __future__ import annotations

import io
import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from click.testing import CliRunner
from PIL import Image

from silog.cli import main
from silog.converters.rosbag.ego_track import EgoTrack
from silog.converters.rosbag.errors import (
    BagReadError,
    BagTooShortError,
    MessageTypeError,
    MissingTopicError,
)
from silog.converters.rosbag.import_bag import ImportOptions, import_bag
from silog.converters.rosbag.mapping import MappingError, load_mapping, parse_mapping
from tests.readback import read_log, read_metadata
from tests.rosbag_builders import (
    CAMERA_OFFSET_S,
    SIZE,
    T0,
    V0,
    A,
    BagSpec,
    R,
    in_ego,
    world_motion,
    write_bag,
    write_mapping,
)

SILOG = [sys.executable, "-m", "silog"]


def options(out: Path, mapping_path: Path, annotator: str = "rules") -> ImportOptions:
    return ImportOptions(
        out=out, mapping=load_mapping(mapping_path), mapping_path=mapping_path, annotator=annotator
    )


KINDS = ("ros2-sqlite3", "ros2-mcap", "ros1")


@pytest.fixture(scope="module")
def converted(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, Any, dict]]:
    root = tmp_path_factory.mktemp("rosbag")
    mapping = write_mapping(root / "mapping.yaml")
    results = {}
    for kind in KINDS:
        bag, images = write_bag(root / f"bag_{kind}", kind)
        report = import_bag(bag, options(root / f"{kind}.mcap", mapping))
        results[kind] = (Path(report.log), report, images)
    return results


def _clock_start() -> int:
    return T0 + round(CAMERA_OFFSET_S["front"] * 1e9)


@pytest.mark.parametrize("kind", KINDS)
def test_ego_state_and_future_match_the_analytic_motion(converted, kind: str) -> None:
    path, report, _ = converted[kind]
    # Frames need 3.75 s of odometry before them (frame 38 is the first) and get a future while
    # 5 s follow (up to frame 149); the camera runs to frame 199.
    assert report.frames == 162 and report.frames_without_past == 38
    assert report.frames_with_future == 112 and not report.issues
    log = read_log(path)
    states, futures = log["/ego/state"], log["/ego/future"]
    assert [s.frame_index for _, s in states] == list(range(38, 200))
    assert [t for t, _ in states] == [k * 100_000_000 for k in range(38, 200)]
    assert states[0][1].frame_name == "drive-a-038"
    offsets = np.arange(-15, 1) * 0.25
    for t_log, state in states:
        t_frame = (_clock_start() + t_log - T0) / 1e9
        expected = [in_ego(t_frame, t_frame + s) for s in offsets]
        past = state.past
        assert past.time_offset == -3.75 and past.time_step == 0.25 and len(past.pos_x) == 16
        np.testing.assert_allclose(past.pos_x, [e[0][0] for e in expected], atol=2e-5)
        np.testing.assert_allclose(past.pos_y, [e[0][1] for e in expected], atol=2e-5)
        np.testing.assert_allclose(past.vel_x, [e[1][0] for e in expected], atol=1e-4)
        np.testing.assert_allclose(past.vel_y, [e[1][1] for e in expected], atol=1e-4)
        np.testing.assert_allclose(past.accel_x, [e[2][0] for e in expected], atol=2e-3)
        np.testing.assert_allclose(past.accel_y, [e[2][1] for e in expected], atol=2e-3)
        assert state.speed == pytest.approx(V0 + A * t_frame, abs=1e-4)
        assert state.yaw_rate == pytest.approx((V0 + A * t_frame) / R, abs=1e-5)
    assert [t for t, _ in futures] == [k * 100_000_000 for k in range(38, 150)]
    for t_log, future in futures:
        t_frame = (_clock_start() + t_log - T0) / 1e9
        expected = [in_ego(t_frame, t_frame + 0.25 * k)[0] for k in range(1, 21)]
        assert future.time_offset == 0.25 and len(future.pos_x) == 20
        np.testing.assert_allclose(future.pos_x, [e[0] for e in expected], atol=2e-5)
        np.testing.assert_allclose(future.pos_y, [e[1] for e in expected], atol=2e-5)
    paths = log["/ego/future_path"]
    assert len(paths) == len(futures) and len(paths[0][1].poses) == 20


@pytest.mark.parametrize("kind", KINDS)
def test_tf_clips_images_and_metadata(converted, kind: str) -> None:
    path, report, images = converted[kind]
    log = read_log(path)
    ego_tf = []
    copied = []
    for t, message in log["/tf"]:
        for transform in message.transforms:
            pair = (transform.header.frame_id, transform.child_frame_id)
            (ego_tf if pair == ("odom", "base_link") else copied).append((t, transform))
    assert [t for t, _ in ego_tf] == [k * 100_000_000 for k in range(38, 200)]
    for t, transform in ego_tf:
        p, _, _, theta = world_motion((_clock_start() + t - T0) / 1e9)
        tr, q = transform.transform.translation, transform.transform.rotation
        assert (tr.x, tr.y, tr.z) == pytest.approx((p[0], p[1], 0.0), abs=2e-4)
        yaw = math.atan2(2 * q.w * q.z, 1 - 2 * q.z * q.z)
        assert math.remainder(yaw - theta, 2 * math.pi) == pytest.approx(0.0, abs=1e-5)
    # The bag's own odom -> base_link is dropped; map -> odom is copied.
    assert copied and {(c.header.frame_id, c.child_frame_id) for _, c in copied} == {
        ("map", "odom")
    }
    ((_, static),) = log["/tf_static"]
    links = {(s.header.frame_id, s.child_frame_id) for s in static.transforms}
    assert ("base_link", "cam_front_optical") in links
    assert ("cam_front_optical", "camera_front_optical") in links

    # A clip on every 5th frame (all written frames have their past): 40, 45, ..., 195; those
    # up to 145 have the 5 s future, so meta-actions, which the left turn makes steer_left.
    clips = [c for _, c in log["/label/clip"]]
    assert [c.frame_index for c in clips] == list(range(40, 200, 5))
    assert [c.clip_index for c in clips] == list(range(32)) and report.clips == 32
    assert [c.has_kinematics for c in clips] == [c.frame_index < 150 for c in clips]
    kinematic = [c for c in clips if c.has_kinematics]
    assert all(c.lat_action == "steer_left" for c in kinematic)
    assert all(c.lon_action in ("accelerate", "maintain_speed") for c in kinematic)
    assert all(c.route_command == "GO_LEFT" for c in clips)
    assert all(len(c.past.pos_x) == 16 for c in clips)

    # JPEG passes through byte for byte; the raw bgr8 camera became a decodable JPEG.
    front = log["/camera/front/image"]
    assert [bytes(m.data) for _, m in front] == images["front"][38:200]
    assert [bytes(m.data) for _, m in log["/camera/front_right/image"]] == images["front_right"][
        38:200
    ]
    assert all(m.format == "jpeg" and m.header.frame_id == "camera_front_optical" for _, m in front)
    left = log["/camera/front_left/image"]
    assert len(left) == 162 and report.images_encoded == 162
    decoded = np.asarray(Image.open(io.BytesIO(bytes(left[0][1].data))).convert("RGB"), dtype=int)
    assert decoded.shape == (SIZE[1], SIZE[0], 3)
    np.testing.assert_allclose(decoded.mean(axis=(0, 1)), [20, (38 * 3) % 256, 200], atol=4)
    infos = log["/camera/front/camera_info"]
    assert len(infos) == 162 and infos[0][1].k.tolist() == [20.0, 0, 16, 0, 20.0, 12, 0, 0, 1]
    assert infos[0][1].header.frame_id == "camera_front_optical"
    assert "/camera/front_left/camera_info" not in log

    metadata = read_metadata(path)
    assert metadata["silog"]["converter"] == "converters.rosbag"
    assert metadata["silog"]["sequence_id"] == "drive-a"
    assert metadata["silog"]["first_frame_index"] == "38"
    assert metadata["rosbag"]["bag_format"] == kind
    assert json.loads(metadata["rosbag"]["mapping"])["odometry"] == "/odom"
    assert metadata["rosbag"]["start_time_ns"] == str(_clock_start())
    assert metadata["annotation"]["annotator"] == "rules"


def test_cli_writes_a_log_that_silog_tools_accept(converted, tmp_path: Path) -> None:
    bag = converted["ros2-mcap"][1].bag
    mapping = write_mapping(tmp_path / "m.yaml", sequence_id=None)
    out_dir = tmp_path / "logs"
    out_dir.mkdir()
    result = subprocess.run(
        [*SILOG, "convert", "rosbag", bag, "--out", str(out_dir), "--map", str(mapping), "--json"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    log = Path(report["log"])
    assert log == out_dir / "bag_ros2-mcap.mcap" and report["clips"] == 32  # named after the bag
    info = subprocess.run(
        [*SILOG, "info", str(log), "--json"], capture_output=True, text=True, check=True
    )
    described = json.loads(info.stdout)
    described = described[0] if isinstance(described, list) else described
    rates = {t["topic"]: t["rate_hz"] for t in described["topics"]}
    assert rates["/ego/state"] == pytest.approx(10.0) and rates["/label/clip"] == pytest.approx(2.0)
    assert described["labels"]["lat_action"] == {"steer_left": 22, "(none)": 10}

    index = CliRunner().invoke(
        main, ["index", "build", str(out_dir), "--index", str(tmp_path / "idx")]
    )
    assert index.exit_code == 0, index.output

    # `silog annotate` puts its clips exactly where the converter did, with the same labels.
    relabelled = tmp_path / "relabelled"
    again = CliRunner().invoke(main, ["annotate", str(log), "--out", str(relabelled)])
    assert again.exit_code == 0, again.output

    def labels(path: Path) -> list[tuple]:
        return [
            (c.frame_name, c.clip_index, c.intent, c.lon_action, c.lat_action, c.cot_text)
            for _, c in read_log(path)["/label/clip"]
        ]

    assert labels(relabelled / log.name) == labels(log)

    from silog.planner.dataset import load_clips

    clips = load_clips([log], tmp_path / "cache", (16, 24))
    assert len(clips.frame_names) == 32 and clips.has_future.sum() == 22
    assert clips.frame_names[0] == "bag_ros2-mcap-040"


def test_pose_stamped_and_no_annotator(tmp_path: Path) -> None:
    bag, _ = write_bag(tmp_path / "posebag", "ros2-sqlite3", BagSpec(pose=True))
    mapping = write_mapping(tmp_path / "m.yaml", ego={"pose": "/odom"}, tf=None, route=None)
    report = import_bag(bag, options(tmp_path / "out.mcap", mapping, annotator="none"))
    log = read_log(Path(report.log))
    assert "/label/clip" not in log and report.clips == 0
    assert {r.name for _, r in log["/wod/route"]} == {"UNKNOWN"}
    t_log, state = log["/ego/state"][10]
    t_frame = (_clock_start() + t_log - T0) / 1e9
    np.testing.assert_allclose(
        state.past.pos_y[0], in_ego(t_frame, t_frame - 3.75)[0][1], atol=2e-4
    )


def test_left_out_input_is_reported_with_exit_code_3(tmp_path: Path) -> None:
    spec = BagSpec(drop_right=frozenset({60, 61}), odom_gap_s=(12.0, 13.0))
    bag, _ = write_bag(tmp_path / "gappy", "ros1", spec)
    mapping = write_mapping(tmp_path / "m.yaml", stamps="receive")
    out = tmp_path / "gappy.mcap"
    result = CliRunner().invoke(
        main, ["convert", "rosbag", str(bag), "--out", str(out), "--map", str(mapping), "--json"]
    )
    assert result.exit_code == 3, result.output
    report = json.loads(result.output[result.output.index("{") :])
    assert report["issue_counts"] == {"ego_gap": 1, "missing_image": 2}
    assert {i["frame"] for i in report["issues"] if i["kind"] == "missing_image"} == {
        "drive-a-060",
        "drive-a-061",
    }
    log = read_log(out)
    indices = [s.frame_index for _, s in log["/ego/state"]]
    # No frame whose 3.75 s past crosses the gap: frames 120 ... 167 are left out.
    assert 119 in indices and 168 in indices and not set(range(121, 168)) & set(indices)
    assert len(log["/camera/front_right/image"]) == len(indices) - 2
    assert read_metadata(out)["rosbag"]["stamps"] == "receive"


def test_copied_tf_stays_within_the_frames_span(tmp_path: Path) -> None:
    """The cameras stop at 15 s while the odometry and /tf go on to 20 s: the bag's /tf is
    copied from the first frame to the last (frame 149, 14.9 s) and not beyond, so nothing in
    the log comes after its last frame."""
    bag, _ = write_bag(tmp_path / "bag", "ros2-mcap", BagSpec(camera_seconds=15.0))
    report = import_bag(bag, options(tmp_path / "out.mcap", write_mapping(tmp_path / "m.yaml")))
    log = read_log(Path(report.log))
    frame_times = [t for t, _ in log["/ego/state"]]
    assert frame_times[-1] == 14_900_000_000
    copied = [
        t
        for t, message in log["/tf"]
        if any(tr.header.frame_id == "map" for tr in message.transforms)
    ]
    # The bag's /tf is at 10 Hz, 13 ms before each frame (the clock camera's offset).
    assert copied[0] >= frame_times[0] and copied[-1] == 14_887_000_000
    assert max(t for messages in log.values() for t, _ in messages) == frame_times[-1]


def test_a_self_transform_is_left_out_and_reported(tmp_path: Path) -> None:
    """The bag links its ego's world frame to itself (as a map -> map next to map-framed
    odometry): renamed, that would be an odom -> odom transform, which tf2 rejects. It is left
    out of /tf and /tf_static, one issue per topic (exit 3), and the rest is copied."""
    bag, _ = write_bag(tmp_path / "bag", "ros2-sqlite3", BagSpec(self_transform="odom"))
    out = tmp_path / "out.mcap"
    mapping = write_mapping(tmp_path / "m.yaml")
    result = CliRunner().invoke(
        main, ["convert", "rosbag", str(bag), "--out", str(out), "--map", str(mapping), "--json"]
    )
    assert result.exit_code == 3, result.output
    report = json.loads(result.output[result.output.index("{") :])
    issues = {i["topic"]: i for i in report["issues"]}
    assert report["issue_counts"] == {"self_transform": 2} and set(issues) == {"/tf", "/tf_static"}
    assert issues["/tf"]["message"].startswith(f"{report['tf_messages']} transforms from ")
    assert "'odom' to itself" in issues["/tf_static"]["message"]
    assert issues["/tf"]["time_s"] == pytest.approx(3.887)  # the first in the span (3.8 s on)
    log = read_log(out)
    links = {
        (tr.header.frame_id, tr.child_frame_id)
        for topic in ("/tf", "/tf_static")
        for _, message in log[topic]
        for tr in message.transforms
    }
    assert ("map", "odom") in links and ("base_link", "cam_front_optical") in links
    assert not [link for link in links if link[0] == link[1]]


def test_rules_call_a_tight_curve_without_a_route_turn_a_turn(tmp_path: Path) -> None:
    """At 4.5 m/s on the 30 m circle the ego yaws left steadily (2.1 deg a step) and turns
    23-29 deg over each 3 s window, with no route: in the paper's taxonomy lane keeping is
    straight-line driving without sustained yaw, and a turn is sustained yaw the same way."""
    spec = BagSpec(speed=4.5, accel=0.0)
    bag, _ = write_bag(tmp_path / "slow", "ros2-mcap", spec)
    mapping = write_mapping(tmp_path / "m.yaml", route=None)
    log = read_log(Path(import_bag(bag, options(tmp_path / "out.mcap", mapping)).log))
    clips = [c for _, c in log["/label/clip"] if c.has_kinematics]
    assert clips and all(c.route_command == "UNKNOWN" for c in clips)
    assert all(23.0 < c.facts.heading_change_deg < 29.0 for c in clips)
    assert {(c.lat_action, c.rule_intent, c.intent) for c in clips} == {
        ("steer_left", "turning_left", "turning_left")
    }
    assert all(c.needs_llm for c in clips)  # an intersection or a bend: the scene tells


def _fails(args: list[str]) -> Any:
    result = CliRunner().invoke(main, ["convert", "rosbag", *args])
    assert result.exit_code == 1, result.output
    return result


def test_bad_input_fails_clearly_and_writes_nothing(converted, tmp_path: Path) -> None:
    bag = converted["ros2-sqlite3"][1].bag
    out = tmp_path / "out.mcap"

    def check(mapping: Path, expected: str, source: str = bag) -> None:
        result = _fails([source, "--out", str(out), "--map", str(mapping)])
        assert expected in " ".join(result.output.split())  # rich wraps long lines
        assert not out.exists() and not list(tmp_path.glob(".*.partial"))

    check(
        write_mapping(tmp_path / "a.yaml", route="/nope"), "topic /nope (route) is not in the bag"
    )
    check(
        write_mapping(tmp_path / "b.yaml", ego={"odometry": "/cam/front/compressed"}),
        "carries sensor_msgs/msg/CompressedImage, expected nav_msgs/msg/Odometry",
    )
    short, _ = write_bag(tmp_path / "short", "ros1", BagSpec(seconds=7.0))
    check(write_mapping(tmp_path / "c.yaml"), "BagTooShortError", str(short))
    garbage = tmp_path / "garbage.bag"
    garbage.write_bytes(b"#ROSBAG V2.0\n" + b"\x00" * 50)
    check(write_mapping(tmp_path / "d.yaml"), "BagReadError", str(garbage))
    check(
        write_mapping(tmp_path / "e.yaml", cameras={"front": 3}), "cameras.front must be a mapping"
    )


def test_typed_errors(tmp_path: Path) -> None:
    wrong, _ = write_bag(
        tmp_path / "wrong", "ros2-mcap", BagSpec(seconds=2.0, odom_type_on_camera=True)
    )
    mapping = write_mapping(tmp_path / "m.yaml")
    with pytest.raises(MessageTypeError, match=r"/cam/right/compressed \(camera front_right\)"):
        import_bag(wrong, options(tmp_path / "x.mcap", mapping))
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(BagReadError, match="neither a ROS 2 bag directory"):
        import_bag(empty, options(tmp_path / "x.mcap", mapping))
    short, _ = write_bag(tmp_path / "short", "ros2-sqlite3", BagSpec(seconds=8.0))
    with pytest.raises(BagTooShortError, match="no clip with kinematics"):
        import_bag(short, options(tmp_path / "x.mcap", mapping))
    with pytest.raises(MissingTopicError, match="/tf_missing"):
        import_bag(
            short,
            options(tmp_path / "x.mcap", write_mapping(tmp_path / "n.yaml", tf="/tf_missing")),
        )
    assert not (tmp_path / "x.mcap").exists()


def test_mapping_validation() -> None:
    with pytest.raises(MappingError, match=r"unknown key ego\.odom"):
        parse_mapping({"cameras": {"front": "/c"}, "ego": {"odom": "/o"}})
    with pytest.raises(MappingError, match="exactly one motion source"):
        parse_mapping({"cameras": {"front": "/c"}, "ego": {"odometry": "/o", "pose": "/p"}})
    with pytest.raises(MappingError, match="clock_camera 'rear'"):
        parse_mapping({"cameras": {"front": "/c"}, "ego": {"pose": "/p"}, "clock_camera": "rear"})
    with pytest.raises(MappingError, match="camera name 'Front'"):
        parse_mapping({"cameras": {"Front": "/c"}, "ego": {"pose": "/p"}})
    mapping = parse_mapping({"cameras": {"front": "c"}, "ego": {"pose": "/p"}})
    assert mapping.cameras[0].topic == "/c" and mapping.clock_camera == "front"
    assert mapping.frame_rate_hz == 10.0 and mapping.stamps == "header"


def test_ego_track_fit_is_exact_for_cubic_motion() -> None:
    t = np.sort(np.random.default_rng(1).uniform(0, 4, 120))
    t_ns = (t * 1e9).astype(np.int64)
    t = t_ns / 1e9
    x = 1.0 + 2.0 * t - 0.3 * t**2 + 0.05 * t**3
    track = EgoTrack(
        t_ns, np.column_stack([x, np.zeros_like(t), np.zeros_like(t)]), np.zeros_like(t)
    )
    s = track.sample(2_000_000_000)
    assert s.x == pytest.approx(1 + 4 - 1.2 + 0.4, abs=1e-9)
    assert s.vx == pytest.approx(2 - 1.2 + 0.6, abs=1e-7)
    assert s.ax == pytest.approx(-0.6 + 0.6, abs=1e-5)
    assert not track.covered(np.array([-1, 5_000_000_000])).any()


def test_the_documented_example_mapping_parses() -> None:
    text = (Path(__file__).parent.parent / "docs" / "ROSBAG.md").read_text()
    block = text.split("```yaml\n", 1)[1].split("```", 1)[0]
    mapping = parse_mapping(yaml.safe_load(block), "docs/ROSBAG.md")
    assert [c.name for c in mapping.cameras] == ["front", "front_left", "front_right"]
    assert mapping.odometry == "/localization/odometry" and mapping.route is not None
