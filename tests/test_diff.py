"""`silog diff` on real logs: a synthetic validation split, converted, relabelled with its ground
truth, with hand-made plan runs written the way `silog plan` writes them."""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner, Result
from PIL import Image

from silog.cli import main
from silog.eval import diff as diff_module
from silog.eval.baselines import constant_velocity
from silog.log_reader import iter_raw_messages
from silog.logformat import topics
from silog.logformat.log_writer import LogWriter
from silog.logformat.taxonomy import INTENT_INDEX, INTENTS
from silog.planner.plan_log import write_plan_log
from silog.planner.results import ClipPlan
from tests.cli_helpers import unwrapped
from tests.plan_builders import hand_made_plan, run_info
from tests.readback import read_log, read_metadata

SEED = 7  # both sequences of this seed have their rated frame on a clip anchor (frame 25)
FORCED_INTENT = "braking"  # run b's intent on the clips where it disagrees with a


@dataclass(frozen=True)
class Planned:
    """What the test wrote for one clip, to compute expectations by hand."""

    log: str  # the sequence id
    frame_name: str
    intent: str  # the label
    lon_action: str
    shift: float  # run b = run a moved this far to the left (m); 0: unperturbed
    intent_a: str
    intent_b: str


@dataclass(frozen=True)
class Data:
    root: Path
    gt: list[Path]  # relabelled logs, no runs
    runs: Path  # directory: every log with runs a, b (perturbed) and c (== a)
    pair_a: Path  # one sequence with only run a
    pair_b: Path  # the same sequence with only run b
    other: Path  # the other sequence with only run b
    planned: list[Planned]


def _invoke(args: list[Any]) -> Result:
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


def _shift(clip_index: int) -> float:
    return 0.5 + 0.25 * clip_index if clip_index % 2 == 1 else 0.0


def _intent_b(clip_index: int, intent: str) -> str:
    return FORCED_INTENT if clip_index % 3 == 0 else intent


def _reference(label: Any) -> np.ndarray:
    """The logged future, or constant velocity where the clip has none."""
    if len(label.future.pos_x):
        return np.stack([label.future.pos_x, label.future.pos_y], axis=1)
    past = label.past
    columns = [past.pos_x, past.pos_y, past.vel_x, past.vel_y]
    return constant_velocity(np.stack([np.asarray(c, np.float64) for c in columns], axis=1))


def _runs_for(log: Path) -> tuple[dict[str, list[ClipPlan]], list[Planned]]:
    plans: dict[str, list[ClipPlan]] = {"a": [], "b": [], "c": []}
    planned = []
    for t, label in read_log(log)[topics.LABEL_CLIP]:
        intent = str(label.intent) or INTENTS[0]
        reference = _reference(label)
        shift = _shift(int(label.clip_index))
        intent_b = _intent_b(int(label.clip_index), intent)
        plans["a"].append(hand_made_plan(t, label.frame_name, reference, intent))
        plans["b"].append(
            hand_made_plan(t, label.frame_name, reference + np.array([0.0, shift]), intent_b)
        )
        plans["c"].append(hand_made_plan(t, label.frame_name, reference.copy(), intent))
        planned.append(
            Planned(
                log.stem,
                str(label.frame_name),
                str(label.intent),
                str(label.lon_action),
                shift,
                intent,
                intent_b,
            )
        )
    return plans, planned


