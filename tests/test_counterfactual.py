"""Counterfactual pairs in `silog synth wod`: two variants of one scene that share the ego's past
up to a decision and whose correct futures differ only by a cue the front camera shows; through
the import annotator into the logs and the index."""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import re
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from PIL import Image
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

import silog.synth.generate as generate
from silog.annotate.imported import LabelFileError, load_label_file
from silog.annotate.intents import contradiction
from silog.annotate.meta_actions import label_meta_actions
from silog.cli.synth import DEFAULT_COUNTERFACTUAL_SHARE as CLI_SHARE
from silog.converters.wod.codec import decode_frame
from silog.converters.wod.frame import CameraName, WodFrame
from silog.converters.wod.tfrecord import iter_payloads
from silog.log_reader import iter_raw_messages, read_summary
from silog.logformat import topics
from silog.logformat.log_writer import LogWriter
from silog.queries.build import build_index
from silog.queries.engine import IndexQuery
from silog.schema_decoder import SchemaDecoder
from silog.synth import SynthConfig, generate_wod_split
from silog.synth.deck import DEFAULT_COUNTERFACTUAL_SHARE, Card, scenario_deck, split_cards
from silog.synth.kinematics import DT, MAX_STEER_RAD, Timeline
from silog.synth.scenarios.counterfactual import FAMILIES, build_variant
from silog.synth.world import EGO_LENGTH_M, EGO_REAR_OVERHANG_M, EGO_WIDTH_M, rectangle
from tests.readback import read_log
from tests.test_synth import _overlap

SILOG = [sys.executable, "-m", "silog"]
FAMILY = {f.name: f for f in FAMILIES}
PLANNER_SIZE = (80, 88)  # width, height of the planner's camera input
BLOB_LEVEL = 40  # an 8-bit level difference that is a real difference, not JPEG ringing
STATE_FIELDS = ("pos_x", "pos_y", "vel_x", "vel_y", "accel_x", "accel_y")


@dataclasses.dataclass
class Pairs:
    root: Path
    truth: list[dict]
    frames: dict[str, WodFrame]  # by frame name
    sequence_ids: list[str]  # in generation order
    # group -> variant -> frame index -> ground-truth record
    groups: dict[str, dict[str, dict[int, dict]]]


@pytest.fixture(scope="module")
def pairs(tmp_path_factory: pytest.TempPathFactory) -> Pairs:
    """Five groups (one per family: the first five are a permutation) of 40 frames at the
    default image size, all sequences in pairs."""
    root = tmp_path_factory.mktemp("counterfactual")
    summary = generate_wod_split(
        SynthConfig(
            root / "wod",
            "training",
            sequences=10,
            seed=3,
            shards=1,
            frames_per_sequence=40,
            counterfactual_share=1.0,
        )
    )
    truth = [json.loads(line) for line in summary.ground_truth_path.read_text().splitlines()]
    frames = {}
    for path in summary.shard_paths:
        for payload in iter_payloads(path):
            frame = decode_frame(payload)
            frames[frame.name] = frame
    groups: dict[str, dict[str, dict[int, dict]]] = defaultdict(lambda: defaultdict(dict))
    for row in truth:
        if row["counterfactual"] is not None:
            cf = row["counterfactual"]
            groups[cf["group"]][cf["variant"]][row["frame_index"]] = row
    assert summary.counterfactual_groups == len(groups) == 5
    return Pairs(root, truth, frames, summary.sequence_ids, groups)


def _variants(pairs: Pairs, group: str) -> tuple[str, dict[int, dict], dict[int, dict]]:
    """(family, cue variant's rows, other variant's rows)."""
    family = FAMILY[group.rsplit("-", 1)[0]]
    variants = pairs.groups[group]
    return family.name, variants[family.variants[0]], variants[family.variants[1]]


def _decision_frames(rows: dict[int, dict]) -> list[int]:
    return sorted(k for k, row in rows.items() if row["counterfactual"]["decision"])


