"""`silog eval` end to end, through the installed command: a synthetic validation split,
converted, relabelled with its ground truth, with two hand-made plan runs written the way
`silog plan` writes them.

- ``truth``: every clip's logged future, decoded intent = the label, and an intent sweep in
  which every intent's plan is the logged future.
- ``cv``: constant velocity from the clip's past, with a wrong decoded intent on some clips.

The scenario-cluster side file is edited before conversion so that two of the three sequences
share a cluster: the leaderboard's mean over cluster means then differs from the frame mean.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner

from silog.cli import main
from silog.eval.baselines import constant_velocity
from silog.eval.collect import collect
from silog.eval.displacement import ade, fde
from silog.eval.faithfulness import admits
from silog.eval.rfs import frame_rfs, leaderboard_aggregate, top_rated_ade
from silog.log_reader import iter_raw_messages
from silog.logformat import topics
from silog.logformat.log_writer import LogWriter
from silog.logformat.taxonomy import INTENT_INDEX, INTENTS
from silog.planner.plan_log import plan_messages, write_plan_log
from silog.planner.results import ClipPlan
from tests.cli_helpers import unwrapped
from tests.plan_builders import hand_made_plan, run_info
from tests.readback import read_log

SILOG = [sys.executable, "-m", "silog"]
SEED = 7
SHARED_CLUSTER = "Others"  # the cluster a second sequence is moved into


@dataclass(frozen=True)
class Clip:
    """What the test wrote for one clip, to compute expectations by hand."""

    log: Path  # the log with both runs
    frame_name: str
    time_ns: int
    intent: str
    lon_action: str
    lat_action: str
    cluster: str
    past: np.ndarray  # (16, 6) float64
    future: np.ndarray  # (20, 2) float64 (float32 values)
    cv: np.ndarray  # (20, 2) the cv run's plan as stored (float32 values)
    cv_intent: str  # the cv run's decoded intent
    init_speed: float
    raters: tuple[np.ndarray, ...]  # from /wod/rated_trajectories, () when not rated
    scores: np.ndarray | None


@dataclass(frozen=True)
class Data:
    root: Path
    runs: Path  # directory: every relabelled log with runs truth and cv
    gt: Path  # directory: the relabelled logs without runs
    rules: Path  # directory: one log with both runs, relabelled by the rules annotator
    clips: list[Clip]

    @property
    def logs(self) -> list[Path]:
        return sorted(self.runs.glob("*.mcap"))

    def rated(self) -> list[Clip]:
        return [c for c in self.clips if c.raters]


def _invoke(args: list[Any]) -> None:
    result = CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)
    assert result.exit_code == 0, result.output


def _silog(data: Data, *args: Any) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k != "SILOG_INDEX"}
    return subprocess.run(
        [*SILOG, *(str(a) for a in args)],
        cwd=data.root,  # no silog-index of the repository's is found by default
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )


def _ok(data: Data, *args: Any) -> subprocess.CompletedProcess[str]:
    result = _silog(data, *args)
    assert result.returncode == 0, result.stdout + result.stderr
    return result


def _eval(data: Data, *args: Any) -> dict[str, Any]:
    return json.loads(_ok(data, "eval", *args, "--json").stdout)


def _wrong(clip_index: int, intent: str) -> str:
    return INTENTS[(INTENT_INDEX[intent] + 1) % len(INTENTS)] if clip_index % 3 == 0 else intent


def _xy(trajectory: Any) -> np.ndarray:
    return np.stack(
        [np.asarray(trajectory.pos_x, np.float64), np.asarray(trajectory.pos_y, np.float64)], 1
    )


def _write_runs(source: Path, target: Path, cluster: str) -> list[Clip]:
    messages = read_log(source)
    rated = {t: m for t, m in messages.get(topics.WOD_RATED, [])}
    truth: list[ClipPlan] = []
    cv: list[ClipPlan] = []
    clips = []
    for t, label in messages[topics.LABEL_CLIP]:
        p = label.past
        columns = [p.pos_x, p.pos_y, p.vel_x, p.vel_y, p.accel_x, p.accel_y]
        past = np.stack([np.asarray(c, np.float64) for c in columns], axis=1)
        future = _xy(label.future)
        intent = str(label.intent)
        wrong = _wrong(int(label.clip_index), intent)
        sweep = np.repeat(future[None], len(INTENTS), axis=0).astype(np.float32)
        truth.append(hand_made_plan(t, label.frame_name, future, intent, sweep=sweep))
        cv_plan = hand_made_plan(t, label.frame_name, constant_velocity(past), wrong)
        cv.append(cv_plan)
        raters = rated.get(t)
        clips.append(
            Clip(
                log=target,
                frame_name=str(label.frame_name),
                time_ns=t,
                intent=intent,
                lon_action=str(label.lon_action),
                lat_action=str(label.lat_action),
                cluster=cluster,
                past=past,
                future=future,
                cv=cv_plan.trajectory.astype(np.float64),
                cv_intent=wrong,
                init_speed=float(np.hypot(past[-1, 2], past[-1, 3])),
                raters=tuple(_xy(r) for r in raters.trajectories) if raters else (),
                scores=np.array([r.score for r in raters.trajectories], np.float64)
                if raters
                else None,
            )
        )
    step = target.with_name(f"{target.stem}.truth.mcap")
    write_plan_log(source, step, truth, run_info("truth", "sha256:truth"))
    write_plan_log(step, target, cv, run_info("cv", "sha256:cv"))
    step.unlink()
    return clips


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> Data:
    root = tmp_path_factory.mktemp("evalcli")
    split = root / "val"
    synth = ["synth", "wod", "--out", split, "--split", "val", "--sequences", 3]
    _invoke([*synth, "--frames", 40, "--image-size", "160x120", "--seed", SEED])
    side = split / "val_sequence_name_to_scenario_cluster.json"
    clusters = json.loads(side.read_text())
    first, second, _third = sorted(clusters)
    clusters[first]["scenario_cluster"] = SHARED_CLUSTER
    clusters[second]["scenario_cluster"] = SHARED_CLUSTER
    side.write_text(json.dumps(clusters))
    _invoke(["convert", "wod", split, "--out", root / "logs"])
    labels = split / "val_silog_ground_truth.jsonl"
    annotate = ["annotate", root / "logs", "--out", root / "gt", "--annotator", "import"]
    _invoke([*annotate, "--labels", labels])
    (root / "runs").mkdir()
    clips: list[Clip] = []
    for log in sorted((root / "gt").glob("*.mcap")):
        cluster = clusters[log.stem]["scenario_cluster"]
        clips += _write_runs(log, root / "runs" / log.name, cluster)
    rules_source = sorted((root / "runs").glob("*.mcap"))[-1]
    _invoke(["annotate", rules_source, "--out", root / "rules", "--annotator", "rules"])
    return Data(root, root / "runs", root / "gt", root / "rules", clips)


@pytest.fixture(scope="module")
def report(data: Data) -> dict[str, Any]:
    """Both runs over every clip, with both groupings; stores nothing."""
    args = [data.runs, "--run", "truth", "--run", "cv", "--by", "intent", "--by", "cluster"]
    return _eval(data, *args, "--no-store", "--index", data.root / "no-index")


@pytest.fixture(scope="module")
def index(data: Data) -> Path:
    """An index over the planned logs, used only to select clips (never stored into)."""
    target = data.root / "select-index"
    _ok(data, "index", "build", data.runs, "--index", target)
    return target


def _fresh_index(data: Data, target: Path) -> Path:
    _ok(data, "index", "build", data.runs, "--index", target)
    return target


def test_the_fixture_has_trusted_labels_and_a_rated_clip_per_sequence(data: Data) -> None:
    assert len(data.logs) == 3 and len(data.clips) == 25
    for log in data.logs:
        messages = read_log(log)
        clip_times = {t for t, _ in messages[topics.LABEL_CLIP]}
        rated = [t for t, _ in messages[topics.WOD_RATED]]
        assert len(rated) == 1 and rated[0] in clip_times  # the rated frame is always a clip
        for _, label in messages[topics.LABEL_CLIP]:
            assert label.intent in INTENT_INDEX and label.intent_source == "import"
    assert len(data.rated()) == 3
    assert sorted(c.cluster for c in data.rated()).count(SHARED_CLUSTER) == 2


def test_truth_is_exactly_zero_and_cv_equals_the_constant_velocity_baseline(
    data: Data, report: dict[str, Any]
) -> None:
    assert report["clips"] == 25 and report["stored_in_index"] == {}
    truth, cv = report["runs"]["truth"], report["runs"]["cv"]
    assert truth["checkpoint"] == ["sha256:truth"] and cv["checkpoint"] == ["sha256:cv"]
    for metric in ("ade3", "ade5", "fde3", "fde5"):
        assert truth["overall"][metric] == 0.0
        assert truth["overall"][f"{metric}_n"] == cv["overall"][f"{metric}_n"] == 25
    # the baselines are computed on the same clips for every run
    assert truth["baselines"] == cv["baselines"]
    assert set(cv["baselines"]) == {"constant_velocity", "constant_turn_rate"}
    baseline = cv["baselines"]["constant_velocity"]
    assert baseline["clips"] == 25
    for metric, horizon, error in (
        ("ade3", 3.0, ade),
        ("ade5", 5.0, ade),
        ("fde3", 3.0, fde),
        ("fde5", 5.0, fde),
    ):
        # the run holds the baseline's plans rounded to float32: equal up to that rounding
        assert cv["overall"][metric] == pytest.approx(baseline[metric], rel=1e-6)
        run = np.mean([error(c.cv, c.future, horizon) for c in data.clips])
        hand = np.mean([error(constant_velocity(c.past), c.future, horizon) for c in data.clips])
        assert cv["overall"][metric] == pytest.approx(run, rel=1e-12)
        assert baseline[metric] == pytest.approx(hand, rel=1e-12)
    assert cv["overall"]["rfs"] == pytest.approx(baseline["rfs"], rel=1e-6)
    assert cv["overall"]["rfs_n"] == baseline["rfs_n"] == 3


def _frame_rfs(clip: Clip, plan: np.ndarray) -> tuple[float, bool]:
    assert clip.scores is not None
    return frame_rfs(plan, list(clip.raters), clip.scores, clip.init_speed)


def test_rfs_on_each_rated_clip_equals_the_metric_on_the_logged_raters(
    data: Data, index: Path
) -> None:
    # the initial speed is the last past velocity's norm, taken in float64 like the whole RFS
    speeds = {c.frame_name: c.init_speed for c in collect(data.logs, ["cv"]) if c.rated}
    assert speeds == {c.frame_name: c.init_speed for c in data.rated()}
    for clip in data.rated():
        one = _eval(
            data,
            data.runs,
            "--run",
            "truth",
            "--run",
            "cv",
            "--query",
            f"frame_name = '{clip.frame_name}'",
            "--index",
            index,
            "--no-store",
        )
        assert one["clips"] == 1
        for run, plan in (("truth", clip.future), ("cv", clip.cv)):
            overall = one["runs"][run]["overall"]
            score, inside = _frame_rfs(clip, plan)
            assert overall["rfs"] == score and overall["rfs_n"] == 1
            assert overall["inside_trust_region"] == float(inside)
            assert clip.scores is not None
            tie = top_rated_ade(plan, list(clip.raters), clip.scores, 5.0)
            assert overall["top_rated_ade5"] == tie
        assert (
            one["runs"]["truth"]["overall"]["rfs_best_intent"] == _frame_rfs(clip, clip.future)[0]
        )


def test_leaderboard_aggregation_matches_a_hand_computation(
    data: Data, report: dict[str, Any]
) -> None:
    rated = data.rated()
    for run in ("truth", "cv"):
        plans = [c.future if run == "truth" else c.cv for c in rated]
        scores = [_frame_rfs(c, p)[0] for c, p in zip(rated, plans, strict=True)]
        expected = leaderboard_aggregate(scores, [c.cluster for c in rated])
        board = report["runs"][run]["leaderboard"]
        assert board["frames"] == 3 and len(board["per_cluster"]) == 2
        assert board["cluster_frames"] == expected["cluster_frames"]
        assert board["per_cluster"] == pytest.approx(expected["per_cluster"], rel=1e-12)
        assert board["average_score"] == pytest.approx(expected["average_score"], rel=1e-12)
        assert board["frame_mean"] == pytest.approx(np.mean(scores), rel=1e-12)
        # two frames share a cluster: the mean over clusters weights that cluster's frames half
        by_cluster: dict[str, list[float]] = {}
        for clip, score in zip(rated, scores, strict=True):
            by_cluster.setdefault(clip.cluster, []).append(score)
        means = [float(np.mean(v)) for v in by_cluster.values()]
        assert board["average_score"] == pytest.approx(np.mean(means), rel=1e-12)
        assert abs(board["average_score"] - board["frame_mean"]) > 0.1
        ties = [
            top_rated_ade(p, list(c.raters), c.scores, 5.0)  # type: ignore[arg-type]
            for c, p in zip(rated, plans, strict=True)
        ]
        assert board["tie_breaker_ade5"] == pytest.approx(np.mean(ties), rel=1e-12)


def test_intent_accuracy_counts_trusted_labels_only(data: Data, report: dict[str, Any]) -> None:
    truth, cv = report["runs"]["truth"]["overall"], report["runs"]["cv"]["overall"]
    assert truth["intent_correct"] == 1.0 and truth["intent_correct_n"] == 25
    right = sum(c.cv_intent == c.intent for c in data.clips)
    assert 0 < right < 25
    assert cv["intent_correct"] == pytest.approx(right / 25) and cv["intent_correct_n"] == 25
    assert truth["parse_ok"] == cv["parse_ok"] == 1.0
    # a copy of one sequence labelled by the rules alone: its intents are pseudo-labels
    rules = _eval(data, data.rules, "--run", "truth", "--run", "cv", "--no-store")
    assert rules["clips"] == 8
    for run in ("truth", "cv"):
        assert rules["runs"][run]["overall"]["intent_correct"] is None
        assert rules["runs"][run]["overall"]["intent_correct_n"] == 0
    both = _eval(data, data.runs, data.rules, "--run", "cv", "--no-store")
    assert both["clips"] == 33
    overall = both["runs"]["cv"]["overall"]
    assert overall["intent_correct_n"] == 25
    assert overall["intent_correct"] == pytest.approx(right / 25)


@pytest.mark.parametrize("by", ["intent", "cluster"])
def test_groups_partition_the_clips_and_their_means_are_hand_computed(
    data: Data, report: dict[str, Any], by: str
) -> None:
    groups = report["runs"]["cv"]["groups"][by]
    members: dict[str, list[Clip]] = {}
    for clip in data.clips:
        members.setdefault(clip.intent if by == "intent" else clip.cluster, []).append(clip)
    assert set(groups) == set(members) and len(groups) >= 2
    assert sum(g["clips"] for g in groups.values()) == 25
    for name, clips in members.items():
        assert groups[name]["clips"] == len(clips)
    name, clips = max(members.items(), key=lambda item: len(item[1]))
    group = groups[name]
    assert group["ade5"] == pytest.approx(np.mean([ade(c.cv, c.future) for c in clips]), rel=1e-12)
    assert group["fde3"] == pytest.approx(
        np.mean([fde(c.cv, c.future, 3.0) for c in clips]), rel=1e-12
    )
    right = [c.cv_intent == c.intent for c in clips]
    assert group["intent_correct"] == pytest.approx(np.mean(right))
    rated = [c for c in clips if c.raters]
    assert group["rfs_n"] == len(rated) > 0
    assert group["rfs"] == pytest.approx(np.mean([_frame_rfs(c, c.cv)[0] for c in rated]))
    if by == "cluster":
        board = report["runs"]["cv"]["leaderboard"]["per_cluster"]
        assert {k: g["rfs"] for k, g in groups.items()} == pytest.approx(board)
    truth_groups = report["runs"]["truth"]["groups"][by]
    assert all(g["ade5"] == 0.0 and g["intent_correct"] == 1.0 for g in truth_groups.values())


def test_sweep_faithfulness_over_all_intents_and_the_labeler_ceiling(
    data: Data, report: dict[str, Any]
) -> None:
    assert report["runs"]["cv"]["sweep"] is None  # no intent sweep in run cv
    sweep = report["runs"]["truth"]["sweep"]
    faith = sweep["faithfulness"]
    assert list(faith["per_intent"]) == list(INTENTS)  # all 20, taxonomy order
    assert faith["count"] == 20 * 25
    # every swept plan is the logged future, which the labeler gives the clip's meta-actions
    for name, score in faith["per_intent"].items():
        expected = np.mean([admits(name, (c.lon_action, c.lat_action)) for c in data.clips])
        assert score["count"] == 25 and score["rate"] == pytest.approx(expected)
    rates = [s["rate"] for s in faith["per_intent"].values()]
    assert faith["macro"] == pytest.approx(np.mean(rates))
    assert 0 < faith["macro"] < 1
    ceiling = sweep["labeler_ceiling"]
    assert ceiling is not None and ceiling["count"] == 25
    assert set(ceiling["per_intent"]) == {c.intent for c in data.clips}
    hand = {
        name: np.mean(
            [admits(name, (c.lon_action, c.lat_action)) for c in data.clips if c.intent == name]
        )
        for name in ceiling["per_intent"]
    }
    assert ceiling["macro"] == pytest.approx(np.mean(list(hand.values())))
    overall = report["runs"]["truth"]["overall"]
    assert overall["mped5"] == 0.0 and overall["mped5_n"] == 25  # every intent the same plan
    assert overall["rfs_best_intent"] == overall["rfs_decoded_intent"] == overall["rfs"]


def _query(data: Data, index: Path, *args: Any) -> subprocess.CompletedProcess[str]:
    return _silog(data, "query", *args, "--index", index)


def _count(data: Data, index: Path, sql: str) -> int:
    rows = json.loads(_ok(data, "query", "--sql", sql, "--index", index, "--format", "json").stdout)
    return int(next(iter(rows[0].values())))


def test_results_go_into_the_index_and_query_run_filters_on_them(
    data: Data, tmp_path: Path
) -> None:
    index = _fresh_index(data, tmp_path / "index")
    # the logs named relative to the working directory; the index holds absolute paths
    relative = data.runs.relative_to(data.root)
    stored = _eval(data, relative, "--run", "truth", "--run", "cv", "--index", index)
    assert stored["stored_in_index"] == {"truth": 25, "cv": 25}
    assert sorted(p.name for p in (index / "predictions").iterdir()) == [
        "run-cv.parquet",
        "run-truth.parquet",
    ]
    found = _query(data, index, "ade5 > 1", "--run", "cv", "--format", "json")
    assert found.returncode == 0, found.stderr
    rows = json.loads(found.stdout)
    expected = {c.frame_name for c in data.clips if ade(c.cv, c.future) > 1}
    assert 0 < len(expected) < 25
    assert [(r["log"], r["t_anchor"]) for r in rows] == sorted(
        (r["log"], r["t_anchor"]) for r in rows
    )
    assert {r["frame_name"] for r in rows} == expected and len(rows) == len(expected)
    by_name = {c.frame_name: c for c in data.clips}
    for row in rows:
        clip = by_name[row["frame_name"]]
        assert row["run"] == "cv" and row["checkpoint"] == "sha256:cv"
        assert row["ade5"] == pytest.approx(ade(clip.cv, clip.future), rel=1e-6)  # float32
        assert row["decoded_intent"] == clip.cv_intent
        assert row["intent_correct"] is (clip.cv_intent == clip.intent)
        assert row["log"] == str(clip.log.resolve())
        if clip.raters:
            assert row["rfs"] == pytest.approx(_frame_rfs(clip, clip.cv)[0], rel=1e-6)
            assert row["inside_trust_region"] is False
        else:
            assert row["rfs"] is None and row["top_rated_ade5"] is None
    # the predictions' own log column is the absolute path the clips table has
    sql = "SELECT count(*) FROM predictions p JOIN clips c USING (log, frame_name)"
    assert _count(data, index, sql) == 50
    # the perfect run has no error anywhere: nothing matched is exit code 1
    none = _query(data, index, "ade5 > 0", "--run", "truth", "--format", "json")
    assert none.returncode == 1 and json.loads(none.stdout) == []
    perfect = _query(data, index, "ade5 = 0 AND rfs_best_intent = rfs", "--run", "truth", "--count")
    assert perfect.returncode == 0 and "3" in perfect.stdout  # the rated clips
    wrong = _query(data, index, "NOT intent_correct", "--run", "cv", "--format", "json")
    assert {r["frame_name"] for r in json.loads(wrong.stdout)} == {
        c.frame_name for c in data.clips if c.cv_intent != c.intent
    }
    unknown = _query(data, index, "ade5 > 1", "--run", "nope")
    assert unknown.returncode == 2
    assert "no evaluated run 'nope' in the index; runs: cv, truth" in unwrapped(unknown.stderr)


def test_evaluating_again_replaces_the_run_and_index_build_keeps_it(
    data: Data, tmp_path: Path
) -> None:
    index = _fresh_index(data, tmp_path / "index")
    count = "SELECT count(*) FROM predictions WHERE run='cv'"
    assert _count(data, index, count) == 0
    _eval(data, data.runs, "--run", "cv", "--index", index)
    _eval(data, data.runs, "--run", "cv", "--index", index)
    assert _count(data, index, count) == 25  # replaced, not duplicated
    _eval(data, data.runs, "--run", "truth", "--index", index)
    assert _count(data, index, "SELECT count(*) FROM predictions") == 50
    # a restricted evaluation replaces the run's rows with its clips, other runs untouched
    yielding = [c for c in data.clips if c.intent == "yielding"]
    assert yielding
    again = _eval(data, data.runs, "--run", "cv", "--index", index, "--query", "intent='yielding'")
    assert again["clips"] == len(yielding) and again["stored_in_index"] == {"cv": len(yielding)}
    assert _count(data, index, count) == len(yielding)
    assert _count(data, index, "SELECT count(*) FROM predictions WHERE run='truth'") == 25
    _eval(data, data.runs, "--run", "cv", "--index", index)
    # an unchanged build, a build after a log changed, and a full rebuild keep the predictions
    _ok(data, "index", "build", data.runs, "--index", index)
    assert _count(data, index, count) == 25
    os.utime(data.logs[0])
    _ok(data, "index", "build", data.runs, "--index", index)
    assert _count(data, index, count) == 25
    (index / "manifest.json").unlink()
    _ok(data, "index", "build", data.runs, "--index", index)
    assert _count(data, index, count) == 25
    assert _query(data, index, "ade5 > 1", "--run", "cv", "--count").returncode == 0


def test_query_run_matches_the_evaluated_logs_not_their_copies(data: Data, tmp_path: Path) -> None:
    expected = {c.frame_name for c in data.clips if ade(c.cv, c.future) > 1}
    # an index over the source logs and their planned copies: every frame name twice
    both = tmp_path / "both"
    _ok(data, "index", "build", data.gt, data.runs, "--index", both)
    _eval(data, data.runs, "--run", "cv", "--index", both)
    rows = json.loads(
        _ok(data, "query", "ade5 > 1", "--run", "cv", "--index", both, "--format", "json").stdout
    )
    assert len(rows) == len(expected) and {r["frame_name"] for r in rows} == expected
    assert {Path(r["log"]).parent for r in rows} == {data.runs.resolve()}
    # an index over the source logs only: the run's clips are found by frame name
    source = tmp_path / "source"
    _ok(data, "index", "build", data.gt, "--index", source)
    _eval(data, data.runs, "--run", "cv", "--index", source)
    rows = json.loads(
        _ok(data, "query", "ade5 > 1", "--run", "cv", "--index", source, "--format", "json").stdout
    )
    assert len(rows) == len(expected) and {r["frame_name"] for r in rows} == expected
    assert {Path(r["log"]).parent for r in rows} == {data.gt.resolve()}


def test_query_and_windows_restrict_the_clips_and_no_store_stores_nothing(
    data: Data, tmp_path: Path
) -> None:
    index = _fresh_index(data, tmp_path / "index")
    yielding = [c for c in data.clips if c.intent == "yielding"]
    args = [data.runs, "--run", "cv", "--index", index, "--query", "intent = 'yielding'"]
    chosen = _eval(data, *args, "--no-store", "--by", "intent")
    assert chosen["clips"] == len(yielding) and chosen["stored_in_index"] == {}
    assert list(chosen["runs"]["cv"]["groups"]["intent"]) == ["yielding"]
    assert chosen["runs"]["cv"]["overall"]["ade5"] == pytest.approx(
        np.mean([ade(c.cv, c.future) for c in yielding]), rel=1e-12
    )
    assert not list((index / "predictions").iterdir())
    assert _count(data, index, "SELECT count(*) FROM predictions") == 0
    nothing = _silog(data, "eval", *args[:-1], "intent = 'u_turn'", "--json")
    assert nothing.returncode == 2 and "matches no clip" in unwrapped(nothing.stderr)
    # windows: the anchors of two clips exactly
    picked = [data.clips[0], data.clips[-1]]
    windows = tmp_path / "windows.jsonl"
    windows.write_text(
        "".join(
            json.dumps({"log": str(c.log), "t_start": c.time_ns / 1e9, "t_end": c.time_ns / 1e9})
            + "\n"
            for c in picked
        )
    )
    spans = _eval(data, data.runs, "--run", "truth", "--windows", windows, "--no-store")
    assert spans["clips"] == 2
    both = _silog(data, "eval", data.runs, "--run", "cv", "--windows", windows, "--query", "x")
    assert both.returncode == 2


def test_unknown_runs_list_the_runs_present_and_logs_without_clips_add_nothing(
    data: Data, tmp_path: Path
) -> None:
    unknown = _silog(data, "eval", data.runs, "--run", "cv", "--run", "nope", "--no-store")
    assert unknown.returncode == 1
    text = unwrapped(unknown.stderr)
    assert "no plan run 'nope' in 3 of 3 logs" in text
    assert "runs present: cv (3 of 3 logs), truth (3 of 3 logs)" in text
    unplanned = _silog(data, "eval", data.gt, "--run", "cv", "--no-store")
    assert unplanned.returncode == 1 and "runs present: none" in unwrapped(unplanned.stderr)
    bare = tmp_path / "bare.mcap"
    with LogWriter(bare) as log:
        for schema, channel, message in iter_raw_messages(data.logs[0]):
            if channel.topic != topics.LABEL_CLIP:
                log.copy_message(schema, channel, message)
    alone = _silog(data, "eval", bare, "--run", "cv", "--no-store")
    assert alone.returncode == 1 and "no /label/clip messages" in unwrapped(alone.stderr)
    beside = _eval(data, bare, data.runs, "--run", "cv", "--no-store")
    assert beside["clips"] == 25


def test_the_table_names_the_baselines_and_the_runs(data: Data) -> None:
    result = _ok(
        data, "eval", data.runs, "--run", "truth", "--run", "cv", "--by", "cluster", "--no-store"
    )
    text = unwrapped(result.stdout)
    for name in ("constant_velocity", "constant_turn_rate", "truth", "cv", "ADE@5s", "RFS"):
        assert name in text
    assert "truth: leaderboard RFS" in text and "cv: leaderboard RFS" in text
    assert "truth: intent-sweep faithfulness" in text and "over 20 intents" in text
    assert "labeler ceiling on ground truth" in text
    assert "truth by cluster" in text and "cv by cluster" in text
    assert "100.0%" in text  # truth's intent accuracy


def test_a_sweep_without_every_intent_is_refused(data: Data, tmp_path: Path) -> None:
    clip = data.clips[0]
    assert clip.log == data.logs[0]
    sweep = np.repeat(clip.future[None], len(INTENTS), axis=0)
    plan = hand_made_plan(clip.time_ns, clip.frame_name, clip.future, clip.intent, sweep=sweep)
    [(topic, typename, message)] = [
        m
        for m in plan_messages(plan, run_info("truth", "sha256:truth"))
        if m[1] == topics.PLAN_SWEEP_TYPE
    ]
    message.intents = message.intents[:-1]  # type: ignore[attr-defined]
    message.trajectories = message.trajectories[:-1]  # type: ignore[attr-defined]
    target = tmp_path / clip.log.name
    with LogWriter(target) as log:
        for schema, channel, raw in iter_raw_messages(clip.log):
            if channel.topic == topic and raw.log_time == clip.time_ns:
                log.write(topic, typename, clip.time_ns, message)
            else:
                log.copy_message(schema, channel, raw)
    result = _silog(data, "eval", target, "--run", "truth", "--no-store")
    assert result.returncode == 1
    text = unwrapped(result.stderr)
    assert f"clip {clip.frame_name}: intent sweep does not hold one trajectory" in text
    assert _eval(data, target, "--run", "cv", "--no-store")["clips"] == 9  # cv has no sweep
