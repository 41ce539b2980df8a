import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from silog.converters.wod.convert import ConvertOptions, convert_wod, log_path
from silog.converters.wod.frame import CameraName, WodFrame
from silog.converters.wod.issues import IssueKind, StrictModeError
from silog.converters.wod.to_mcap import OPTICAL_IN_WAYMO_CAMERA
from silog.log_reader import is_complete_mcap
from silog.logformat.trajectory import TrajectoryStates
from tests.readback import read_log, read_metadata
from tests.wod_builders import CAMERAS, sequence_frames, write_shards

A, B = "0123456789abcdef0123456789abcdef", "fedcba9876543210fedcba9876543210"
SILOG = [sys.executable, "-m", "silog"]


def _rated(frames: list[WodFrame], position: int) -> None:
    for k, frame in enumerate(frames):
        if k == position:
            frame.preference_trajectories = [
                TrajectoryStates(
                    pos_x=np.arange(21) * (0.5 + r),
                    pos_y=np.full(21, 0.1 * r),
                    pos_z=np.zeros(21),
                    preference_score=float(9 - 3 * r),
                )
                for r in range(3)
            ]
        else:
            frame.preference_trajectories = [TrajectoryStates(preference_score=-1.0)] * 3


def _quat_matrix(q) -> np.ndarray:
    x, y, z, w = q.x, q.y, q.z, q.w
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def test_round_trip_is_exact(tmp_path: Path) -> None:
    frames = {A: sequence_frames(A, 10, start=3), B: sequence_frames(B, 7)}
    _rated(frames[A], 4)
    shards = write_shards(tmp_path / "in", frames[A] + frames[B], shards=3)
    report = convert_wod(shards, ConvertOptions(out_dir=tmp_path / "out"))
    assert report.sequences_written == 2 and report.frames == 17
    # A starts at frame 3: its first three frames are reported lost (every sequence starts at 0).
    assert [(i.kind, i.frame) for i in report.issues] == [(IssueKind.MISSING_FRAMES, A)]

    for sequence_id, source in frames.items():
        log = read_log(log_path(tmp_path / "out", sequence_id))
        for camera in CAMERAS:
            images = log[f"/camera/{camera.slug}/image"]
            infos = log[f"/camera/{camera.slug}/camera_info"]
            assert [bytes(m.data) for _, m in images] == [
                next(i.jpeg for i in f.images if i.name == camera) for f in source
            ]
            assert all(m.format == "jpeg" for _, m in images)
            calibration = source[0].calibration_for(camera)
            f_u, f_v, c_u, c_v, k1, k2, p1, p2, k3 = calibration.intrinsic
            info = infos[0][1]
            assert info.k.tolist() == [f_u, 0, c_u, 0, f_v, c_v, 0, 0, 1]
            assert info.d.tolist() == [k1, k2, p1, p2, k3]
            assert (info.width, info.height) == (calibration.width, calibration.height)
            assert info.header.frame_id == f"camera_{camera.slug}_optical"
        # Log time is the 10 Hz frame index.
        assert [t for t, _ in log["/ego/state"]] == [f.index * 100_000_000 for f in source]
        for (_, state), (_, future), frame in zip(
            log["/ego/state"], log["/ego/future"], source, strict=True
        ):
            assert state.frame_name == frame.name and state.frame_index == frame.index
            for field in TrajectoryStates.ARRAY_FIELDS:
                assert np.array_equal(getattr(state.past, field), getattr(frame.past, field))
                assert np.array_equal(getattr(future, field), getattr(frame.future, field))
            assert state.speed == pytest.approx(5.0)
        assert [m.command for _, m in log["/wod/route"]] == [int(f.intent) for f in source]
        assert len(log["/ego/future_path"]) == len(source)
        assert len(log["/ego/future_path"][0][1].poses) == 20

        ((_, static),) = log["/tf_static"]
        assert len(static.transforms) == 8
        for transform in static.transforms:
            camera = next(
                c for c in CAMERAS if transform.child_frame_id.endswith(f"_{c.slug}_optical")
            )
            extrinsic = source[0].calibration_for(camera).extrinsic
            expected = extrinsic @ OPTICAL_IN_WAYMO_CAMERA
            t = transform.transform
            assert transform.header.frame_id == "base_link"
            assert np.allclose([t.translation.x, t.translation.y, t.translation.z], expected[:3, 3])
            assert np.allclose(_quat_matrix(t.rotation), expected[:3, :3], atol=1e-9)
            # The optical z axis is the Waymo camera's forward x axis.
            assert np.allclose(_quat_matrix(t.rotation)[:, 2], extrinsic[:3, 0])
        odom = [m.transforms[0] for _, m in log["/tf"]]
        xs = [t.transform.translation.x for t in odom]
        assert odom[0].header.frame_id == "odom" and odom[0].child_frame_id == "base_link"
        assert np.allclose(np.diff(xs), 0.5, atol=0.01)  # 5 m/s at 10 Hz

    rated = read_log(log_path(tmp_path / "out", A))["/wod/rated_trajectories"]
    assert len(rated) == 1 and rated[0][0] == frames[A][4].index * 100_000_000
    for stored, original in zip(
        rated[0][1].trajectories, frames[A][4].preference_trajectories, strict=True
    ):
        assert stored.score == original.preference_score
        assert np.array_equal(stored.pos_x, original.pos_x)
        assert np.array_equal(stored.pos_y, original.pos_y)
    assert "/wod/rated_trajectories" not in read_log(log_path(tmp_path / "out", B))

    metadata = read_metadata(log_path(tmp_path / "out", A))
    assert metadata["wod"] == {"sequence_id": A, "split": "val"}
    assert metadata["silog"]["frame_count"] == "10"
    assert metadata["silog"]["first_frame_index"] == "3"
    assert set(json.loads(metadata["silog"]["source_shards"])) <= {p.name for p in shards}