# ----------------------------------------------------------------------------------- layout
def test_every_family_comes_as_consecutive_pairs(pairs: Pairs) -> None:
    assert sorted(g.rsplit("-", 1)[0] for g in pairs.groups) == sorted(FAMILY)
    by_sequence: dict[str, set[tuple[str, str]]] = defaultdict(set)
    for row in pairs.truth:
        assert "counterfactual" in row
        cf = row["counterfactual"]
        assert set(cf) == {"group", "family", "variant", "decision"}
        assert re.fullmatch(rf"{cf['family']}-[0-9a-f]{{8}}", cf["group"])
        assert isinstance(cf["decision"], bool)
        assert cf["variant"] in FAMILY[cf["family"]].variants
        assert row["scenario"] == f"{cf['family']}/{cf['variant']}"
        by_sequence[row["sequence_id"]].add((cf["group"], cf["variant"]))
    order = [next(iter(by_sequence[s])) for s in pairs.sequence_ids]
    assert all(len(v) == 1 for v in by_sequence.values())
    for first, second in zip(order[::2], order[1::2], strict=True):
        family = FAMILY[first[0].rsplit("-", 1)[0]]
        assert first[0] == second[0], "a group's sequences are consecutive"
        assert (first[1], second[1]) == family.variants
    for group in pairs.groups:
        _, cue, other = _variants(pairs, group)
        decisions = _decision_frames(cue)
        assert decisions == _decision_frames(other)
        # The 2 Hz anchors in [t_d - 0.5 s, t_d], t_d 2 to 3 s in.
        assert len(decisions) == 2 and decisions[1] - decisions[0] == 5
        assert decisions[1] in (20, 25, 30)


def test_split_layout_share_and_coverage() -> None:
    assert CLI_SHARE == DEFAULT_COUNTERFACTUAL_SHARE
    deck = scenario_deck(np.random.default_rng([0, 0, 0]))

    def cards(n: int, share: float = DEFAULT_COUNTERFACTUAL_SHARE) -> list[Card]:
        return split_cards(n, share, deck, np.random.default_rng([0, 0, 3]))

    full = cards(160)
    grouped = [c for c in full if c.family is not None]
    assert len(grouped) == 2 * 32  # 40 %
    for n in range(1, 60):
        some = cards(n)
        assert some[: n - 1] == full[: n - 1], "a longer split only adds sequences"
        index = 0
        while index < n:  # never half a group: both variants, consecutive, cue first
            card = some[index]
            if card.family is not None:
                assert some[index + 1] == dataclasses.replace(card, cue=False) and card.cue
                index += 2
            else:
                index += 1
        if n >= 30:
            assert {c.family.name for c in some if c.family} == set(FAMILY)
    assert [c.spec for c in cards(50, 0.0)] == [deck[i % len(deck)] for i in range(50)]
    everything = cards(7, 1.0)
    assert all(c.family for c in everything[:6]) and everything[6].family is None


# ----------------------------------------------------------------------------------- kinematics
def _states(frame: WodFrame) -> bytes:
    return b"".join(np.asarray(getattr(frame.past, f), np.float32).tobytes() for f in STATE_FIELDS)


def test_pasts_identical_futures_and_intents_differ(pairs: Pairs) -> None:
    for group in pairs.groups:
        name, cue, other = _variants(pairs, group)
        family = FAMILY[name]
        decisions = _decision_frames(cue)
        for k in range(decisions[-1] + 1):  # the whole history up to t_d, not only the clips
            a, b = pairs.frames[cue[k]["frame_name"]], pairs.frames[other[k]["frame_name"]]
            assert _states(a) == _states(b), f"{group} frame {k}: pasts differ"
            assert a.intent == b.intent
        for k in decisions:
            a, b = pairs.frames[cue[k]["frame_name"]], pairs.frames[other[k]["frame_name"]]
            gap = np.hypot(a.future.pos_x - b.future.pos_x, a.future.pos_y - b.future.pos_y)
            assert len(gap) == 20 and gap.mean() >= 2.0, f"{group} frame {k}: {gap.mean():.2f} m"
            intents = cue[k]["intent"], other[k]["intent"]
            assert intents[0] != intents[1]
            assert intents[0] in family.decision_intents[0], (group, k, intents)
            assert intents[1] in family.decision_intents[1], (group, k, intents)


