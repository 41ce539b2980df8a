"""WOD-E2E submissions on real files: a synthetic test split converted to logs, a hand-made
constant-velocity plan run written into copies of them, and `silog export wod-submission`."""

from __future__ import annotations

import json
import struct
import tarfile
from dataclasses import dataclass
from itertools import pairwise
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner, Result

from silog.annotate.choice import AnnotatorChoice
from silog.annotate.relabel import relabel_log
from silog.cli import main
from silog.converters.wod.convert import ConvertOptions, convert_wod, log_path
from silog.converters.wod.submission import (
    FramePrediction,
    SubmissionMetadata,
    decode_submission,
    encode_submission,
    message_classes,
    read_submission,
)
from silog.log_reader import iter_raw_messages, read_summary
from silog.logformat import topics
from silog.logformat.taxonomy import INTENTS
from silog.planner.plan_log import PlanRunInfo, write_plan_log
from silog.planner.results import ClipPlan
from silog.schema_decoder import SchemaDecoder
from silog.windows import write_windows
from tests.wod_builders import sequence_frames, write_shards

RUN = "cv"
METADATA_ARGS = [
    "--account-name",
    "someone@example.com",
    "--method-name",
    "silog-cv",
    "--authors",
    "Ada",
    "--authors",
    "Grace",
    "--affiliation",
    "Lab",
    "--description",
    "constant velocity",
    "--method-link",
    "https://example.com/cv",
    "--no-uses-public-model-pretraining",
    "--num-model-parameters",
    "0",
    "--public-model-names",
    "none-1",
    "--public-model-names",
    "none-2",
]


@dataclass(frozen=True)
class Split:
    logs: Path  # converted logs
    planned: Path  # copies with the plan run RUN
    submission_frames: dict[str, int]  # sequence id -> frame index (the side file)
    plans: dict[str, np.ndarray]  # frame name -> (20, 2) planned trajectory


def _labels(path: Path) -> list[tuple[int, object]]:
    decoder = SchemaDecoder()
    return [
        (message.log_time, decoder.decode(schema.name, schema.data.decode(), message.data))
        for schema, _, message in iter_raw_messages(path, topics=[topics.LABEL_CLIP])
        if schema is not None
    ]


def _constant_velocity(label: object) -> np.ndarray:
    """20 points continuing the last past step, t = 0.25 ... 5 s."""
    x, y = np.asarray(label.past.pos_x), np.asarray(label.past.pos_y)
    step = np.array([x[-1] - x[-2], y[-1] - y[-2]])
    return (np.array([x[-1], y[-1]]) + np.arange(1, 21)[:, None] * step).astype(np.float32)


@pytest.fixture(scope="module")
def split(tmp_path_factory: pytest.TempPathFactory) -> Split:
    root = tmp_path_factory.mktemp("submission")
    result = CliRunner().invoke(
        main,
        [
            *("synth", "wod", "--out", str(root / "test"), "--split", "test"),
            *("--sequences", "3", "--frames", "40", "--image-size", "160x120", "--shards", "2"),
        ],
    )
    assert result.exit_code == 0, result.output
    convert_wod([root / "test"], ConvertOptions(out_dir=root / "logs"))
    frames = json.loads((root / "test" / "test_sequence_frames_for_submission.json").read_text())
    info = PlanRunInfo(RUN, "none", "", {"kind": "constant velocity"}, 1.0, False, None)
    plans: dict[str, np.ndarray] = {}
    (root / "planned").mkdir()
    for sequence_id in frames:
        source = log_path(root / "logs", sequence_id)
        clip_plans = []
        for t, label in _labels(source):
            trajectory = _constant_velocity(label)
            plans[label.frame_name] = trajectory
            clip_plans.append(
                ClipPlan(t, label.frame_name, trajectory, 0, INTENTS[0], False, 0, True, "", 0, 0)
            )
        write_plan_log(source, root / "planned" / source.name, clip_plans, info)
    return Split(root / "logs", root / "planned", frames, plans)