def _write_runs(source: Path, target: Path, plans: dict[str, list[ClipPlan]]) -> None:
    current = source
    for number, run in enumerate(plans):
        final = number == len(plans) - 1
        step = target if final else target.with_name(f"{target.stem}.step{number}.mcap")
        write_plan_log(current, step, plans[run], run_info(run))
        if current != source:
            current.unlink()
        current = step


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> Data:
    root = tmp_path_factory.mktemp("diff")
    split = root / "val"
    synth = ["synth", "wod", "--out", split, "--split", "val", "--sequences", 2]
    synth += ["--frames", 40, "--image-size", "160x120", "--seed", SEED]
    annotate = ["annotate", root / "logs", "--out", root / "gt", "--annotator", "import"]
    annotate += ["--labels", split / "val_silog_ground_truth.jsonl"]
    for args in (synth, ["convert", "wod", split, "--out", root / "logs"], annotate):
        result = _invoke(args)
        assert result.exit_code == 0, result.output
    gt = sorted((root / "gt").glob("*.mcap"))
    assert len(gt) == 2
    for folder in ("runs", "pair_a", "pair_b", "other"):
        (root / folder).mkdir()
    planned: list[Planned] = []
    for number, log in enumerate(gt):
        plans, clips = _runs_for(log)
        planned += clips
        _write_runs(log, root / "runs" / log.name, plans)
        if number == 0:
            _write_runs(log, root / "pair_a" / log.name, {"a": plans["a"]})
            _write_runs(log, root / "pair_b" / log.name, {"b": plans["b"]})
        else:
            _write_runs(log, root / "other" / log.name, {"b": plans["b"]})
    return Data(
        root,
        gt,
        root / "runs",
        root / "pair_a" / gt[0].name,
        root / "pair_b" / gt[0].name,
        root / "other" / gt[1].name,
        planned,
    )


def _json(args: list[Any], code: int = 0) -> dict[str, Any]:
    result = _invoke([*args, "--json"])
    assert result.exit_code == code, result.output
    return json.loads(result.stdout)


def _by_frame(report: dict[str, Any]) -> dict[str, dict[str, Any]]:
    return {row["frame_name"]: row for row in report["per_clip"]}


def test_a_run_against_itself_is_exactly_zero_and_passes_a_zero_tolerance(data: Data) -> None:
    report = _json(["diff", data.runs, "--a", "a", "--b", "c", "--tolerance", 0])
    assert report["mode"] == "runs"
    assert report["clips"] == len(data.planned) == 16 and report["logs"] == 2
    assert report["mean_distance"] == 0.0 and report["max_distance"] == 0.0
    assert report["endpoint_distance"] == 0.0
    assert report["intent_agreement"] == {"rate": 1.0, "agree": 16, "clips": 16}
    assert report["intent_matrix"]["disagreements"] == 0
    for metric in ("ade3", "ade5", "fde5"):
        assert report["metrics"][metric]["delta"] == 0.0
        assert report["metrics"][metric]["a"] == 0.0  # run a is the logged future itself
        assert report["metrics"][metric]["clips"] == 16
    for groups in report["groups"].values():
        for group in groups.values():
            assert group["mean_distance"] == 0.0
            assert all(m["delta"] in (0.0, None) for m in group["metrics"].values())
    assert report["gate"]["passed"] is True
    assert report["gate"]["checks"][0]["value"] == 0.0
    # the same run named twice is the same comparison
    same = _json(["diff", data.runs, "--a", "a", "--b", "a", "--tolerance", 0])
    assert same["mean_distance"] == 0.0 and same["gate"]["passed"] is True


def test_json_keys_are_stable(data: Data) -> None:
    report = _json(["diff", data.runs, "--a", "a", "--b", "b"])
    assert set(report) == {
        "mode",
        "a",
        "b",
        "clips",
        "logs",
        "mean_distance",
        "endpoint_distance",
        "max_distance",
        "intent_agreement",
        "intent_matrix",
        "metrics",
        "rfs_available",
        "groups",
        "worst",
        "per_clip",
        "gate",
        "outputs",
        "skipped_logs",  # logs left out (damaged) and read only in part (cut short)
        "partial_logs",
    }
    assert set(report["groups"]) == {"intent", "lon_action", "lat_action", "route"}
    assert set(report["metrics"]) == {"ade3", "ade5", "fde5", "rfs"}
    assert set(report["per_clip"][0]) >= {
        "log",
        "frame_name",
        "intent",
        "intent_a",
        "intent_b",
        "intents_agree",
        "mean_distance",
        "endpoint_distance",
        "a",
        "b",
        "delta",
    }
    assert report["gate"] is None
    assert report["a"]["run"] == "a" and report["a"]["checkpoint_hash"] == "sha256:aaaaaaaa"


