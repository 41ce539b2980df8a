"""Orchestration: one split of synthetic WOD-E2E shards, ground truth and side files.

Sequences are produced one at a time (simulate the whole timeline, then render and encode frame
by frame straight into the shard spools), so memory does not grow with the split. Every random
choice comes from generators seeded by (seed, split, purpose, sequence), so a configuration
always yields the same bytes. The two sequences of a counterfactual group draw their scene,
rig, noise and texts from one generator seeded by (seed, split, purpose, group), so they are the
same scene; only their sequence ids come from their own sequence seeds.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import numpy as np

from silog.annotate.meta_actions import WINDOW_STEPS, label_meta_actions
from silog.converters.wod.codec import encode_frame
from silog.converters.wod.frame import CameraImage, WodFrame
from silog.converters.wod.splits import SPLITS, shard_name
from silog.logformat.clips import CLIP_PERIOD_FRAMES
from silog.logformat.frames import frame_name
from silog.logformat.taxonomy import INTENT_INDEX, INTENTS
from silog.logformat.trajectory import TrajectoryStates
from silog.synth.annotations import chain_of_thought, cot_text, vqa
from silog.synth.cameras import MIN_IMAGE_SIDE, camera_rig
from silog.synth.deck import DEFAULT_COUNTERFACTUAL_SHARE, Card, scenario_deck, split_cards
from silog.synth.facts import FactFinder
from silog.synth.ground_truth import GroundTruthWriter, write_side_files
from silog.synth.intents import frame_intent
from silog.synth.kinematics import STEPS_PER_STATE, EgoStates, Timeline, ego_states
from silog.synth.meshes import frame_faces, static_faces
from silog.synth.noise import SensorNoise
from silog.synth.preferences import placeholders, rated
from silog.synth.render import FrameView, encode_jpeg, render, sky_background
from silog.synth.scenarios import Scenario
from silog.synth.scenarios.counterfactual import build_variant
from silog.synth.shards import ShardSpool

DEFAULT_IMAGE_SIZE = (160, 178)  # portrait, like the real 972 x 1079 front camera
MAX_IMAGE_SIDE = 4096
MAX_FRAMES = 999  # frame names carry a 3-digit index
RENDER_RADIUS_M = 160.0
RATED_POSITION = 0.67  # the real rated frame sits at index ~148 of ~220

_SPLIT_CODE = {split: code for code, split in enumerate(SPLITS)}
_DECK, _SEQUENCE, _SHARDS, _FAMILIES, _GROUP = 0, 1, 2, 3, 4
# A sequence this short has no decision clips: its group still plays, labelled "decision": false.
MIN_DECISION_FRAMES = 40


@dataclass(frozen=True)
class SynthConfig:
    out_dir: Path
    split: str  # "training" | "val" | "test"
    sequences: int = 4
    seed: int = 0
    shards: int = 2
    image_size: tuple[int, int] = DEFAULT_IMAGE_SIZE  # of the FRONT camera, (width, height)
    frames_per_sequence: int = 60  # 6 s at 10 Hz
    sensor_noise: float = 0.0  # sigma in 8-bit levels; ~12 gives real WOD-E2E JPEG sizes
    # Fraction of the sequences in counterfactual groups (0: none, the ordinary deck alone).
    counterfactual_share: float = DEFAULT_COUNTERFACTUAL_SHARE

    def __post_init__(self) -> None:
        object.__setattr__(self, "out_dir", Path(self.out_dir))
        if self.split not in SPLITS:
            raise ValueError(f"unknown split {self.split!r}; expected one of {', '.join(SPLITS)}")
        for name in ("sequences", "shards", "frames_per_sequence", "seed"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool):
                raise ValueError(f"{name} must be an integer, got {value!r}")
        if not 0.0 <= self.sensor_noise <= 64.0:
            raise ValueError(f"sensor_noise must be between 0 and 64, got {self.sensor_noise}")
        share = self.counterfactual_share
        if isinstance(share, bool) or not isinstance(share, int | float) or not 0 <= share <= 1:
            raise ValueError(f"counterfactual_share must be between 0 and 1, got {share!r}")
        if self.sequences < 1:
            raise ValueError(f"sequences must be at least 1, got {self.sequences}")
        if not 1 <= self.shards <= 99999:
            raise ValueError(f"shards must be between 1 and 99999, got {self.shards}")
        if not 1 <= self.frames_per_sequence <= MAX_FRAMES:
            raise ValueError(
                f"frames_per_sequence must be between 1 and {MAX_FRAMES}, "
                f"got {self.frames_per_sequence}"
            )
        size = tuple(self.image_size)
        if len(size) != 2 or not all(isinstance(v, int) and not isinstance(v, bool) for v in size):
            raise ValueError(
                f"image_size must be (width, height) in pixels, got {self.image_size!r}"
            )
        if min(size) < MIN_IMAGE_SIDE or max(size) > MAX_IMAGE_SIDE:
            raise ValueError(
                f"image_size {size[0]}x{size[1]} is out of range: each side must be between "
                f"{MIN_IMAGE_SIDE} and {MAX_IMAGE_SIDE} pixels"
            )
        object.__setattr__(self, "image_size", size)


@dataclass(frozen=True)
class SynthSummary:
    shard_paths: list[Path]
    ground_truth_path: Path
    side_files: list[Path]
    sequence_ids: list[str]
    frame_count: int
    intent_counts: dict[str, int] = field(default_factory=dict)  # frames per ground-truth intent
    counterfactual_groups: int = 0  # pairs of sequences (2 sequences each)


def generate_wod_split(
    config: SynthConfig, progress: Callable[[int, int], None] | None = None
) -> SynthSummary:
    config.out_dir.mkdir(parents=True, exist_ok=True)
    seed = config.seed & 0xFFFF_FFFF_FFFF_FFFF
    code = _SPLIT_CODE[config.split]
    deck = scenario_deck(np.random.default_rng([seed, code, _DECK]))
    cards = split_cards(
        config.sequences,
        float(config.counterfactual_share),
        deck,
        np.random.default_rng([seed, code, _FAMILIES]),
    )
    shard_paths = [
        config.out_dir / shard_name(config.split, i, config.shards) for i in range(config.shards)
    ]
    spool = ShardSpool(shard_paths, np.random.default_rng([seed, code, _SHARDS]))
    truth = GroundTruthWriter(config.out_dir / f"{config.split}_silog_ground_truth.jsonl")
    total = config.sequences * config.frames_per_sequence
    counts = dict.fromkeys(INTENTS, 0)
    sequence_ids: list[str] = []
    clusters: dict[str, str] = {}
    group_ids: dict[int, str] = {}
    done = 0
    try:
        for index, card in enumerate(cards):
            rng = np.random.default_rng([seed, code, _SEQUENCE, index])
            sequence_id = rng.bytes(16).hex()
            while sequence_id in clusters:
                sequence_id = rng.bytes(16).hex()
            build, group = _card_scene(card, seed, code, group_ids)
            if group is not None:
                rng = np.random.default_rng([seed, code, _GROUP, card.group, 1])
            records = []
            for record, payload in _sequence_frames(config, build, sequence_id, rng, group):
                spool.append(payload)
                records.append(record)
                counts[str(record["intent"])] += 1
                done += 1
                if progress is not None:
                    progress(done, total)
            truth.add_sequence(sequence_id, records)
            sequence_ids.append(sequence_id)
            clusters[sequence_id] = card.cluster
        shards = spool.finish()
        ground_truth = truth.finish()
    except BaseException:
        spool.discard()
        truth.discard()
        raise
    frames = dict.fromkeys(sequence_ids, config.frames_per_sequence)
    side_files = write_side_files(config.out_dir, config.split, frames, clusters)
    return SynthSummary(
        shards, ground_truth, side_files, sequence_ids, done, counts, len(group_ids)
    )


SceneBuild = Callable[[np.random.Generator, Timeline], Scenario]


def _card_scene(
    card: Card, seed: int, code: int, group_ids: dict[int, str]
) -> tuple[SceneBuild, dict[str, object] | None]:
    """How a card's scene is built, and (for a group variant) its counterfactual record."""
    if card.family is None:
        assert card.spec is not None
        return card.spec.build, None
    family = card.family
    if card.group not in group_ids:
        id_rng = np.random.default_rng([seed, code, _GROUP, card.group, 0])
        group_id = f"{family.name}-{id_rng.bytes(4).hex()}"
        while group_id in group_ids.values():
            group_id = f"{family.name}-{id_rng.bytes(4).hex()}"
        group_ids[card.group] = group_id
    group = {
        "group": group_ids[card.group],
        "family": family.name,
        "variant": family.variant(card.cue),
    }
    return partial(build_variant, family, card.cue), group