def _export(*args: str) -> Result:
    return CliRunner().invoke(main, ["export", *args])


def _frame_names(frames: dict[str, int]) -> list[str]:
    return sorted(f"{s}-{i:03d}" for s, i in frames.items())


def test_submission_frame_is_a_clip_in_convert_and_annotate(split: Split, tmp_path: Path) -> None:
    for sequence_id, submission_index in split.submission_frames.items():
        source = log_path(split.logs, sequence_id)
        silog_meta = read_summary(source).metadata["silog"]
        first, last = int(silog_meta["first_frame_index"]), int(silog_meta["last_frame_index"])
        assert submission_index == last and submission_index % 5 != 0  # off the 2 Hz grid
        expected = sorted({i for i in range(first, last + 1) if i % 5 == 0} | {submission_index})
        relabelled = tmp_path / source.name
        relabel_log(source, relabelled, AnnotatorChoice("rules").for_sequence(sequence_id))
        for path in (source, relabelled):
            labels = _labels(path)
            assert [label.frame_index for _, label in labels] == expected
            assert [label.clip_index for _, label in labels] == list(range(len(expected)))
            assert [t for t, _ in labels] == [i * 100_000_000 for i in expected]
            assert labels[0][1].previous_clip_index == -1 and labels[0][1].previous_frame_name == ""
            for (_, before), (_, after) in pairwise(labels):
                assert after.previous_clip_index == before.clip_index
                assert after.previous_frame_name == before.frame_name
            at_submission = [label for _, label in labels if label.frame_index == submission_index]
            assert len(at_submission) == 1
            assert at_submission[0].frame_name == f"{sequence_id}-{submission_index:03d}"


@pytest.mark.parametrize(("submission_index", "anchors"), [(7, [0, 5, 7, 10]), (10, [0, 5, 10])])
def test_submission_frame_between_or_on_the_grid(
    tmp_path: Path, submission_index: int, anchors: list[int]
) -> None:
    sequence_id = "ab" * 16
    shards = write_shards(tmp_path / "in", sequence_frames(sequence_id, 12), shards=1, split="test")
    side = tmp_path / "frames.json"
    side.write_text(json.dumps({sequence_id: submission_index}))
    convert_wod(shards, ConvertOptions(out_dir=tmp_path / "out", submission_frames=side))
    labels = [label for _, label in _labels(log_path(tmp_path / "out", sequence_id))]
    assert [label.frame_index for label in labels] == anchors
    assert [label.previous_clip_index for label in labels] == list(range(-1, len(anchors) - 1))