def test_intents_agree_with_the_kinematics(pairs: Pairs) -> None:
    for row in pairs.truth:
        frame = pairs.frames[row["frame_name"]]
        actions = label_meta_actions(
            frame.past.pos_x, frame.past.pos_y, frame.future.pos_x, frame.future.pos_y
        )
        assert contradiction(row["intent"], actions) is None, (row["scenario"], row["intent"])


@pytest.mark.parametrize("family", FAMILIES, ids=lambda f: f.name)
def test_variants_are_drivable_and_collision_free(family) -> None:
    timeline = Timeline(60)
    centre = EGO_LENGTH_M / 2 - EGO_REAR_OVERHANG_M
    for seed in range(3):
        for cue in (True, False):
            scenario = build_variant(family, cue, np.random.default_rng([seed, 8]), timeline)
            ego = scenario.ego
            assert np.abs(ego.steer).max() <= MAX_STEER_RAD
            assert np.abs(np.diff(ego.steer)).max() / DT < np.radians(60.0)
            assert np.abs(ego.v * ego.yaw_rate).max() < 4.0 and np.abs(ego.a).max() < 9.0
            for step in range(0, timeline.steps, 8):
                x, y, heading = ego.pose(step)
                body = rectangle(
                    x + centre * np.cos(heading),
                    y + centre * np.sin(heading),
                    heading,
                    EGO_LENGTH_M,
                    EGO_WIDTH_M,
                )
                for agent in scenario.world.agents:
                    footprint = rectangle(
                        *agent.track.pose(step)[:2],
                        agent.track.heading[step],
                        agent.length,
                        agent.width,
                    )
                    assert not _overlap(body, footprint), f"{agent.role} hit at {step}"


# ----------------------------------------------------------------------------------- the cue
def _planner_view(jpeg: bytes) -> np.ndarray:
    """Decoded and downscaled the way the planner feeds its cameras (draft decode, bilinear
    resize of the centred crop of the target's aspect)."""
    width, height = PLANNER_SIZE
    with Image.open(io.BytesIO(jpeg)) as image:
        image.draft("RGB", (width, height))
        rgb = image.convert("RGB")
    w, h = rgb.size
    kept = w * height / width
    box = (0, round((h - kept) / 2), w, round((h + kept) / 2))
    return np.asarray(rgb.resize((width, height), Image.Resampling.BILINEAR, box=box), dtype=int)


