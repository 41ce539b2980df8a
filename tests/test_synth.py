"""The synthetic WOD-E2E generator: format, physics, labels, visibility, determinism."""

from __future__ import annotations

import dataclasses
import io
import json
import math
import re
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from silog.annotate.intents import contradiction
from silog.annotate.meta_actions import label_meta_actions
from silog.converters.wod.codec import decode_frame
from silog.converters.wod.frame import CameraName, WodFrame
from silog.converters.wod.tfrecord import iter_payloads
from silog.logformat.frames import RouteIntent
from silog.logformat.taxonomy import INTENT_INDEX, INTENTS, LONG_TAIL_INTENTS
from silog.synth import SynthConfig, SynthSummary, generate_wod_split
from silog.synth.cameras import camera_rig
from silog.synth.kinematics import DT, MAX_STEER_RAD, Timeline
from silog.synth.meshes import frame_faces, static_faces
from silog.synth.render import FrameView, render, sky_background
from silog.synth.scenarios import SCENARIOS
from silog.synth.scenarios.base import SCENARIO_CLUSTERS
from silog.synth.world import EGO_LENGTH_M, EGO_REAR_OVERHANG_M, EGO_WIDTH_M, rectangle

SMALL = (64, 72)
SHARD_RE = {
    "training": r"training_202504031202_202504151040\.tfrecord-(\d{5})-of-(\d{5})",
    "val": r"val_202504211843\.tfrecord-(\d{5})-of-(\d{5})",
    "test": r"test_202504211836-202504220845\.tfrecord-(\d{5})-of-(\d{5})",
}
VQA_CATEGORIES = {"existence", "counting", "spatial_ref", "occlusion", "motion", "common_sense"}


@dataclasses.dataclass
class Split:
    summary: SynthSummary
    frames: dict[str, list[WodFrame]]  # by sequence id, sorted by index
    shard_of: dict[str, int]  # frame name -> shard number
    order: list[list[str]]  # frame names per shard, in file order
    truth: list[dict]


def _generate(out: Path, split: str, **options: object) -> Split:
    summary = generate_wod_split(SynthConfig(out, split, **options))  # type: ignore[arg-type]
    frames: dict[str, list[WodFrame]] = defaultdict(list)
    shard_of: dict[str, int] = {}
    order: list[list[str]] = []
    for number, path in enumerate(summary.shard_paths):
        names = []
        for payload in iter_payloads(path):
            frame = decode_frame(payload)
            frames[frame.sequence_id].append(frame)
            shard_of[frame.name] = number
            names.append(frame.name)
        order.append(names)
    for sequence in frames.values():
        sequence.sort(key=lambda f: f.index)
    truth = [json.loads(line) for line in summary.ground_truth_path.read_text().splitlines()]
    return Split(summary, dict(frames), shard_of, order, truth)


@pytest.fixture(scope="module")
def val(tmp_path_factory: pytest.TempPathFactory) -> Split:
    return _generate(
        tmp_path_factory.mktemp("val"),
        "val",
        sequences=4,
        shards=3,
        image_size=SMALL,
        frames_per_sequence=30,
        seed=5,
    )


@pytest.fixture(scope="module")
def training(tmp_path_factory: pytest.TempPathFactory) -> Split:
    return _generate(
        tmp_path_factory.mktemp("training"),
        "training",
        sequences=3,
        image_size=SMALL,
        frames_per_sequence=24,
        seed=2,
    )


@pytest.fixture(scope="module")
def held_out(tmp_path_factory: pytest.TempPathFactory) -> Split:
    return _generate(
        tmp_path_factory.mktemp("test"),
        "test",
        sequences=2,
        image_size=SMALL,
        frames_per_sequence=12,
        seed=3,
    )


# ----------------------------------------------------------------------------------- config
@pytest.mark.parametrize(
    "options, message",
    [
        ({"split": "validation"}, "unknown split"),
        ({"sequences": 0}, "sequences"),
        ({"shards": 0}, "shards"),
        ({"frames_per_sequence": 0}, "frames_per_sequence"),
        ({"frames_per_sequence": 1000}, "frames_per_sequence"),
        ({"image_size": (16, 18)}, "image_size"),
        ({"image_size": (160,)}, "image_size"),
        ({"image_size": (160.0, 178.0)}, "image_size"),
        ({"counterfactual_share": 1.5}, "counterfactual_share"),
        ({"counterfactual_share": -0.1}, "counterfactual_share"),
        ({"counterfactual_share": True}, "counterfactual_share"),
    ],
)
def test_bad_config_is_rejected(tmp_path: Path, options: dict, message: str) -> None:
    arguments = {"out_dir": tmp_path, "split": "val", **options}
    with pytest.raises(ValueError, match=message):
        SynthConfig(**arguments)