def decision_frames(decision_time: float | None, frames: int) -> frozenset[int]:
    """The clip anchors (frame indices on the 2 Hz grid) in [t_d - 0.5 s, t_d]; none for a
    sequence shorter than MIN_DECISION_FRAMES or a scene without a decision time."""
    if decision_time is None or frames < MIN_DECISION_FRAMES:
        return frozenset()
    last = round(decision_time * 10)
    anchors = range(last - CLIP_PERIOD_FRAMES, last + 1)
    return frozenset(k for k in anchors if 0 <= k < frames and k % CLIP_PERIOD_FRAMES == 0)


def _sequence_frames(
    config: SynthConfig,
    build: SceneBuild,
    sequence_id: str,
    rng: np.random.Generator,
    group: dict[str, object] | None = None,
) -> Iterator[tuple[dict[str, object], bytes]]:
    """Simulate one sequence, then yield (ground-truth record, encoded frame) frame by frame."""
    scene_rng, rig_rng, text_rng, rater_rng, noise_rng = rng.spawn(5)
    noise = SensorNoise(config.sensor_noise, noise_rng)
    timeline = Timeline(config.frames_per_sequence)
    scenario = build(scene_rng, timeline)
    decisions = decision_frames(scenario.decision_time, config.frames_per_sequence)
    world, ego = scenario.world, scenario.ego
    rig = camera_rig(config.image_size, rig_rng)
    calibrations = [camera.calibration for camera in rig]
    backgrounds = [sky_background(camera, world.palette) for camera in rig]
    finder = FactFinder(world, rig[0])
    statics = static_faces(world)
    frames = config.frames_per_sequence
    rated_index = int(
        np.clip(round(RATED_POSITION * (frames - 1)) + rater_rng.integers(-2, 3), 0, frames - 1)
    )
    window = WINDOW_STEPS * STEPS_PER_STATE
    for k in range(frames):
        step = timeline.frame_step(k)
        t = 0.1 * k
        states = ego_states(ego, step)
        future32 = states.future_xy.astype(np.float32)
        past = _past_states(states)
        # The product's labeler on exactly the values written, so the ground truth can never
        # contradict what the annotation pipeline measures.
        motion = label_meta_actions(past.pos_x, past.pos_y, future32[:, 0], future32[:, 1])
        peak_decel = -float(np.min(ego.a[step : step + window + 1])) if ego.v[step] >= 0 else 0.0
        route = scenario.route_at(t)
        facts = finder.at(ego, step, t, route.name)
        intent = frame_intent(
            motion, scenario.tags_between(t, t + 3.0), facts.lead_close, peak_decel
        )
        ex, ey, eh = ego.pose(step)
        view = FrameView(frame_faces(world, statics, step, t, ex, ey, RENDER_RADIUS_M), ex, ey, eh)
        images = [
            CameraImage(camera.name, encode_jpeg(noise.apply(render(view, camera, background))))
            for camera, background in zip(rig, backgrounds, strict=True)
        ]
        future = TrajectoryStates() if config.split == "test" else _future_states(future32)
        preferences: list[TrajectoryStates] = []
        if config.split == "val":
            preferences = rated(states.rated_xy, rater_rng) if k == rated_index else placeholders()
        name = frame_name(sequence_id, k)
        frame = WodFrame(name, images, calibrations, past, future, route, preferences)
        cot = chain_of_thought(facts, intent, scenario.setting)
        record = {
            "frame_name": name,
            "sequence_id": sequence_id,
            "frame_index": k,
            "intent": intent,
            "intent_index": INTENT_INDEX[intent],
            "cot": cot,
            "cot_text": cot_text(cot, intent),
            "vqa": vqa(facts, intent, text_rng),
            "scenario": scenario.name,
            "scene": facts.to_json(),
            "meta_action": {"longitudinal": motion.longitudinal, "lateral": motion.lateral},
            "counterfactual": None if group is None else {**group, "decision": k in decisions},
        }
        yield record, encode_frame(frame)


def _past_states(states: EgoStates) -> TrajectoryStates:
    return TrajectoryStates(
        pos_x=states.past_xy[:, 0],
        pos_y=states.past_xy[:, 1],
        vel_x=states.past_velocity[:, 0],
        vel_y=states.past_velocity[:, 1],
        accel_x=states.past_acceleration[:, 0],
        accel_y=states.past_acceleration[:, 1],
    )


def _future_states(future: np.ndarray) -> TrajectoryStates:
    """Positions only, as released: the world is flat, so z is the ground's 0."""
    return TrajectoryStates(pos_x=future[:, 0], pos_y=future[:, 1], pos_z=np.zeros(len(future)))