def test_camera_subset_and_side_files(tmp_path: Path) -> None:
    shards = write_shards(tmp_path / "in", sequence_frames(A, 3), shards=1, split="test")
    (tmp_path / "in" / "test_sequence_frames_for_submission.json").write_text(json.dumps({A: 2}))
    clusters = tmp_path / "clusters.json"
    clusters.write_text(json.dumps({A: {"scenario_cluster": "Cut_ins"}}))
    convert_wod(
        shards,
        ConvertOptions(
            out_dir=tmp_path / "out",
            scenario_clusters=clusters,
            cameras=(CameraName.FRONT, CameraName.REAR),
        ),
    )
    path = log_path(tmp_path / "out", A)
    images = sorted(t for t in read_log(path) if t.endswith("/image"))
    assert images == ["/camera/front/image", "/camera/rear/image"]
    assert read_metadata(path)["wod"] == {
        "sequence_id": A,
        "split": "test",
        "scenario_cluster": "Cut_ins",
        "submission_frame_index": "2",
        "submission_frame_name": f"{A}-002",
    }


def test_parallel_workers_write_the_same_logs(tmp_path: Path) -> None:
    shards = write_shards(tmp_path / "in", sequence_frames(A, 6) + sequence_frames(B, 5))
    convert_wod(shards, ConvertOptions(out_dir=tmp_path / "one"))
    report = convert_wod(shards, ConvertOptions(out_dir=tmp_path / "two", workers=2))
    assert report.sequences_written == 2
    for sequence_id in (A, B):
        assert (
            log_path(tmp_path / "one", sequence_id).read_bytes()
            == log_path(tmp_path / "two", sequence_id).read_bytes()
        )


def _corrupt_one_record(shard: Path) -> None:
    data = bytearray(shard.read_bytes())
    data[200] ^= 0xFF  # inside the first record's payload: its data CRC now fails
    shard.write_bytes(bytes(data))


def test_bad_record_is_skipped_and_good_sequences_written(tmp_path: Path) -> None:
    shards = write_shards(tmp_path / "in", sequence_frames(A, 5) + sequence_frames(B, 5), shards=2)
    _corrupt_one_record(shards[0])
    report = convert_wod(shards, ConvertOptions(out_dir=tmp_path / "out"))
    assert report.sequences_written == 2 and report.frames == 9
    (issue,) = report.issues
    assert issue.kind is IssueKind.CORRUPT_DATA and issue.offset == 0
    assert issue.path == str(shards[0]) and issue.frame is not None