# ----------------------------------------------------------------------------------- shards
@pytest.mark.parametrize("which", ["val", "training", "held_out"])
def test_shards_are_named_and_shuffled_like_the_release(
    which: str, request: pytest.FixtureRequest
) -> None:
    split: Split = request.getfixturevalue(which)
    name = {"val": "val", "training": "training", "held_out": "test"}[which]
    paths = split.summary.shard_paths
    for number, path in enumerate(paths):
        match = re.fullmatch(SHARD_RE[name], path.name)
        assert match, path.name
        assert (int(match[1]), int(match[2])) == (number, len(paths))
    assert sorted(split.frames) == sorted(split.summary.sequence_ids)
    for sequence_id, frames in split.frames.items():
        assert re.fullmatch(r"[0-9a-f]{32}", sequence_id)
        assert [f.name for f in frames] == [f"{sequence_id}-{i:03d}" for i in range(len(frames))]
        assert len({split.shard_of[f.name] for f in frames}) > 1, "a sequence sits in one shard"
    leftovers = [p.name for p in paths[0].parent.iterdir() if p.name.startswith(".")]
    assert not leftovers, leftovers


def test_frames_are_shuffled_within_shards(val: Split) -> None:
    shuffled = 0
    for names in val.order:
        by_sequence: dict[str, list[int]] = defaultdict(list)
        for name in names:
            sequence_id, index = name.rsplit("-", 1)
            by_sequence[sequence_id].append(int(index))
        shuffled += sum(indices != sorted(indices) for indices in by_sequence.values())
        assert len(by_sequence) > 1, "a shard holds frames of one sequence only"
    assert shuffled >= len(val.order)


# ----------------------------------------------------------------------------------- frames
def _check_frame_layout(frame: WodFrame, image_size: tuple[int, int]) -> None:
    cameras = [c for c in CameraName if c is not CameraName.UNKNOWN]
    assert sorted(int(i.name) for i in frame.images) == list(range(1, 9))
    assert sorted(int(c.name) for c in frame.calibrations) == list(range(1, 9))
    for image in frame.images:
        calibration = frame.calibration_for(image.name)
        assert calibration is not None
        decoded = Image.open(io.BytesIO(image.jpeg))
        assert decoded.format == "JPEG"
        assert decoded.size == (calibration.width, calibration.height)
    width, height = image_size
    expected_height = {CameraName.REAR_LEFT: 587, CameraName.REAR_RIGHT: 587, CameraName.REAR: 551}
    yaws = {1: 0, 2: 45, 3: -45, 4: 90, 5: -90, 6: 140, 7: 180, 8: -140}
    for camera in cameras:
        calibration = frame.calibration_for(camera)
        assert calibration is not None
        assert calibration.width == width
        assert calibration.height == round(height * expected_height.get(camera, 1079) / 1079)
        f_u = calibration.intrinsic[0]
        assert f_u == pytest.approx(width / 2 / math.tan(math.radians(23.6)), rel=0.01)
        assert not calibration.intrinsic[4:].any()
        rotation = calibration.extrinsic[:3, :3]
        np.testing.assert_allclose(rotation @ rotation.T, np.eye(3), atol=1e-9)
        assert calibration.extrinsic[3].tolist() == [0, 0, 0, 1]
        yaw = math.degrees(math.atan2(rotation[1, 0], rotation[0, 0]))
        assert abs(math.remainder(yaw - yaws[int(camera)], 360)) < 2.0
        assert 1.8 <= calibration.extrinsic[2, 3] <= 2.1
    past = frame.past
    assert len(past) == 16
    for field in ("pos_y", "vel_x", "vel_y", "accel_x", "accel_y"):
        assert len(getattr(past, field)) == 16
    assert (past.pos_x[-1], past.pos_y[-1]) == (0.0, 0.0)
    assert frame.timestamp_micros == 0
    assert frame.intent in (RouteIntent.GO_STRAIGHT, RouteIntent.GO_LEFT, RouteIntent.GO_RIGHT)