def test_per_clip_distances_match_the_perturbation(data: Data) -> None:
    report = _json(["diff", data.runs, "--a", "a", "--b", "b"])
    rows = _by_frame(report)
    for clip in data.planned:
        row = rows[clip.frame_name]
        assert row["mean_distance"] == pytest.approx(clip.shift, abs=1e-5)
        assert row["endpoint_distance"] == pytest.approx(clip.shift, abs=1e-5)
        assert row["a"]["ade5"] == 0.0
        assert row["b"]["ade5"] == pytest.approx(clip.shift, abs=1e-5)
        assert row["intent_a"] == clip.intent_a and row["intent_b"] == clip.intent_b
        assert row["intents_agree"] == (clip.intent_a == clip.intent_b)
    shifts = [c.shift for c in data.planned]
    assert report["mean_distance"] == pytest.approx(np.mean(shifts), abs=1e-5)
    assert report["max_distance"] == pytest.approx(max(shifts), abs=1e-5)
    worst = [row["frame_name"] for row in report["worst"]]
    assert len(worst) == 10
    expected = sorted(data.planned, key=lambda c: (-c.shift, c.log, c.frame_name))
    assert [rows[name]["mean_distance"] for name in worst] == pytest.approx(
        [c.shift for c in expected[:10]], abs=1e-5
    )
    assert len(_json(["diff", data.runs, "--a", "a", "--b", "b", "--worst", 3])["worst"]) == 3


def test_intent_disagreement_matrix_counts(data: Data) -> None:
    report = _json(["diff", data.runs, "--a", "a", "--b", "b"])
    matrix = report["intent_matrix"]
    expected = Counter((c.intent_a, c.intent_b) for c in data.planned)
    names = matrix["intents"]
    assert set(names) == {c.intent_a for c in data.planned} | {c.intent_b for c in data.planned}
    assert names == sorted(names, key=INTENT_INDEX.__getitem__)  # taxonomy order
    for i, row_name in enumerate(names):
        for j, col_name in enumerate(names):
            assert matrix["counts"][i][j] == expected[(row_name, col_name)]
    disagree = sum(n for (a, b), n in expected.items() if a != b)
    assert disagree > 0 and matrix["disagreements"] == disagree
    agree = len(data.planned) - disagree
    assert report["intent_agreement"]["agree"] == agree
    assert report["intent_agreement"]["rate"] == pytest.approx(agree / len(data.planned))


@pytest.mark.parametrize("by", ["intent", "lon_action"])
def test_group_deltas_equal_a_hand_computation(data: Data, by: str) -> None:
    report = _json(["diff", data.runs, "--a", "a", "--b", "b"])
    groups = report["groups"][by]
    members: dict[str, list[Planned]] = {}
    for clip in data.planned:
        members.setdefault(getattr(clip, by) or "(none)", []).append(clip)
    assert set(groups) == set(members) and len(members) >= 2
    for key, clips in members.items():
        group = groups[key]
        shift = float(np.mean([c.shift for c in clips]))
        assert group["clips"] == len(clips)
        assert group["mean_distance"] == pytest.approx(shift, abs=1e-5)
        for metric in ("ade3", "ade5", "fde5"):
            # run a is the logged future; b is it moved sideways, so b's error is the shift
            assert group["metrics"][metric]["clips"] == len(clips)
            assert group["metrics"][metric]["delta"] == pytest.approx(shift, abs=1e-5)
        agree = sum(c.intent_a == c.intent_b for c in clips) / len(clips)
        assert group["intent_agreement"] == pytest.approx(agree)


def test_printed_summary_groups_by_the_chosen_key(data: Data) -> None:
    result = _invoke(["diff", data.runs, "--a", "a", "--b", "b", "--by", "lon_action"])
    assert result.exit_code == 0, result.output
    yielding = [c for c in data.planned if c.lon_action == "stopping"]
    shift = float(np.mean([c.shift for c in yielding]))
    assert f"stopping: ADE@5s {shift:+.2f} m on {len(yielding)} clips" in unwrapped(result.stdout)
    assert "by lon_action" in unwrapped(result.stdout)
    assert "intent matrix (rows a, columns b)" in unwrapped(result.stdout)