def _largest_blob(a: np.ndarray, b: np.ndarray) -> tuple[int, int]:
    """(width, height) of the bounding box of the largest 8-connected region where the two
    images differ by more than BLOB_LEVEL (largest by its smaller side, then by area)."""
    mask = np.abs(a - b).max(axis=2) > BLOB_LEVEL
    seen = np.zeros_like(mask)
    best = (0, 0, 0)
    rows, cols = mask.shape
    for y0, x0 in zip(*np.nonzero(mask), strict=True):
        if seen[y0, x0]:
            continue
        seen[y0, x0] = True
        stack, ys, xs = [(y0, x0)], [], []
        while stack:
            y, x = stack.pop()
            ys.append(y)
            xs.append(x)
            for yy in range(max(y - 1, 0), min(y + 2, rows)):
                for xx in range(max(x - 1, 0), min(x + 2, cols)):
                    if mask[yy, xx] and not seen[yy, xx]:
                        seen[yy, xx] = True
                        stack.append((yy, xx))
        width, height = max(xs) - min(xs) + 1, max(ys) - min(ys) + 1
        best = max(best, (min(width, height), len(ys), width * 1000 + height))
    return (best[2] // 1000, best[2] % 1000) if best[0] else (0, 0)


def test_cue_shows_at_the_planners_resolution(pairs: Pairs) -> None:
    """At every decision clip the variants' front images differ over at least 4 x 4 pixels at
    80 x 88, and over 2 x 2 already 1 s earlier (the planner's oldest stacked clip)."""

    def front(row: dict) -> np.ndarray:
        frame = pairs.frames[row["frame_name"]]
        return _planner_view(next(i.jpeg for i in frame.images if i.name == CameraName.FRONT))

    sizes = {}
    for group in pairs.groups:
        name, cue, other = _variants(pairs, group)
        for k in _decision_frames(cue):
            now = _largest_blob(front(cue[k]), front(other[k]))
            before = _largest_blob(front(cue[k - 10]), front(other[k - 10]))
            sizes[name, k] = (now, before)
            assert min(now) >= 4, f"{name} frame {k}: cue blob {now}"
            assert min(before) >= 2, f"{name} frame {k - 10}: cue blob {before}"
    assert {n for n, _ in sizes} == set(FAMILY)


# ----------------------------------------------------------------------------------- share 0
def test_share_zero_is_the_ordinary_deck_and_groups_are_deterministic(
    tmp_path: Path, monkeypatch
) -> None:
    def run(folder: str, share: float) -> dict[str, str]:
        out = tmp_path / folder
        generate_wod_split(
            SynthConfig(
                out,
                "val",
                sequences=6,
                image_size=(32, 36),
                frames_per_sequence=12,
                seed=4,
                counterfactual_share=share,
            )
        )
        return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in out.iterdir()}

    zero = run("zero", 0.0)
    default = run("default", DEFAULT_COUNTERFACTUAL_SHARE)
    # Groups switched off by construction: every sequence plays the ordinary deck's card.
    monkeypatch.setattr(
        generate,
        "split_cards",
        lambda n, _share, deck, _rng: [Card(spec=deck[i % len(deck)]) for i in range(n)],
    )
    assert run("off", DEFAULT_COUNTERFACTUAL_SHARE) == zero
    assert default != zero  # 6 sequences: sequences 3 and 4 are a pair
    monkeypatch.undo()
    assert run("again", DEFAULT_COUNTERFACTUAL_SHARE) == default  # deterministic for a seed
    rows = (tmp_path / "zero" / "val_silog_ground_truth.jsonl").read_text().splitlines()
    assert all(json.loads(r)["counterfactual"] is None for r in rows)


def test_short_sequences_have_no_decision_clips(tmp_path: Path) -> None:
    summary = generate_wod_split(
        SynthConfig(
            tmp_path,
            "test",
            sequences=3,
            image_size=(32, 36),
            frames_per_sequence=39,
            counterfactual_share=1.0,
        )
    )
    rows = [json.loads(r) for r in summary.ground_truth_path.read_text().splitlines()]
    assert sum(r["counterfactual"] is not None for r in rows) == 2 * 39
    assert not any(r["counterfactual"] and r["counterfactual"]["decision"] for r in rows)