def test_val_frames_layout_and_rated_trajectories(val: Split) -> None:
    for frames in val.frames.values():
        rated = []
        for frame in frames:
            _check_frame_layout(frame, SMALL)
            assert len(frame.future) == 20 and len(frame.future.pos_z) == 20
            assert not len(frame.future.vel_x) and not len(frame.future.accel_x)
            assert len(frame.preference_trajectories) == 3
            if frame.rated_trajectories:
                rated.append(frame)
            else:
                for placeholder in frame.preference_trajectories:
                    assert placeholder.preference_score == -1.0 and len(placeholder) == 0
        assert len(rated) == 1, "exactly one rated frame per validation sequence"
        trajectories = rated[0].rated_trajectories
        assert len(trajectories) == 3
        scores = [t.preference_score for t in trajectories]
        assert all(0.0 <= s <= 10.0 for s in scores) and max(scores) > 6.0
        points = [np.stack([t.pos_x, t.pos_y], axis=1) for t in trajectories]
        assert all(p.shape == (21, 2) for p in points)
        for a in range(3):
            for b in range(a + 1, 3):
                assert np.abs(points[a] - points[b]).max() > 0.1, "rated trajectories are distinct"
        # The best-rated one follows the logged future closely.
        best = points[int(np.argmax(scores))]
        logged = np.stack([rated[0].future.pos_x, rated[0].future.pos_y], axis=1)
        assert np.abs(best[:20] - logged).max() < 0.6


def test_training_and_test_splits(training: Split, held_out: Split) -> None:
    for frames in training.frames.values():
        for frame in frames:
            _check_frame_layout(frame, SMALL)
            assert not frame.preference_trajectories
            assert len(frame.future) == 20
    for frames in held_out.frames.values():
        for frame in frames:
            _check_frame_layout(frame, SMALL)
            assert not frame.preference_trajectories
            assert len(frame.future) == 0
    assert training.summary.side_files == []


def test_side_files(val: Split, held_out: Split) -> None:
    (clusters,) = val.summary.side_files
    assert clusters.name == "val_sequence_name_to_scenario_cluster.json"
    content = json.loads(clusters.read_text())
    assert sorted(content) == sorted(val.summary.sequence_ids)
    assert all(
        set(v) == {"scenario_cluster"} and v["scenario_cluster"] in SCENARIO_CLUSTERS
        for v in content.values()
    )
    as_json, as_list = held_out.summary.side_files
    assert as_json.name == "test_sequence_frames_for_submission.json"
    assert as_list.name == "test_sequence_frames_for_submission_as_list.txt"
    last = json.loads(as_json.read_text())
    assert last == {sid: len(frames) - 1 for sid, frames in held_out.frames.items()}
    assert as_list.read_text().splitlines() == [f"{sid}-{index:03d}" for sid, index in last.items()]


# ----------------------------------------------------------------------------------- physics
def _xy(states: object, field: str = "pos") -> np.ndarray:
    return np.stack([getattr(states, f"{field}_x"), getattr(states, f"{field}_y")], axis=1).astype(
        np.float64
    )


@pytest.mark.parametrize("which", ["val", "training"])
def test_consecutive_frames_are_one_rigid_motion(
    which: str, request: pytest.FixtureRequest
) -> None:
    split: Split = request.getfixturevalue(which)
    for frames in split.frames.values():
        for k in range(len(frames) - 10):
            now, later = frames[k], frames[k + 10]  # 1 s apart: 4 steps of the 4 Hz states
            future_now, future_later = _xy(now.future), _xy(later.future)
            past_now, past_later = _xy(now.past), _xy(later.past)
            # The same instants seen from two ego frames: distances must agree.
            np.testing.assert_allclose(
                np.hypot(*(future_now[4:] - future_now[3]).T),
                np.hypot(*future_later[:16].T),
                atol=2e-3,
            )
            np.testing.assert_allclose(
                np.hypot(*(past_later - past_later[11]).T)[:12],
                np.hypot(*past_now[4:].T),
                atol=2e-3,
            )
            assert np.hypot(*past_later[11]) == pytest.approx(np.hypot(*future_now[3]), abs=2e-3)