def test_the_gate_fails_on_the_perturbed_run_and_passes_a_loose_tolerance(data: Data) -> None:
    failed = _invoke(["diff", data.runs, "--a", "a", "--b", "b", "--tolerance", 0.01])
    assert failed.exit_code == 4, failed.output
    assert "gate tolerance: FAIL" in unwrapped(failed.stdout) and "regression" in unwrapped(
        failed.output
    )
    assert _invoke(["diff", data.runs, "--a", "a", "--b", "b", "--tolerance", 5]).exit_code == 0
    ade = _json(["diff", data.runs, "--a", "a", "--b", "b", "--max-regression", "ade5=0.1"], 4)
    assert ade["gate"]["passed"] is False
    assert [c["name"] for c in ade["gate"]["checks"] if not c["passed"]] == ["ade5"]
    loose = ["--max-regression", "ade5=5", "--max-regression", "fde5=5", "--tolerance", 5]
    assert _invoke(["diff", data.runs, "--a", "a", "--b", "b", *loose]).exit_code == 0
    agreement = 1 - np.mean([c.intent_a == c.intent_b for c in data.planned])
    tight = ["--max-regression", f"intent_agreement={agreement - 0.01}"]
    assert _invoke(["diff", data.runs, "--a", "a", "--b", "b", *tight]).exit_code == 4
    within = ["--max-regression", f"intent_agreement={agreement + 0.01}"]
    assert _invoke(["diff", data.runs, "--a", "a", "--b", "b", *within]).exit_code == 0
    zero = ["--max-regression", "ade3=0", "--max-regression", "intent_agreement=0"]
    assert _invoke(["diff", data.runs, "--a", "a", "--b", "c", *zero]).exit_code == 0


@pytest.mark.parametrize("spec", ["ade5", "speed=1", "ade5=x", "ade5=-1"])
def test_a_malformed_regression_limit_is_a_usage_error(data: Data, spec: str) -> None:
    result = _invoke(["diff", data.runs, "--a", "a", "--b", "b", "--max-regression", spec])
    assert result.exit_code == 2, result.output
    assert "--max-regression" in unwrapped(result.output)


def test_rfs_of_both_runs_on_rated_clips(data: Data) -> None:
    rfs = pytest.importorskip("silog.eval.rfs")
    from silog.eval.collect import collect

    report = _json(["diff", data.runs, "--a", "a", "--b", "b"])
    assert report["rfs_available"] is True
    clips = [c for c in collect(sorted(data.runs.glob("*.mcap")), ["a", "b"]) if c.rated]
    assert len(clips) == 2  # one rated frame per sequence, both on a clip anchor
    rows = _by_frame(report)
    for clip in clips:
        for run in ("a", "b"):
            expected, _ = rfs.frame_rfs(
                clip.plans[run].trajectory, list(clip.rated), clip.rated_scores, clip.init_speed
            )
            assert rows[clip.frame_name][run]["rfs"] == pytest.approx(expected)
    summary = report["metrics"]["rfs"]
    assert summary["clips"] == 2
    means = [np.mean([rows[c.frame_name][r]["rfs"] for c in clips]) for r in ("a", "b")]
    assert summary["delta"] == pytest.approx(means[1] - means[0])
    assert all(
        row["a"]["rfs"] is None for row in report["per_clip"] if row["frame_name"][-3:] != "025"
    )
    loose = _invoke(["diff", data.runs, "--a", "a", "--b", "c", "--max-regression", "rfs=0"])
    assert loose.exit_code == 0, loose.output