def test_strict_fails_on_the_first_bad_record_and_leaves_nothing_half_written(
    tmp_path: Path,
) -> None:
    shards = write_shards(tmp_path / "in", sequence_frames(A, 5), shards=1)
    _corrupt_one_record(shards[0])
    with pytest.raises(StrictModeError, match="data CRC"):
        convert_wod(shards, ConvertOptions(out_dir=tmp_path / "out", strict=True))
    assert list((tmp_path / "out").iterdir()) == []


def test_image_without_calibration(tmp_path: Path) -> None:
    frames = sequence_frames(A, 3)
    frames[1].calibrations = [c for c in frames[1].calibrations if c.name != CameraName.SIDE_LEFT]
    shards = write_shards(tmp_path / "in", frames, shards=1)
    report = convert_wod(shards, ConvertOptions(out_dir=tmp_path / "out"))
    (issue,) = report.issues
    assert issue.kind is IssueKind.IMAGE_WITHOUT_CALIBRATION and issue.frame == f"{A}-001"
    log = read_log(log_path(tmp_path / "out", A))
    assert len(log["/camera/side_left/image"]) == 2 and len(log["/camera/front/image"]) == 3


def test_cli_exit_codes_and_json_report(tmp_path: Path) -> None:
    shards = write_shards(tmp_path / "in", sequence_frames(A, 4), shards=1)
    ok = subprocess.run(
        [*SILOG, "convert", "wod", str(tmp_path / "in"), "--out", str(tmp_path / "ok"), "--json"],
        capture_output=True,
        text=True,
    )
    assert ok.returncode == 0, ok.stderr
    assert json.loads(ok.stdout)["sequences_written"] == 1
    _corrupt_one_record(shards[0])
    skipped = subprocess.run(
        [*SILOG, "convert", "wod", str(shards[0]), "--out", str(tmp_path / "skip"), "--json"],
        capture_output=True,
        text=True,
    )
    assert skipped.returncode == 3
    assert json.loads(skipped.stdout)["issue_counts"] == {"corrupt_data": 1}
    strict = subprocess.run(
        [*SILOG, "convert", "wod", str(shards[0]), "--out", str(tmp_path / "strict"), "--strict"],
        capture_output=True,
        text=True,
    )
    assert strict.returncode == 1 and "data CRC mismatch" in strict.stderr
    assert str(shards[0]) in strict.stderr and "offset 0" in strict.stderr