@pytest.mark.parametrize("which", ["val", "training", "held_out"])
def test_motion_is_physically_plausible(which: str, request: pytest.FixtureRequest) -> None:
    split: Split = request.getfixturevalue(which)
    for frames in split.frames.values():
        for frame in frames:
            position, velocity, accel = (
                _xy(frame.past),
                _xy(frame.past, "vel"),
                _xy(frame.past, "accel"),
            )
            assert np.hypot(*velocity.T).max() < 20.0
            assert np.hypot(*accel.T).max() < 10.0
            # Central differences of the positions match the logged velocities.
            central = (position[2:] - position[:-2]) / 0.5
            np.testing.assert_allclose(central, velocity[1:-1], atol=0.35)
            if len(frame.future):
                steps = np.diff(np.vstack([[0.0, 0.0], _xy(frame.future)]), axis=0)
                assert (np.hypot(*steps.T) / 0.25).max() < 20.0


def _overlap(a: np.ndarray, b: np.ndarray) -> bool:
    """Separating-axis test of two convex quadrilaterals."""
    for polygon in (a, b):
        for i in range(4):
            edge = polygon[(i + 1) % 4] - polygon[i]
            axis = np.array([-edge[1], edge[0]])
            pa, pb = a @ axis, b @ axis
            if pa.max() < pb.min() or pb.max() < pa.min():
                return False
    return True


@pytest.mark.parametrize("spec", SCENARIOS, ids=lambda s: s.name)
def test_scenario_is_drivable_and_collision_free(spec) -> None:
    timeline = Timeline(40)
    scenario = spec.build(np.random.default_rng([3, 4]), timeline)
    ego = scenario.ego
    assert np.abs(ego.steer).max() <= MAX_STEER_RAD
    assert np.abs(np.diff(ego.steer)).max() / DT < np.radians(60.0), "steering too fast"
    assert np.abs(ego.v * ego.yaw_rate).max() < 4.0, "lateral acceleration beyond comfort"
    assert np.abs(ego.a).max() < 9.0
    solid = [p for p in scenario.world.props if p.kind not in ("sign",)]
    agents = scenario.world.agents
    centre = EGO_LENGTH_M / 2 - EGO_REAR_OVERHANG_M  # body centre ahead of the rear axle
    for step in range(0, timeline.steps, 10):
        x, y, heading = ego.pose(step)
        body = rectangle(
            x + centre * np.cos(heading),
            y + centre * np.sin(heading),
            heading,
            EGO_LENGTH_M,
            EGO_WIDTH_M,
        )
        others = [
            (
                f"{a.kind}/{a.role}",
                rectangle(*a.track.pose(step)[:2], a.track.heading[step], a.length, a.width),
            )
            for a in agents
        ]
        others += [
            (p.kind, rectangle(p.x, p.y, p.heading, p.length, p.width))
            for p in solid
            if np.hypot(p.x - x, p.y - y) < 40.0
        ]
        for name, footprint in others:
            near = np.hypot(*(footprint.mean(axis=0) - body.mean(axis=0))) < 20.0
            assert not (near and _overlap(body, footprint)), f"ego hits {name} at step {step}"
        vehicles = [
            o for o, a in zip(others[: len(agents)], agents, strict=True) if a.kind != "pedestrian"
        ]
        for i, (name_a, a) in enumerate(vehicles):
            for name_b, b in vehicles[i + 1 :]:
                near = np.hypot(*(a.mean(axis=0) - b.mean(axis=0))) < 20.0
                assert not (near and _overlap(a, b)), f"{name_a} hits {name_b} at step {step}"


# ----------------------------------------------------------------------------------- labels
@pytest.mark.parametrize("which", ["val", "training"])
def test_intents_agree_with_the_kinematics_of_the_next_3_s(
    which: str, request: pytest.FixtureRequest
) -> None:
    split: Split = request.getfixturevalue(which)
    by_name = {f.name: f for frames in split.frames.values() for f in frames}
    problems = []
    for row in split.truth:
        frame = by_name[row["frame_name"]]
        actions = label_meta_actions(
            frame.past.pos_x, frame.past.pos_y, frame.future.pos_x, frame.future.pos_y
        )
        # The product's validator keeps every ground-truth intent, and the file's meta-actions
        # are the product labeler's.
        problems.append(contradiction(row["intent"], actions))
        assert row["meta_action"] == {
            "longitudinal": actions.longitudinal,
            "lateral": actions.lateral,
        }
    assert [p for p in problems if p] == []


