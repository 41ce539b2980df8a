"""`silog eval --no-camera-baseline` and counterfactual pair accuracy, end to end through the
installed command.

A synthetic training split and a validation split, converted with their ground-truth labels.
Two validation sequences are turned into one counterfactual group by rewriting their
/label/clip messages with the three counterfactual fields added to the stored schema (the way
a newer converter writes them): clips 2 and 4 of each are the decision clips of variants a and
b, and at those clips the second sequence gets the first one's past and route, so a model
without cameras cannot tell the members apart. A third sequence has one decision clip whose
partner is missing. Two hand-made plan runs: ``truth`` (the logged future and the label) and
``cv`` (constant velocity from the rewritten past, the label as decoded intent).
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner
from rosbags.typesys import Stores, get_typestore

from silog.cli import main
from silog.eval.baselines import constant_velocity
from silog.log_reader import iter_raw_messages
from silog.logformat import topics
from silog.logformat.log_writer import LogWriter
from silog.planner.plan_log import write_plan_log
from silog.planner.results import ClipPlan
from silog.schema_decoder import types_from_schema_text
from tests.cli_helpers import unwrapped
from tests.plan_builders import hand_made_plan, run_info
from tests.readback import read_log, read_metadata

SILOG = [sys.executable, "-m", "silog"]
GROUP = "merge-0123abcd"
LONELY = "merge-89abcdef"
DECISIONS = (2, 4)  # clip indices of the paired decision clips
LONELY_CLIP = 3
COUNTERFACTUAL_FIELDS = (
    "string counterfactual_group\nstring counterfactual_variant\nbool counterfactual_decision\n"
)
SEPARATOR = "=" * 80


@dataclass(frozen=True)
class Data:
    root: Path
    train: Path  # training logs, labelled
    runs: Path  # validation logs with counterfactual fields and runs truth and cv
    first: Path  # the log of variant a
    clips: int  # /label/clip messages in the validation logs
    rated: int  # rated frames among them


def _invoke(args: list[Any]) -> None:
    result = CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)
    assert result.exit_code == 0, result.output


def _silog(root: Path, *args: Any) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k != "SILOG_INDEX"}
    return subprocess.run(
        [*SILOG, *(str(a) for a in args)],
        cwd=root,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )


def _eval(root: Path, *args: Any) -> dict[str, Any]:
    result = _silog(root, "eval", *args, "--no-store", "--json")
    assert result.returncode == 0, result.stdout + result.stderr
    return json.loads(result.stdout)


def _with_counterfactuals(source: Path, target: Path, marks: dict[int, dict[str, Any]]) -> None:
    """``source`` copied with every /label/clip message re-encoded under a ClipLabel schema
    that has the counterfactual fields; ``marks`` maps a clip index to the fields to set (and
    a replacement ``past`` and ``route_command``)."""
    with LogWriter(target) as log:
        for name, values in read_metadata(source).items():
            log.add_metadata(name, values)
        for schema, channel, message in iter_raw_messages(source):
            if channel.topic != topics.LABEL_CLIP or schema is None:
                log.copy_message(schema, channel, message)
                continue
            text = schema.data.decode()
            extended = text
            if "counterfactual_group" not in text:  # a converter without the fields yet
                head, sep, rest = text.partition(SEPARATOR)
                extended = head.rstrip("\n") + "\n" + COUNTERFACTUAL_FIELDS + sep + rest
            old, new = get_typestore(Stores.EMPTY), get_typestore(Stores.EMPTY)
            old.register(types_from_schema_text(schema.name, text))
            new.register(types_from_schema_text(schema.name, extended))
            label = old.deserialize_cdr(message.data, schema.name)
            values = {f.name: getattr(label, f.name) for f in fields(label)}
            values.update(counterfactual_group="", counterfactual_variant="")
            values["counterfactual_decision"] = False
            values.update(marks.get(int(label.clip_index), {}))
            data = new.serialize_cdr(new.types[schema.name](**values), schema.name)
            log.channel(channel.topic, schema.name, extended.encode())
            log.write_raw(
                channel.topic,
                schema.name,
                message.log_time,
                data,
                publish_time_ns=message.publish_time,
                sequence=message.sequence,
            )


def _past(label: Any) -> np.ndarray:
    p = label.past
    columns = [p.pos_x, p.pos_y, p.vel_x, p.vel_y, p.accel_x, p.accel_y]
    return np.stack([np.asarray(c, np.float64) for c in columns], axis=1)


def _future(label: Any) -> np.ndarray:
    f = label.future
    return np.stack([np.asarray(f.pos_x, np.float64), np.asarray(f.pos_y, np.float64)], axis=1)


def _write_runs(source: Path, target: Path) -> None:
    truth: list[ClipPlan] = []
    cv: list[ClipPlan] = []
    for t, label in read_log(source)[topics.LABEL_CLIP]:
        intent = str(label.intent)
        truth.append(hand_made_plan(t, label.frame_name, _future(label), intent))
        cv.append(hand_made_plan(t, label.frame_name, constant_velocity(_past(label)), intent))
    step = target.with_name(f"{target.stem}.truth.mcap")
    write_plan_log(source, step, truth, run_info("truth", "sha256:truth"))
    write_plan_log(step, target, cv, run_info("cv", "sha256:cv"))
    step.unlink()


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> Data:
    root = tmp_path_factory.mktemp("nocamera")
    splits = {}
    for split, seed in (("training", 11), ("val", 7)):
        shards = root / split
        args = ["synth", "wod", "--out", shards, "--split", split, "--sequences", 3]
        _invoke([*args, "--frames", 40, "--image-size", "160x120", "--seed", seed])
        labels = shards / f"{split}_silog_ground_truth.jsonl"
        splits[split] = root / f"{split}-logs"
        convert = ["convert", "wod", shards, "--out", splits[split], "--annotator", "import"]
        _invoke([*convert, "--labels", labels])
    first, second, third = sorted(splits["val"].glob("*.mcap"))
    labels = {int(m.clip_index): m for _, m in read_log(first)[topics.LABEL_CLIP]}
    a = {k: {"counterfactual_group": GROUP, "counterfactual_variant": "a"} for k in DECISIONS}
    b = {
        k: {
            "counterfactual_group": GROUP,
            "counterfactual_variant": "b",
            "past": labels[k].past,
            "route_command": labels[k].route_command,
        }
        for k in DECISIONS
    }
    lonely = {LONELY_CLIP: {"counterfactual_group": LONELY, "counterfactual_variant": "a"}}
    for marks in (a, b, lonely):
        for values in marks.values():
            values["counterfactual_decision"] = True
    (root / "cf").mkdir()
    (root / "runs").mkdir()
    for log, marks in ((first, a), (second, b), (third, lonely)):
        _with_counterfactuals(log, root / "cf" / log.name, marks)
        _write_runs(root / "cf" / log.name, root / "runs" / log.name)
    found = [read_log(log) for log in sorted((root / "runs").glob("*.mcap"))]
    clips = sum(len(m[topics.LABEL_CLIP]) for m in found)
    rated = sum(len(m.get(topics.WOD_RATED, [])) for m in found)
    return Data(root, splits["training"], root / "runs", root / "runs" / first.name, clips, rated)


@pytest.fixture(scope="module")
def report(data: Data) -> dict[str, Any]:
    args = [data.runs, "--run", "truth", "--run", "cv", "--no-camera-baseline", data.train]
    return _eval(data.root, *args)


def test_the_no_camera_row_is_present_and_finite(data: Data, report: dict[str, Any]) -> None:
    assert report["clips"] == data.clips > 10
    fitted = report["no_camera_baseline"]
    assert fitted["training_logs"] == 3 and fitted["samples"] == fitted["intent_samples"] > 10
    assert fitted["evaluated_sequences_in_training"] == 0
    assert fitted["ridge_penalty"] > 0 and fitted["intent_penalty"] > 0 and fitted["intents"]
    for run in ("truth", "cv"):
        baselines = report["runs"][run]["baselines"]
        assert set(baselines) == {"constant_velocity", "constant_turn_rate", "no_camera"}
        row = baselines["no_camera"]
        assert row["clips"] == row["ade5_n"] == row["intent_correct_n"] == data.clips
        for metric in ("ade3", "ade5", "fde3", "fde5", "rfs"):
            assert math.isfinite(row[metric]), metric
        assert row["rfs_n"] == data.rated > 0
        assert 0.0 <= row["intent_correct"] <= 1.0
    assert report["runs"]["truth"]["baselines"] == report["runs"]["cv"]["baselines"]
    # the kinematic rows are what they are without the option
    plain = _eval(data.root, data.runs, "--run", "cv")
    assert "no_camera_baseline" not in plain
    kinematic = dict(report["runs"]["cv"]["baselines"])
    del kinematic["no_camera"]
    assert plain["runs"]["cv"]["baselines"] == kinematic


def test_pair_accuracy_of_runs_and_baselines(report: dict[str, Any]) -> None:
    truth = report["runs"]["truth"]["pair_accuracy"]
    assert truth["pairs"] == 2 and truth["unpaired_decision_clips"] == 1
    assert truth["accuracy"] == truth["intent_accuracy"] == truth["plan_accuracy"] == 1.0
    assert truth["per_family"] == {
        "merge": {"pairs": 2, "accuracy": 1.0, "intent_accuracy": 1.0, "plan_accuracy": 1.0}
    }
    # the same past gives both members the same constant-velocity plan: never closer to both
    cv = report["runs"]["cv"]["pair_accuracy"]
    assert cv["pairs"] == 2 and cv["intent_accuracy"] == 1.0
    assert cv["plan_accuracy"] == cv["accuracy"] == 0.0
    for name, row in report["runs"]["cv"]["baselines"].items():
        pairs = row["pair_accuracy"]
        assert pairs["pairs"] == 2 and pairs["plan_accuracy"] == pairs["accuracy"] == 0.0, name
    kinematic = report["runs"]["cv"]["baselines"]["constant_velocity"]["pair_accuracy"]
    assert kinematic["intent_accuracy"] == 0.0  # no intent at all


def test_no_decision_clip_no_pair_accuracy(data: Data, tmp_path: Path) -> None:
    [(t, _)] = [(t, m) for t, m in read_log(data.first)[topics.LABEL_CLIP] if m.clip_index == 0]
    windows = tmp_path / "windows.jsonl"
    windows.write_text(json.dumps({"log": str(data.first), "t_start": t / 1e9, "t_end": t / 1e9}))
    one = _eval(data.root, data.runs, "--run", "cv", "--windows", windows)
    assert one["clips"] == 1
    assert "pair_accuracy" not in one["runs"]["cv"]
    assert all("pair_accuracy" not in row for row in one["runs"]["cv"]["baselines"].values())


def test_the_table_shows_the_no_camera_row_and_the_pairs(data: Data) -> None:
    args = ["eval", data.runs, "--run", "truth", "--no-store"]
    result = _silog(data.root, *args, "--no-camera-baseline", data.train)
    assert result.returncode == 0, result.stderr
    text = unwrapped(result.stdout)
    for name in ("constant_velocity", "no_camera", "counterfactual pairs", "plans closer"):
        assert name in text
    assert "1 without a partner variant" in text


def test_training_on_the_evaluated_logs_warns(data: Data) -> None:
    args = ["eval", data.runs, "--run", "cv", "--no-store", "--json"]
    result = _silog(data.root, *args, "--no-camera-baseline", data.runs)
    assert result.returncode == 0, result.stderr
    assert "partly in-sample" in unwrapped(result.stderr)
    assert json.loads(result.stdout)["no_camera_baseline"]["evaluated_sequences_in_training"] == 3


def test_training_logs_without_a_usable_clip_fail_in_one_line(data: Data, tmp_path: Path) -> None:
    bare = tmp_path / "bare.mcap"
    with LogWriter(bare) as log:
        for schema, channel, message in iter_raw_messages(sorted(data.train.glob("*.mcap"))[0]):
            if channel.topic != topics.LABEL_CLIP:
                log.copy_message(schema, channel, message)
    result = _silog(data.root, "eval", data.runs, "--run", "cv", "--no-camera-baseline", bare)
    assert result.returncode == 1
    lines = result.stderr.strip().splitlines()
    assert "--no-camera-baseline: no usable clip in 1 training logs" in unwrapped(lines[-1])
    assert lines[-1].startswith("error:")