def test_export_writes_verified_shards_and_archive(split: Split, tmp_path: Path) -> None:
    out = tmp_path / "sub"
    result = _export(
        "wod-submission",
        str(split.planned),
        "--run",
        RUN,
        "--out",
        str(out),
        "--shards",
        "2",
        *METADATA_ARGS,
        "--json",
    )
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    wanted = _frame_names(split.submission_frames)
    assert report["verified"] is True and report["problems"] == []
    assert report["predictions"] == report["frames_requested"] == 3 and report["missing"] == []
    # Every clip was planned; only the submission frames are exported.
    assert report["unrequested_predictions"] == len(split.plans) - 3
    names = ["mysubmission.binproto-00000-of-00002", "mysubmission.binproto-00001-of-00002"]
    assert [Path(p).name for p in report["shards"]] == names
    assert sorted(p.name for p in out.iterdir()) == [*names, "mysubmission.tar.gz"]

    expected_metadata = SubmissionMetadata(
        account_name="someone@example.com",
        unique_method_name="silog-cv",
        authors=("Ada", "Grace"),
        affiliation="Lab",
        description="constant velocity",
        method_link="https://example.com/cv",
        uses_public_model_pretraining=False,
        num_model_parameters="0",
        public_model_names=("none-1", "none-2"),
    )
    for source in ([out / n for n in names], [out], [out / "mysubmission.tar.gz"]):
        submission = read_submission(source)
        assert submission.metadata == expected_metadata
        assert sorted(p.frame_name for p in submission.predictions) == wanted
        for prediction in submission.predictions:
            planned = split.plans[prediction.frame_name]
            assert prediction.pos_x.tobytes() == planned[:, 0].tobytes()
            assert prediction.pos_y.tobytes() == planned[:, 1].tobytes()

    # The shards parsed with the descriptors directly: every shard carries all the metadata.
    counts = []
    for name in names:
        proto = message_classes()["E2EDChallengeSubmission"]()
        proto.ParseFromString((out / name).read_bytes())
        assert proto.submission_type == 1 and proto.HasField("uses_public_model_pretraining")
        assert not proto.uses_public_model_pretraining and proto.num_model_parameters == "0"
        assert (proto.account_name, proto.unique_method_name) == ("someone@example.com", "silog-cv")
        assert list(proto.authors) == ["Ada", "Grace"] and proto.method_link.endswith("/cv")
        assert list(proto.public_model_names) == ["none-1", "none-2"]
        assert all(
            len(p.trajectory.pos_x) == len(p.trajectory.pos_y) == 20 for p in proto.predictions
        )
        counts.append(len(proto.predictions))
    assert sorted(counts) == [1, 2]
    with tarfile.open(out / "mysubmission.tar.gz") as archive:
        assert sorted(archive.getnames()) == names
        for name in names:
            member = archive.extractfile(name)
            assert member is not None and member.read() == (out / name).read_bytes()

    # A rerun with one shard leaves one submission in the folder, not a mix of both.
    again = _export(
        "wod-submission", str(split.planned), "--run", RUN, "--out", str(out), *METADATA_ARGS
    )
    assert again.exit_code == 0, again.output
    assert "read back" in again.stderr
    assert sorted(p.name for p in out.iterdir()) == [
        "mysubmission.binproto-00000-of-00001",
        "mysubmission.tar.gz",
    ]


def test_byte_layout_of_a_small_submission() -> None:
    prediction = FramePrediction("s-001", np.array([1.0]), np.array([-2.0]))
    metadata = SubmissionMetadata(
        account_name="a",
        authors=("x", "y"),
        uses_public_model_pretraining=True,
        num_model_parameters="2K",
    )
    one, minus_two = struct.pack("<f", 1.0), struct.pack("<f", -2.0)
    trajectory = b"\x0a\x04" + one + b"\x12\x04" + minus_two  # 1, 2: packed float (wire type 2)
    frame = b"\x0a\x05s-001" + b"\x12" + bytes([len(trajectory)]) + trajectory
    predictions = b"\x0a" + bytes([len(frame)]) + frame  # 1: one FrameTrajectoryPredictions
    expected = (
        predictions
        + b"\x10\x01"  # 2 submission_type = E2ED_SUBMISSION (varint)
        + b"\x1a\x01a"  # 3 account_name
        + b"\x2a\x01x\x2a\x01y"  # 5 authors, repeated
        + b"\x58\x01"  # 11 uses_public_model_pretraining = true (varint)
        + b"\x62\x022K"  # 12 num_model_parameters
    )
    assert encode_submission([prediction], metadata) == expected
    read_metadata, (read,) = decode_submission(expected)
    assert read_metadata == metadata and read.same_as(prediction)