def test_ground_truth_file(val: Split) -> None:
    rows = val.truth
    assert val.summary.ground_truth_path.name == "val_silog_ground_truth.jsonl"
    assert len(rows) == val.summary.frame_count == 4 * 30
    assert [(r["sequence_id"], r["frame_index"]) for r in rows] == sorted(
        (r["sequence_id"], r["frame_index"]) for r in rows
    )
    counts = Counter(r["intent"] for r in rows)
    assert {k: v for k, v in val.summary.intent_counts.items() if v} == dict(counts)
    for row in rows:
        assert row["frame_name"] == f"{row['sequence_id']}-{row['frame_index']:03d}"
        assert row["intent"] in INTENTS and row["intent_index"] == INTENT_INDEX[row["intent"]]
        assert set(row["cot"]) == {"perceive", "predict", "judge", "plan"}
        assert row["cot_text"] == (
            f"Perceive: {row['cot']['perceive']} Predict: {row['cot']['predict']} "
            f"Judge: {row['cot']['judge']} Plan: {row['cot']['plan']} "
            f"<INTENT>{row['intent']}</INTENT>"
        )
        assert row["vqa"] and all(
            q["category"] in VQA_CATEGORIES and q["question"] and q["answer"] for q in row["vqa"]
        )
        assert row["scenario"] in {s.name for s in SCENARIOS}
        assert row["counterfactual"] is None  # 4 sequences: too few for a pair (the 4th and 5th)
        scene = row["scene"]
        for key in ("traffic_light", "n_pedestrians", "lead_vehicle", "obstacle"):
            assert key in scene


def test_scene_facts_match_the_scenario(val: Split, training: Split) -> None:
    routes = {
        f.name: f.intent for split in (val, training) for fs in split.frames.values() for f in fs
    }
    for row in val.truth + training.truth:
        scene = row["scene"]
        assert scene["route"] == routes[row["frame_name"]].name
        if row["intent"] in ("turning_left", "u_turn"):
            assert scene["route"] == "GO_LEFT"
        if row["intent"] == "turning_right":
            assert scene["route"] == "GO_RIGHT"
        if row["intent"] == "following":
            assert scene["lead_vehicle"] is not None
        if row["intent"] == "yielding" and row["scenario"] == "ped_yield":
            assert scene["n_pedestrians"] >= 1
        if row["intent"] == "avoiding_obstacle":
            assert scene["obstacle"] is not None or row["frame_index"] > 0
        light = scene["traffic_light"]
        if light is not None:
            assert light["state"] in ("red", "yellow", "green")


# ----------------------------------------------------------------------------------- coverage
def test_all_intents_covered_and_long_tail_rarer(tmp_path: Path) -> None:
    summary = generate_wod_split(
        SynthConfig(
            tmp_path,
            "training",
            sequences=40,
            shards=1,
            image_size=(32, 36),
            frames_per_sequence=20,
            counterfactual_share=0.0,  # the ordinary deck (tests/test_counterfactual.py: pairs)
        )
    )
    counts = summary.intent_counts
    assert set(counts) == set(INTENTS)
    assert [i for i in INTENTS if counts[i] == 0] == []
    rows = [json.loads(line) for line in summary.ground_truth_path.read_text().splitlines()]
    per_sequence = Counter(r["scenario"] for r in rows if r["frame_index"] == 0)
    weights = {s.name: s.weight for s in SCENARIOS}
    assert set(per_sequence) == set(weights), "every scenario is played"
    for spec in SCENARIOS:
        played = {r["intent"] for r in rows if r["scenario"] == spec.name}
        missing = set(spec.key_intents) - played
        assert not missing, f"{spec.name} never shows {missing}"
    rare = [per_sequence[n] for n, w in weights.items() if w == 1]
    common = [per_sequence[n] for n, w in weights.items() if w == 3]
    assert max(rare) < min(common)
    tail = [counts[i] for i in LONG_TAIL_INTENTS]
    head = [counts[i] for i in INTENTS if i not in LONG_TAIL_INTENTS]
    assert np.mean(tail) < np.mean(head)


# ----------------------------------------------------------------------------------- visibility
def _front_image(scenario_name: str, frame: int, world_edit=None, size=(160, 178)) -> np.ndarray:
    spec = next(s for s in SCENARIOS if s.name == scenario_name)
    timeline = Timeline(20)
    scenario = spec.build(np.random.default_rng([7, 1]), timeline)
    world = scenario.world if world_edit is None else world_edit(scenario.world)
    front = camera_rig(size, np.random.default_rng(0))[0]
    step = timeline.frame_step(frame)
    x, y, heading = scenario.ego.pose(step)
    view = FrameView(
        frame_faces(world, static_faces(world), step, 0.1 * frame, x, y, 160.0), x, y, heading
    )
    buffer = io.BytesIO()
    render(view, front, sky_background(front, world.palette)).save(buffer, "JPEG", quality=87)
    return np.asarray(Image.open(buffer).convert("RGB")).astype(int)