def test_diff_works_without_the_rfs_module(data: Data, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(diff_module, "load_frame_rfs", lambda: None)
    report = _json(["diff", data.runs, "--a", "a", "--b", "b"])
    assert report["rfs_available"] is False
    assert report["metrics"]["rfs"] == {"a": None, "b": None, "delta": None, "clips": 0}
    gated = _invoke(["diff", data.runs, "--a", "a", "--b", "b", "--max-regression", "rfs=1"])
    assert gated.exit_code == 1 and "silog.eval.rfs is not installed" in unwrapped(gated.output)


def test_two_file_form_matches_clips_by_frame_name(data: Data) -> None:
    report = _json(["diff", data.pair_a, data.pair_b])  # the single run each holds
    assert report["mode"] == "logs"
    assert report["a"]["run"] == "a" and report["b"]["run"] == "b"
    assert report["a"]["logs"] == [str(data.pair_a)] and report["b"]["logs"] == [str(data.pair_b)]
    ours = [c for c in data.planned if c.log == data.pair_a.stem]
    assert report["clips"] == len(ours) == 8
    rows = _by_frame(report)
    for clip in ours:
        assert rows[clip.frame_name]["mean_distance"] == pytest.approx(clip.shift, abs=1e-5)
        assert rows[clip.frame_name]["intent_b"] == clip.intent_b
    # both runs named, two logs of one sequence: still one run in each
    named = _json(["diff", data.pair_a, data.pair_b, "--a", "a", "--b", "b", "--tolerance", 5])
    assert named["mode"] == "logs" and named["mean_distance"] == report["mean_distance"]
    # the same log against itself
    itself = _json(["diff", data.pair_a, data.pair_a, "--tolerance", 0])
    assert itself["mean_distance"] == 0.0 and itself["gate"]["passed"] is True


def test_two_file_form_errors(data: Data) -> None:
    mismatched = _invoke(["diff", data.pair_a, data.other])
    assert mismatched.exit_code == 1
    assert "do not hold the same clips" in unwrapped(mismatched.output)
    assert "8 only in the first" in unwrapped(mismatched.output)
    several = data.runs / data.pair_a.name
    ambiguous = _invoke(["diff", several, data.pair_b])
    assert ambiguous.exit_code == 2
    assert "several plan runs (a, b, c)" in unwrapped(ambiguous.output) and "--a" in unwrapped(
        ambiguous.output
    )
    unknown = _invoke(["diff", data.pair_a, data.pair_b, "--b", "nope"])
    assert unknown.exit_code == 1
    assert "no plan run 'nope'" in unwrapped(unknown.output) and "runs present: b" in unwrapped(
        unknown.output
    )
    none = _invoke(["diff", data.gt[0], data.pair_b])
    assert none.exit_code == 1 and "holds no plan run" in unwrapped(none.output)


def test_unknown_runs_list_the_runs_present(data: Data) -> None:
    result = _invoke(["diff", data.runs, "--a", "a", "--b", "missing"])
    assert result.exit_code == 1
    assert "no plan run 'missing' in 2 of 2 logs" in unwrapped(result.output)
    assert "a (2 of 2 logs), b (2 of 2 logs), c (2 of 2 logs)" in unwrapped(result.output)
    bad_name = _invoke(["diff", data.runs, "--a", "a", "--b", "no/slash"])
    assert bad_name.exit_code == 1 and "invalid plan run name" in unwrapped(bad_name.output)
    assert _invoke(["diff", data.runs, "--a", "a"]).exit_code == 2  # --b missing
    assert _invoke(["diff"]).exit_code == 2
    empty = data.root / "empty"
    empty.mkdir(exist_ok=True)
    assert _invoke(["diff", empty, "--a", "a", "--b", "b"]).exit_code == 2


def test_logs_without_clips_are_an_error(data: Data, tmp_path: Path) -> None:
    bare = tmp_path / "bare.mcap"
    with LogWriter(bare) as log:
        for schema, channel, message in iter_raw_messages(data.gt[0]):
            if channel.topic != topics.LABEL_CLIP:
                log.copy_message(schema, channel, message)
    result = _invoke(["diff", bare, "--a", "a", "--b", "b"])
    assert result.exit_code == 1 and "no /label/clip messages" in unwrapped(result.output)
    # beside logs that have clips, a log without any adds nothing and is no error
    mixed = _json(["diff", bare, data.runs, "--a", "a", "--b", "b"])
    assert mixed["clips"] == 16


def test_html_report_with_a_png_per_worst_clip(data: Data, tmp_path: Path) -> None:
    out = tmp_path / "report"
    report = _json(["diff", data.runs, "--a", "a", "--b", "b", "--worst", 4, "--report", out])
    assert report["outputs"]["report"] == str(out / "index.html")
    images = sorted(out.glob("*.png"))
    assert len(images) == 4
    page = (out / "index.html").read_text()
    for image in images:
        assert f'src="{image.name}"' in page
        with Image.open(image) as picture:
            picture.verify()
        with Image.open(image) as picture:
            assert picture.format == "PNG"
            assert picture.width >= 400 and picture.height >= 400
            colours = picture.convert("RGB").getcolors(maxcolors=1 << 20)
            assert colours is not None and len(colours) > 50  # lines, text, legend: not blank
    for row in report["worst"]:
        assert row["frame_name"] in page
    assert "Intent disagreement matrix" in page and "By lon_action" in page
    assert "<script" not in page and "http" not in page  # self-contained
    # a second run replaces the report whole, leaving nothing half-written beside it
    again = _invoke(["diff", data.runs, "--a", "a", "--b", "b", "--worst", 2, "--report", out])
    assert again.exit_code == 0, again.output
    assert len(list(out.glob("*.png"))) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report"]


def test_diff_log_reads_back_in_third_party_readers(data: Data, tmp_path: Path) -> None:
    from rosbags.highlevel import AnyReader

    target = tmp_path / "diff.mcap"
    report = _json(["diff", data.runs, "--a", "a", "--b", "b", "--out", target])
    assert report["outputs"]["log"] == str(target)
    assert not list(tmp_path.glob(".*partial"))
    messages = read_log(target)  # plain mcap reader, schemas from the file, CRCs checked
    rows = _by_frame(report)
    clips = messages[diff_module.DIFF_CLIP]
    assert len(clips) == len(rows) == 16
    assert {m.frame_name for _, m in clips} == set(rows)
    for t, message in clips:
        row = rows[message.frame_name]
        assert t == row["time_ns"]
        assert message.header.stamp.sec * 10**9 + message.header.stamp.nanosec == t
        assert message.header.frame_id == topics.BASE_FRAME
        assert message.run_a == "a" and message.run_b == "b"
        assert message.mean_distance == pytest.approx(row["mean_distance"], abs=1e-12)
        assert message.endpoint_distance == pytest.approx(row["endpoint_distance"], abs=1e-12)
        assert message.ade5_a == row["a"]["ade5"] and message.ade5_b == row["b"]["ade5"]
        assert (message.intent_a, message.intent_b) == (row["intent_a"], row["intent_b"])
        assert message.intents_agree == row["intents_agree"]
        if row["a"]["rfs"] is None:
            assert np.isnan(message.rfs_a)
    for topic in (diff_module.DIFF_A_PATH, diff_module.DIFF_B_PATH):
        paths = messages[topic]
        assert [t for t, _ in paths] == sorted(t for t, _ in clips)
        assert all(len(p.poses) == 20 and p.header.frame_id == "base_link" for _, p in paths)
    # b is a moved sideways by the clip's shift
    by_time_a = {(t, i): p for i, (t, p) in enumerate(messages[diff_module.DIFF_A_PATH])}
    by_time_b = {(t, i): p for i, (t, p) in enumerate(messages[diff_module.DIFF_B_PATH])}
    for key, path_a in by_time_a.items():
        ya = np.array([p.pose.position.y for p in path_a.poses])
        yb = np.array([p.pose.position.y for p in by_time_b[key].poses])
        assert np.ptp(yb - ya) < 1e-5
    source_tf = sum(len(read_log(p).get(topics.TF, [])) for p in sorted(data.runs.glob("*.mcap")))
    assert len(messages[topics.TF]) == source_tf
    assert len(messages[topics.TF_STATIC]) == 2
    assert read_metadata(target)["diff"]["clips"] == "16"
    with AnyReader([target]) as reader:  # rosbags, types from the file alone
        decoded = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages()]
        types = {c.topic: c.msgtype for c in reader.connections}
    assert len(decoded) == sum(len(v) for v in messages.values())
    assert types[diff_module.DIFF_CLIP] == diff_module.PLAN_DIFF_TYPE
    assert types[diff_module.DIFF_A_PATH] == "nav_msgs/msg/Path"


def test_diff_log_of_the_two_file_form_has_one_sequence_of_poses(
    data: Data, tmp_path: Path
) -> None:
    target = tmp_path / "pair.mcap"
    result = _invoke(["diff", data.pair_a, data.pair_b, "--out", target])
    assert result.exit_code == 0, result.output
    messages = read_log(target)
    assert len(messages[diff_module.DIFF_CLIP]) == 8
    assert len(messages[topics.TF]) == len(read_log(data.pair_a)[topics.TF])
    assert _invoke(["diff", data.pair_a, data.pair_b, "--out", data.pair_a]).exit_code == 2
