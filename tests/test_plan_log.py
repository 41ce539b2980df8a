"""Plan runs written into copies of real converted logs, read back as third-party tools would."""

import json
import subprocess
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from silog import __version__
from silog.converters.wod.convert import ConvertOptions, convert_wod, log_path
from silog.logformat import topics
from silog.logformat.log_writer import partial_path
from silog.logformat.taxonomy import INTENTS
from silog.planner.bridge import parse_intent
from silog.planner.plan_log import (
    PlanOrderError,
    PlanRunExistsError,
    PlanRunInfo,
    PlanTargetError,
    PlanValueError,
    is_reasonless,
    plan_messages,
    write_plan_log,
)
from silog.planner.results import ClipPlan
from tests.readback import read_log, read_metadata
from tests.test_viewer_compat import CHECK, _require_node
from tests.wod_builders import sequence_frames, write_shards

SEQ = "0123456789abcdef" * 2


@pytest.fixture(scope="module")
def source(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("plan")
    convert_wod(
        write_shards(root / "in", sequence_frames(SEQ, 16, start=2), shards=2),
        ConvertOptions(out_dir=root / "logs", compression="lz4"),
    )
    return log_path(root / "logs", SEQ)


def _info(run: str = "A", **changes) -> PlanRunInfo:
    fields = {
        "run": run,
        "checkpoint_hash": f"sha256:{run * 8}",
        "checkpoint_path": f"/ckpt/{run}.safetensors",
        "config": {"steps": 10, "tokenizer": {"vocab": 512}},
        "guidance_scale": 1.5,
        "distilled": False,
        "forced_intent": None,
        **changes,
    }
    return PlanRunInfo(**fields)


def _clips(log: Path) -> list[tuple[int, object]]:
    return read_log(log)[topics.LABEL_CLIP]


def _plans(log: Path, offset: float = 1.0, sweep_at: int = 1) -> list[ClipPlan]:
    """One plan per /label/clip: the logged future moved ``offset`` m forward."""
    plans = []
    for number, (t, clip) in enumerate(_clips(log)):
        future = np.stack([clip.future.pos_x, clip.future.pos_y], axis=1).astype(np.float32)
        sweep = None
        if number == sweep_at:
            shifts = np.arange(len(INTENTS), dtype=np.float32)[:, None, None] * [0.0, 1.0]
            sweep = (future[None] + shifts).astype(np.float32)  # intent k: k m to the left
        plans.append(
            ClipPlan(
                log_time_ns=t,
                frame_name=clip.frame_name,
                trajectory=future + np.float32(offset),
                intent_index=2,
                intent_name="following",
                forced_intent=False,
                decoded_intent_index=2,
                parse_ok=True,
                cot_text=f"Perceive: clip {number}. Predict: x. Judge: y. Plan: z. "
                "<INTENT>following</INTENT>",
                cot_latency_ms=100.0 + number,
                action_latency_ms=5.5,
                sweep=sweep,
                extra={"speed_error": 0.25, "ade": 1.0},
            )
        )
    return plans


def _raw(path: Path) -> list[tuple]:
    """Every message with what a bit-exact copy must keep, in the file's own order."""
    with open(path, "rb") as stream:
        return [
            (
                channel.topic,
                message.log_time,
                message.publish_time,
                message.sequence,
                bytes(message.data),
                schema.name,
                schema.data,
            )
            for schema, channel, message in make_reader(stream).iter_messages(log_time_order=False)
        ]


def _key(row: tuple) -> tuple:
    return (row[1], row[0], row[3])


def test_plan_log_copies_everything_and_adds_the_run(tmp_path: Path, source: Path) -> None:
    plans = _plans(source)
    target = tmp_path / "planned.mcap"
    result = write_plan_log(source, target, iter(plans), _info())
    assert result.plans_written == len(plans) == 3
    original = _raw(source)
    assert result.messages_copied == len(original)
    copied = _raw(target)
    assert [r[1] for r in copied] == sorted(r[1] for r in copied)  # written in log-time order
    kept = [r for r in copied if not r[0].startswith("/plan/")]
    assert sorted(kept, key=_key) == sorted(original, key=_key)

    log = read_log(target)
    trajectories = log["/plan/A/trajectory"]
    assert [t for t, _ in trajectories] == [p.log_time_ns for p in plans]
    t, first = trajectories[0]
    clip = _clips(source)[0][1]
    assert first.header.frame_id == "base_link"
    assert first.header.stamp.sec * 10**9 + first.header.stamp.nanosec == t
    assert first.run == "A" and first.frame_name == clip.frame_name
    assert np.array_equal(first.trajectory.pos_x, clip.future.pos_x + np.float32(1.0))
    assert np.array_equal(first.trajectory.pos_y, clip.future.pos_y + np.float32(1.0))
    assert first.trajectory.time_step == 0.25 and first.trajectory.time_offset == 0.25
    assert len(first.trajectory.pos_z) == 0
    assert (first.intent, first.intent_index) == ("following", 2)
    assert (first.decoded_intent, first.decoded_intent_index) == ("following", 2)
    assert not first.forced_intent and first.parse_ok and not first.distilled
    assert first.guidance_scale == 1.5 and first.checkpoint_hash == "sha256:AAAAAAAA"
    assert (first.cot_latency_ms, first.action_latency_ms) == (100.0, 5.5)
    assert list(first.extra_names) == ["ade", "speed_error"]
    assert list(first.extra_values) == [1.0, 0.25]

    reasoning = [m for _, m in log["/plan/A/reasoning"]]
    assert reasoning[2].cot_text == plans[2].cot_text
    assert reasoning[2].decoded_intent == "following" and reasoning[2].parse_ok
    assert not reasoning[2].reasonless and reasoning[2].frame_name == plans[2].frame_name

    sweeps = log["/plan/A/intent_sweep"]
    assert [t for t, _ in sweeps] == [plans[1].log_time_ns]  # only the plan that swept
    sweep = sweeps[0][1]
    assert list(sweep.intents) == list(INTENTS) and len(sweep.trajectories) == 20
    assert (sweep.intent, sweep.intent_index) == ("following", 2)
    assert np.array_equal(sweep.trajectories[7].pos_y, plans[1].sweep[7, :, 1])


def test_plan_path_is_drawn_like_the_logged_future(tmp_path: Path, source: Path) -> None:
    plans = _plans(source, offset=0.0)
    target = tmp_path / "planned.mcap"
    write_plan_log(source, target, plans, _info())
    log = read_log(target)
    logged = dict(log[topics.EGO_FUTURE_PATH])
    paths = log["/plan/A/path"]
    assert len(paths) == len(plans)
    for t, path in paths:
        # The same points as the logged future give the same path, frame and pose stamps (the
        # planner has no heights, so z is 0).
        future = logged[t]
        assert path.header == future.header and path.header.frame_id == topics.BASE_FRAME
        assert len(path.poses) == len(future.poses) == 20
        for planned, logged_pose in zip(path.poses, future.poses, strict=True):
            assert planned.header == logged_pose.header
            assert planned.pose.orientation == logged_pose.pose.orientation
            a, b = planned.pose.position, logged_pose.pose.position
            assert (a.x, a.y, a.z) == (b.x, b.y, 0.0)


def test_metadata_keeps_the_original_records_and_adds_the_run(tmp_path: Path, source) -> None:
    target = tmp_path / "planned.mcap"
    info = _info(guidance_scale=2.0, distilled=True, forced_intent="yielding")
    write_plan_log(source, target, _plans(source), info)
    original = read_metadata(source)
    metadata = read_metadata(target)
    assert {k: v for k, v in metadata.items() if k != "plan/A"} == original
    record = metadata["plan/A"]
    assert record == {
        "run": "A",
        "checkpoint_hash": "sha256:AAAAAAAA",
        "checkpoint_path": "/ckpt/A.safetensors",
        "config": json.dumps(info.config, sort_keys=True),
        "guidance_scale": "2.0",
        "distilled": "true",
        "forced_intent": "yielding",
        "silog_version": __version__,
        "plans": "3",
        "planned_from": source.name,
    }
    first = read_log(target)["/plan/A/trajectory"][0][1]
    assert first.distilled and first.guidance_scale == 2.0


def test_runs_stack_and_a_run_name_is_used_once(tmp_path: Path, source: Path) -> None:
    log1, log2 = tmp_path / "log1.mcap", tmp_path / "log2.mcap"
    write_plan_log(source, log1, _plans(source), _info("A"))
    write_plan_log(log1, log2, _plans(source, offset=2.0), _info("B"))
    # Everything of log1, run A included, is in log2 unchanged.
    kept = [r for r in _raw(log2) if not r[0].startswith("/plan/B/")]
    assert sorted(kept, key=_key) == sorted(_raw(log1), key=_key)
    log = read_log(log2)
    a, b = log["/plan/A/trajectory"][0][1], log["/plan/B/trajectory"][0][1]
    assert np.array_equal(b.trajectory.pos_x, a.trajectory.pos_x + np.float32(1.0))
    assert {"plan/A", "plan/B"} <= set(read_metadata(log2))

    with pytest.raises(PlanRunExistsError, match="already has plan run 'A'"):
        write_plan_log(log2, tmp_path / "log3.mcap", _plans(source), _info("A"))
    assert not (tmp_path / "log3.mcap").exists()


def test_a_run_without_plans_still_claims_its_name(tmp_path: Path, source: Path) -> None:
    empty = tmp_path / "empty.mcap"
    result = write_plan_log(source, empty, [], _info("A"))
    assert result.plans_written == 0 and read_metadata(empty)["plan/A"]["plans"] == "0"
    with pytest.raises(PlanRunExistsError, match="metadata record plan/A"):
        write_plan_log(empty, tmp_path / "again.mcap", [], _info("A"))


def test_refuses_to_overwrite_the_source(tmp_path: Path, source: Path) -> None:
    before = source.read_bytes()
    with pytest.raises(PlanTargetError, match="overwrite the original"):
        write_plan_log(source, source, _plans(source), _info())
    link = tmp_path / "link.mcap"
    link.hardlink_to(source)
    with pytest.raises(PlanTargetError):
        write_plan_log(source, link, _plans(source), _info())
    assert source.read_bytes() == before


def test_unsorted_plans_are_refused_and_leave_no_file(tmp_path: Path, source: Path) -> None:
    plans = _plans(source)
    target = tmp_path / "planned.mcap"
    with pytest.raises(PlanOrderError, match="does not come after"):
        write_plan_log(source, target, [plans[0], plans[2], plans[1]], _info())
    with pytest.raises(PlanOrderError):
        write_plan_log(source, target, [plans[0], plans[0]], _info())
    assert not target.exists() and not partial_path(target).exists()


def test_a_planner_failing_midway_leaves_no_file(tmp_path: Path, source: Path) -> None:
    target = tmp_path / "planned.mcap"
    pulled: list[bool] = []

    def planner() -> Iterator[ClipPlan]:
        for plan in _plans(source)[:2]:
            # Plans are pulled while the copy is being written, not all up front.
            pulled.append(partial_path(target).exists())
            yield plan
        raise RuntimeError("CUDA out of memory")

    with pytest.raises(RuntimeError, match="out of memory"):
        write_plan_log(source, target, planner(), _info())
    assert pulled == [True, True]
    assert not target.exists() and not partial_path(target).exists()


def test_bad_plans_and_run_names_are_typed_errors(tmp_path: Path, source: Path) -> None:
    plan = _plans(source)[0]
    bad = {
        "trajectory": np.zeros((19, 2), np.float32),
        "intent_index": 20,
        "intent_name": "cruising",  # index 2 is following
        "sweep": np.zeros((20, 20, 3), np.float32),
    }
    for field, value in bad.items():
        broken = ClipPlan(**{**plan.__dict__, field: value})
        with pytest.raises(PlanValueError, match=plan.frame_name):
            plan_messages(broken, _info())
    target = tmp_path / "planned.mcap"
    broken = ClipPlan(**{**plan.__dict__, "decoded_intent_index": -1})
    with pytest.raises(PlanValueError):
        write_plan_log(source, target, [broken], _info())
    assert not target.exists()
    for run in ("", "a/b", "run 1", "ü", "x.y"):
        with pytest.raises(ValueError, match="invalid plan run name"):
            _info(run)
    with pytest.raises(PlanValueError, match="forced intent"):
        _info(forced_intent="flying")
    with pytest.raises(PlanValueError, match="config"):
        write_plan_log(source, target, [], _info(config={"path": Path("/x")}))


def test_topic_helpers() -> None:
    assert topics.plan_trajectory_topic("run-1_b") == "/plan/run-1_b/trajectory"
    assert topics.plan_path_topic("A") == "/plan/A/path"
    assert topics.plan_reasoning_topic("A") == "/plan/A/reasoning"
    assert topics.plan_sweep_topic("A") == "/plan/A/intent_sweep"
    assert topics.plan_run_of_topic("/plan/A/path") == "A"
    assert topics.plan_run_of_topic("/ego/future_path") is None
    with pytest.raises(topics.InvalidRunName, match="letters, digits"):
        topics.plan_path_topic("../x")


def test_reasonless_cot() -> None:
    assert is_reasonless("") and is_reasonless("<INTENT>cruising</INTENT>")
    assert is_reasonless("Perceive:  Predict:  Judge:  Plan:  <INTENT>cruising</INTENT>")
    assert not is_reasonless("Perceive: a car. <INTENT>cruising</INTENT>")


def test_reasonless_cot_reads_spans_as_the_bridge_does() -> None:
    # A model's odd-cased span is still only its intent: the bridge takes it as the class, so a
    # plan log does not count it as reasoning. What surrounds it still does.
    for span in (
        "<intent>cruising</intent>",
        "<Intent> CRUISING </intent>",
        "<INTENT>Cruising</INTENT>",
    ):
        assert parse_intent(span).ok and parse_intent(span).name == "cruising"
        assert is_reasonless(span)
        assert is_reasonless(f"Perceive: Predict: Judge: Plan: {span}")
        assert not is_reasonless(f"Perceive: a car. {span}")
    # A span the bridge reads but cannot use is still a span, not reasoning.
    assert (
        is_reasonless("<INTENT>flying</INTENT>") and not parse_intent("<INTENT>flying</INTENT>").ok
    )


def test_viewer_libraries_decode_a_planned_log(tmp_path: Path, source: Path) -> None:
    node = _require_node()
    target = tmp_path / "planned.mcap"
    write_plan_log(source, target, _plans(source), _info())
    result = subprocess.run(
        [node, str(CHECK / "check.mjs"), str(target)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    counts = json.loads(result.stdout)["counts"]
    assert counts["/plan/A/trajectory"] == counts["/plan/A/path"] == 3
    assert counts["/plan/A/reasoning"] == 3 and counts["/plan/A/intent_sweep"] == 1