# ----------------------------------------------------------------------------------- logs
def _silog(*args: object) -> subprocess.CompletedProcess[str]:
    result = subprocess.run([*SILOG, *map(str, args)], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    return result


@dataclasses.dataclass
class Logs:
    rules: Path  # converted with the default annotator
    imported: Path  # converted with --annotator import --labels <ground truth>
    relabelled: Path  # the rules logs relabelled by silog annotate --annotator import


@pytest.fixture(scope="module")
def logs(pairs: Pairs, tmp_path_factory: pytest.TempPathFactory) -> Logs:
    root = tmp_path_factory.mktemp("logs")
    wod, labels = pairs.root / "wod", pairs.root / "wod" / "training_silog_ground_truth.jsonl"
    found = Logs(root / "rules", root / "imported", root / "relabelled")
    _silog("convert", "wod", wod, "--out", found.rules, "--cameras", "front")
    _silog(
        "convert", "wod", wod, "--out", found.imported, "--cameras", "front",
        "--annotator", "import", "--labels", labels,
    )  # fmt: skip
    _silog(
        "annotate", found.rules, "--out", found.relabelled, "--annotator", "import",
        "--labels", labels,
    )  # fmt: skip
    return found


def test_pairs_reach_the_logs(pairs: Pairs, logs: Logs) -> None:
    truth = {r["frame_name"]: r["counterfactual"] for r in pairs.truth}
    for folder in (logs.imported, logs.relabelled):
        decision_clips = 0
        for log in sorted(folder.glob("*.mcap")):
            for _, label in read_log(log)[topics.LABEL_CLIP]:
                expected = truth[label.frame_name]
                assert label.counterfactual_group == expected["group"]
                assert label.counterfactual_variant == expected["variant"]
                assert label.counterfactual_decision == expected["decision"]
                decision_clips += label.counterfactual_decision
        assert decision_clips == 2 * 2 * len(pairs.groups)
    for log in sorted(logs.rules.glob("*.mcap")):  # other annotators leave them empty
        for _, label in read_log(log)[topics.LABEL_CLIP]:
            assert (label.counterfactual_group, label.counterfactual_variant) == ("", "")
            assert label.counterfactual_decision is False


def test_pairs_reach_the_index(pairs: Pairs, logs: Logs, tmp_path: Path) -> None:
    index = tmp_path / "index"
    _silog("index", "build", logs.imported, "--index", index)
    decision_clips = 2 * 2 * len(pairs.groups)
    count = _silog("query", "counterfactual_decision", "--count", "--index", index)
    assert count.stdout.split()[-1] == str(decision_clips)
    preset = _silog(
        "query", "--preset", "counterfactual_pairs", "--format", "json", "--index", index
    )
    rows = json.loads(preset.stdout)
    assert len(rows) == decision_clips
    assert all(r["counterfactual_decision"] and r["counterfactual_group"] for r in rows)
    sql = (
        "SELECT counterfactual_group, frame_index, list(counterfactual_variant ORDER BY "
        "counterfactual_variant) AS variants, count(DISTINCT intent) AS intents FROM clips "
        "WHERE counterfactual_decision GROUP BY ALL ORDER BY ALL"
    )
    paired = json.loads(_silog("query", "--sql", sql, "--format", "json", "--index", index).stdout)
    assert len(paired) == 2 * len(pairs.groups)
    for row in paired:
        family = FAMILY[row["counterfactual_group"].rsplit("-", 1)[0]]
        assert row["variants"] == sorted(family.variants) and row["intents"] == 2


def _old_schema_copy(source: Path, target: Path) -> None:
    """``source`` rewritten as a log labelled before the counterfactual fields existed: its
    /label/clip messages re-encoded with the ClipLabel definition that lacks them."""
    msg_dir = Path(__file__).resolve().parents[1] / "silog" / "msg"
    store = get_typestore(Stores.ROS2_HUMBLE)
    types: dict = {}
    for entry in sorted(msg_dir.glob("*.msg")):
        text = entry.read_text()
        if entry.stem == "ClipLabel":
            text = "\n".join(ln for ln in text.splitlines() if "counterfactual_" not in ln)
        types.update(get_types_from_msg(text, f"silog_msgs/msg/{entry.stem}"))
    store.register(types)
    typename = "silog_msgs/msg/ClipLabel"
    old = store.types[typename]
    schema = store.generate_msgdef(typename, ros_version=2)[0]
    assert "counterfactual" not in schema
    decoder = SchemaDecoder()
    with LogWriter(target) as log:
        for record_schema, channel, message in iter_raw_messages(source):
            if channel.topic != topics.LABEL_CLIP:
                log.copy_message(record_schema, channel, message)
                continue
            new = decoder.decode(record_schema.name, record_schema.data.decode(), message.data)
            data = store.serialize_cdr(
                old(**{f.name: getattr(new, f.name) for f in dataclasses.fields(old)}), typename
            )
            log.channel(channel.topic, typename, schema.encode())
            log.write_raw(channel.topic, typename, message.log_time, bytes(data))
        for name, data in read_summary(source).metadata.items():
            log.add_metadata(name, data)


def test_old_logs_without_the_fields_still_index(pairs: Pairs, logs: Logs, tmp_path: Path) -> None:
    group = next(iter(pairs.groups.values()))
    sequence = next(iter(next(iter(group.values())).values()))["sequence_id"]
    log = logs.imported / f"{sequence}.mcap"
    old = tmp_path / "old" / log.name
    old.parent.mkdir()
    _old_schema_copy(log, old)
    labels = read_log(old)[topics.LABEL_CLIP]
    assert labels and not hasattr(labels[0][1], "counterfactual_group")
    index = tmp_path / "index"
    report = build_index([old, log], index)
    assert report.errors == [] and report.clips == 2 * len(labels)
    with IndexQuery(index) as engine:
        rows = engine.filter("true", columns=["log", "counterfactual_group"]).records()
        groups = defaultdict(set)
        for row in rows:
            groups[Path(row["log"]).parent.name].add(row["counterfactual_group"])
        assert groups["old"] == {""} and len(groups["imported"]) == 1
        assert "" not in groups["imported"]
        assert engine.filter("counterfactual_decision", count=True).rows[0][0] == 2


def test_fragments_from_before_the_columns_are_rebuilt(logs: Logs, tmp_path: Path) -> None:
    source, index = tmp_path / "logs", tmp_path / "index"
    source.mkdir()
    log = sorted(logs.imported.glob("*.mcap"))[0]
    (source / log.name).write_bytes(log.read_bytes())
    build_index([source], index)
    (fragment,) = (index / "clips").glob("*.parquet")
    table = pq.read_table(fragment)
    pq.write_table(table.drop([c for c in table.column_names if "counterfactual" in c]), fragment)
    report = build_index([source], index)
    assert (report.indexed, report.unchanged) == (1, 0)
    assert "counterfactual_group" in pq.read_schema(fragment).names
    assert build_index([source], index).unchanged == 1


# ----------------------------------------------------------------------------------- import
@pytest.mark.parametrize(
    "value, message",
    [
        ("yes", "'counterfactual' must be null or an object"),
        ({"group": "g-1", "variant": "red"}, "boolean decision"),
        ({"group": "g-1", "variant": "red", "decision": 1}, "boolean decision"),
        ({"group": 7, "variant": "red", "decision": True}, "string group"),
        ({"group": "", "variant": "red", "decision": True}, "non-empty group"),
    ],
)
def test_label_file_counterfactual_is_validated(tmp_path: Path, value, message: str) -> None:
    path = tmp_path / "labels.jsonl"
    good = {"frame_name": f"{'a' * 32}-000", "intent": "cruising"}
    bad = {"frame_name": f"{'a' * 32}-005", "intent": "cruising", "counterfactual": value}
    path.write_text(json.dumps(good) + "\n" + json.dumps(bad) + "\n")
    with pytest.raises(LabelFileError, match=rf"labels.jsonl:2: .*{re.escape(message)}"):
        load_label_file(path)


def test_label_file_counterfactual_is_optional(tmp_path: Path) -> None:
    path = tmp_path / "labels.jsonl"
    rows = [
        {"frame_name": f"{'a' * 32}-000", "intent": "cruising"},
        {"frame_name": f"{'a' * 32}-005", "intent": "cruising", "counterfactual": None},
        {
            "frame_name": f"{'a' * 32}-010",
            "counterfactual": {
                "group": "traffic_light-0a1b2c3d",
                "variant": "red",
                "decision": True,
            },
        },
    ]
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))
    labels = load_label_file(path)
    assert [labels[r["frame_name"]].proposal.counterfactual for r in rows[:2]] == [None, None]
    third = labels[rows[2]["frame_name"]].proposal.counterfactual
    assert (third.group, third.variant, third.decision) == ("traffic_light-0a1b2c3d", "red", True)