def test_missing_prediction_fails_naming_it_unless_allowed(split: Split, tmp_path: Path) -> None:
    frames = dict(split.submission_frames)
    unplanned = sorted(frames)[0]
    frames[unplanned] = 38  # not a clip: the run has no trajectory there
    frames_file = tmp_path / "test_sequence_frames_for_submission.json"
    frames_file.write_text(json.dumps(frames))
    args = ["wod-submission", str(split.planned), "--run", RUN, "--frames", str(frames_file)]
    failed = _export(*args, "--out", str(tmp_path / "a"), *METADATA_ARGS)
    assert failed.exit_code == 1, failed.output
    assert f"{unplanned}-038" in failed.stderr and "--allow-missing" in failed.stderr
    assert not (tmp_path / "a").exists()

    allowed = _export(
        *args, "--out", str(tmp_path / "b"), *METADATA_ARGS, "--allow-missing", "--json"
    )
    assert allowed.exit_code == 0, allowed.output
    report = json.loads(allowed.stdout)
    assert report["missing"] == [f"{unplanned}-038"] and report["predictions"] == 2
    assert report["verified"] is True and "1 of 3 requested frames" in allowed.stderr
    names = [p.frame_name for p in read_submission([tmp_path / "b"]).predictions]
    assert sorted(names) == [n for n in _frame_names(frames) if n != f"{unplanned}-038"]


def test_unknown_run_lists_every_frame(split: Split, tmp_path: Path) -> None:
    result = _export(
        "wod-submission",
        str(split.logs),
        "--run",
        "nope",
        "--out",
        str(tmp_path / "x"),
        *METADATA_ARGS,
    )
    assert result.exit_code == 1
    assert all(name in result.stderr for name in _frame_names(split.submission_frames))
    assert "/plan/nope/trajectory" in result.stderr


@pytest.mark.parametrize(
    "dropped", [("--num-model-parameters", "0"), ("--no-uses-public-model-pretraining",)]
)
def test_missing_required_metadata_is_a_usage_error(
    split: Split, tmp_path: Path, dropped: tuple[str, ...]
) -> None:
    args = list(METADATA_ARGS)
    start = args.index(dropped[0])
    del args[start : start + len(dropped)]
    result = _export(
        "wod-submission", str(split.planned), "--run", RUN, "--out", str(tmp_path / "s"), *args
    )
    assert result.exit_code == 2, result.output
    assert dropped[0] in result.stderr
    assert not (tmp_path / "s").exists()


def test_old_export_invocation_still_cuts_windows(split: Split, tmp_path: Path) -> None:
    log = log_path(split.logs, sorted(split.submission_frames)[0])
    windows = tmp_path / "w.jsonl"
    write_windows(windows, [{"log": str(log), "t_start": 1.0, "t_end": 2.0}])
    for form in ([], ["windows"]):
        out = tmp_path / f"cuts{len(form)}"
        result = _export(*form, "--windows", str(windows), "--out", str(out), "--json")
        assert result.exit_code == 0, result.output
        (exported,) = json.loads(result.stdout)
        assert Path(exported["path"]).parent == out and exported["messages"] > 0
    assert _export().exit_code == 2
    mixed = _export("--windows", str(windows), "wod-submission", str(log), "--run", RUN)
    assert mixed.exit_code == 2


def test_a_cut_short_log_is_submitted_up_to_its_cut_with_a_warning(
    split: Split, tmp_path: Path
) -> None:
    """A planned log whose recorder died before the footer: every frame is still read (exit 3
    with the warning); --strict stops before anything is written."""
    logs = tmp_path / "planned"
    logs.mkdir()
    for log in split.planned.glob("*.mcap"):
        (logs / log.name).write_bytes(log.read_bytes())
    cut = sorted(logs.glob("*.mcap"))[0]
    cut.write_bytes(cut.read_bytes()[:-1])  # the closing magic lost
    args = ["wod-submission", str(logs), "--run", RUN, *METADATA_ARGS]
    done = _export(*args, "--out", str(tmp_path / "a"))
    assert done.exit_code == 3, done.output
    assert f"{cut}: cut short at byte" in " ".join(done.stderr.split())
    assert "read back" in done.stderr
    strict = _export(*args, "--out", str(tmp_path / "b"), "--strict")
    assert strict.exit_code == 1 and "cut short" in strict.stderr
    assert not (tmp_path / "b").exists()