def test_resume_after_killing_a_conversion(tmp_path: Path) -> None:
    ids = [f"{n:032x}" for n in range(40)]
    frames = [f for sequence_id in ids for f in sequence_frames(sequence_id, 12)]
    write_shards(tmp_path / "in", frames, shards=4)
    out = tmp_path / "out"
    process = subprocess.Popen(
        [*SILOG, "convert", "wod", str(tmp_path / "in"), "--out", str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and len(list(out.glob("*.mcap"))) < 3:
        time.sleep(0.005)
    os.kill(process.pid, signal.SIGKILL)
    process.wait()
    finished = sorted(out.glob("*.mcap"))
    assert 3 <= len(finished) < len(ids), "the conversion was not killed mid-run"
    assert all(is_complete_mcap(p) for p in finished)  # nothing half-written under a final name
    before = {p: p.stat().st_mtime_ns for p in finished}
    (out / f".{ids[-1]}.mcap.partial").write_bytes(b"left over by the killed run")

    result = subprocess.run(
        [*SILOG, "convert", "wod", str(tmp_path / "in"), "--out", str(out), "--resume", "--json"],
        capture_output=True,
        text=True,
    )
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["sequences_skipped"] == len(finished)
    assert report["sequences_written"] == len(ids) - len(finished)
    assert sorted(p.stem for p in out.glob("*.mcap")) == ids
    assert list(out.glob(".*partial")) == []
    assert all(p.stat().st_mtime_ns == before[p] for p in finished)
    assert all(len(read_log(out / f"{i}.mcap")["/ego/state"]) == 12 for i in ids)


def test_rosbags_anyreader_reads_every_message_from_the_file_alone(tmp_path: Path) -> None:
    from rosbags.highlevel import AnyReader

    shards = write_shards(tmp_path / "in", sequence_frames(A, 4), shards=1)
    convert_wod(shards, ConvertOptions(out_dir=tmp_path / "out"))
    path = log_path(tmp_path / "out", A)
    expected = sum(len(messages) for messages in read_log(path).values())
    with AnyReader([path]) as reader:  # no type store given: types come from the file
        decoded = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages()]
        types = {c.msgtype for c in reader.connections}
    assert len(decoded) == expected
    assert "silog_msgs/msg/EgoState" in types and "sensor_msgs/msg/CompressedImage" in types


def test_strict_with_workers_stops_and_reports_the_issue(tmp_path: Path) -> None:
    ids = [f"{n:032x}" for n in range(8)]
    shards = write_shards(
        tmp_path / "in", [f for i in ids for f in sequence_frames(i, 4)], shards=1
    )
    _corrupt_one_record(shards[0])
    with pytest.raises(StrictModeError) as info:
        convert_wod(shards, ConvertOptions(out_dir=tmp_path / "out", strict=True, workers=2))
    assert info.value.issue.kind is IssueKind.CORRUPT_DATA  # the typed issue crossed processes
    assert all(is_complete_mcap(p) for p in (tmp_path / "out").iterdir())


def test_synth_to_logs_round_trip_is_exact(tmp_path: Path) -> None:
    """synth -> convert -> read back: every image byte, calibration and trajectory value."""
    from silog.converters.wod.codec import decode_frame
    from silog.converters.wod.tfrecord import iter_payloads
    from silog.synth import SynthConfig, generate_wod_split

    summary = generate_wod_split(
        SynthConfig(
            out_dir=tmp_path / "wod",
            split="val",
            sequences=3,
            shards=3,
            frames_per_sequence=12,
            seed=5,
        )
    )
    report = convert_wod(summary.shard_paths, ConvertOptions(out_dir=tmp_path / "logs"))
    assert report.sequences_written == 3 and not report.issues
    source: dict[str, list[WodFrame]] = {}
    for shard in summary.shard_paths:
        for payload in iter_payloads(shard):
            frame = decode_frame(payload)
            source.setdefault(frame.sequence_id, []).append(frame)
    clusters = json.loads(
        next(p for p in summary.side_files if p.name.startswith("val_sequence")).read_text()
    )
    for sequence_id, frames in source.items():
        frames.sort(key=lambda f: f.index)
        path = log_path(tmp_path / "logs", sequence_id)
        log = read_log(path)
        assert (
            read_metadata(path)["wod"]["scenario_cluster"]
            == clusters[sequence_id]["scenario_cluster"]
        )
        for k, frame in enumerate(frames):
            for image in frame.images:
                slug = image.name.slug
                assert bytes(log[f"/camera/{slug}/image"][k][1].data) == image.jpeg
                info = log[f"/camera/{slug}/camera_info"][k][1]
                f_u, f_v, c_u, c_v, k1, k2, p1, p2, k3 = frame.calibration_for(image.name).intrinsic
                assert info.k.tolist() == [f_u, 0, c_u, 0, f_v, c_v, 0, 0, 1]
                assert info.d.tolist() == [k1, k2, p1, p2, k3]
            state, future = log["/ego/state"][k][1], log["/ego/future"][k][1]
            for field in TrajectoryStates.ARRAY_FIELDS:
                assert np.array_equal(getattr(state.past, field), getattr(frame.past, field))
                assert np.array_equal(getattr(future, field), getattr(frame.future, field))
        (static,) = [m for _, m in log["/tf_static"]]
        for transform in static.transforms:
            camera = next(
                c for c in CAMERAS if transform.child_frame_id == f"camera_{c.slug}_optical"
            )
            expected = frames[0].calibration_for(camera).extrinsic @ OPTICAL_IN_WAYMO_CAMERA
            assert np.allclose(_quat_matrix(transform.transform.rotation), expected[:3, :3])
            t = transform.transform.translation
            assert [t.x, t.y, t.z] == expected[:3, 3].tolist()
        rated_frames = [f for f in frames if f.rated_trajectories]
        assert len(rated_frames) == 1  # one rated frame per validation sequence
        ((t_rated, rated),) = log["/wod/rated_trajectories"]
        assert t_rated == rated_frames[0].index * 100_000_000
        for stored, original in zip(
            rated.trajectories, rated_frames[0].rated_trajectories, strict=True
        ):
            assert stored.score == original.preference_score
            assert np.array_equal(stored.pos_x, original.pos_x)
            assert np.array_equal(stored.pos_y, original.pos_y)