def _red_lamp_pixels(image: np.ndarray) -> int:
    upper = image[: image.shape[0] // 2]  # the lamp hangs above the horizon; tail lights do not
    r, g, b = upper[..., 0], upper[..., 1], upper[..., 2]
    return int(np.sum((r > 160) & (r - g > 90) & (r - b > 90)))


def test_red_light_is_visible_in_the_front_camera() -> None:
    red = _front_image("red_light_wait", 0)
    assert _red_lamp_pixels(red) >= 3

    def all_green(world):
        lights = tuple(
            dataclasses.replace(light, schedule=((-100.0, "green"),)) for light in world.lights
        )
        return dataclasses.replace(world, lights=lights)

    assert _red_lamp_pixels(_front_image("red_light_wait", 0, all_green)) == 0


def test_yield_pedestrian_is_visible_in_the_front_camera() -> None:
    def no_crossing(world):
        agents = tuple(a for a in world.agents if a.role != "crossing")
        return dataclasses.replace(world, agents=agents)

    with_person = _front_image("ped_yield", 15)
    without = _front_image("ped_yield", 15, no_crossing)
    changed = np.abs(with_person - without).sum(axis=2) > 60
    assert changed.sum() >= 30


def test_obstacle_is_visible_in_the_front_camera() -> None:
    def no_debris(world):
        return dataclasses.replace(world, props=tuple(p for p in world.props if p.kind != "debris"))

    changed = np.abs(_front_image("avoid_debris", 15) - _front_image("avoid_debris", 15, no_debris))
    assert (changed.sum(axis=2) > 60).sum() >= 15


# ----------------------------------------------------------------------------------- determinism
def test_same_seed_same_bytes_other_seed_other_bytes(tmp_path: Path) -> None:
    def run(folder: str, seed: int) -> dict[str, bytes]:
        out = tmp_path / folder
        seen: list[tuple[int, int]] = []
        generate_wod_split(
            SynthConfig(
                out, "val", sequences=2, seed=seed, image_size=(48, 54), frames_per_sequence=12
            ),
            progress=lambda done, total: seen.append((done, total)),
        )
        assert seen == [(i, 24) for i in range(1, 25)]
        return {p.name: p.read_bytes() for p in sorted(out.iterdir())}

    first, second, other = run("a", 11), run("b", 11), run("c", 12)
    assert first == second
    shards = [name for name in first if ".tfrecord-" in name]
    assert len(shards) == 2 and all(first[n] != other[n] for n in shards)


def test_scenario_registry() -> None:
    names = [spec.name for spec in SCENARIOS]
    assert len(set(names)) == len(names)
    for spec in SCENARIOS:
        assert spec.cluster in SCENARIO_CLUSTERS and set(spec.key_intents) <= set(INTENTS)
        long_tail = set(spec.key_intents) & LONG_TAIL_INTENTS
        assert (spec.weight == 1) == bool(long_tail), spec.name
    assert {i for s in SCENARIOS for i in s.key_intents} == set(INTENTS)


def test_sensor_noise_makes_jpegs_larger_and_stays_deterministic(tmp_path: Path) -> None:
    def front_bytes(out: Path, noise: float) -> list[bytes]:
        summary = generate_wod_split(
            SynthConfig(
                out_dir=out,
                split="training",
                sequences=1,
                frames_per_sequence=3,
                sensor_noise=noise,
            )
        )
        frames = [decode_frame(p) for s in summary.shard_paths for p in iter_payloads(s)]
        return [
            i.jpeg
            for f in sorted(frames, key=lambda f: f.name)
            for i in f.images
            if i.name == CameraName.FRONT
        ]

    clean = front_bytes(tmp_path / "clean", 0.0)
    noisy = front_bytes(tmp_path / "noisy", 8.0)
    assert all(len(n) > 1.5 * len(c) for n, c in zip(noisy, clean, strict=True))
    assert len(set(noisy)) == len(noisy)  # the noise moves from frame to frame
    assert front_bytes(tmp_path / "again", 8.0) == noisy
    with pytest.raises(ValueError, match="sensor_noise"):
        SynthConfig(out_dir=tmp_path, split="val", sensor_noise=-1.0)
