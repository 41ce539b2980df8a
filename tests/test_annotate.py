import json
import subprocess
import sys
from pathlib import Path

import pytest
from mcap.reader import make_reader

from silog.annotate.choice import AnnotatorChoice
from silog.annotate.imported import LabelFileError, load_label_file
from silog.annotate.relabel import relabel_log
from silog.annotate.rules import RulesAnnotator
from silog.converters.wod.convert import ConvertOptions, convert_wod, log_path
from tests.readback import read_log, read_metadata
from tests.wod_builders import sequence_frames, write_shards

SEQ = "abcdef0123456789abcdef0123456789"
SILOG = [sys.executable, "-m", "silog"]


@pytest.fixture
def shards(tmp_path: Path) -> list[Path]:
    return write_shards(tmp_path / "in", sequence_frames(SEQ, 23, start=2), shards=2)


def _labels_file(path: Path, lines: list[object]) -> Path:
    path.write_text("\n".join(x if isinstance(x, str) else json.dumps(x) for x in lines) + "\n")
    return path


def _label(index: int, intent: str | None, **extra) -> dict:
    return {"frame_name": f"{SEQ}-{index:03d}", "intent": intent, **extra}


def test_rules_labels_at_2hz_with_clip_links(tmp_path: Path, shards: list[Path]) -> None:
    convert_wod(shards, ConvertOptions(out_dir=tmp_path / "out"))
    log = read_log(log_path(tmp_path / "out", SEQ))
    clips = [m for _, m in log["/label/clip"]]
    assert [c.frame_index for c in clips] == [5, 10, 15, 20]  # every 5th index: 2 Hz
    assert [t for t, _ in log["/label/clip"]] == [i * 100_000_000 for i in (5, 10, 15, 20)]
    assert [c.clip_index for c in clips] == [0, 1, 2, 3]
    assert [c.previous_clip_index for c in clips] == [-1, 0, 1, 2]
    assert clips[1].previous_frame_name == clips[0].frame_name
    first = clips[0]
    assert (first.lon_action, first.lat_action) == ("maintain_speed", "maintain")
    assert first.intent == "lane_keeping" and first.intent_index == 1
    assert first.annotator == "rules" and first.intent_source == "rules"
    assert first.cot_text.endswith("<INTENT>lane_keeping</INTENT>")
    assert first.cot_text.startswith("Perceive: ") and list(first.vqa) == []
    assert len(first.past.pos_x) == 16 and len(first.future.pos_x) == 20
    assert first.facts.start_speed == pytest.approx(5.0)
    assert read_metadata(log_path(tmp_path / "out", SEQ))["annotation"]["clips"] == "4"


def test_import_annotator_takes_labels_vqa_and_provenance(tmp_path: Path, shards) -> None:
    labels = _labels_file(
        tmp_path / "labels.jsonl",
        [
            _label(
                5,
                "following",
                confidence=0.8,
                cot={
                    "perceive": "A car ahead.",
                    "predict": "It keeps going.",
                    "judge": "Safe gap.",
                    "plan": "Follow it.",
                },
                vqa=[{"category": "counting", "question": "How many cars?", "answer": "One."}],
            ),
            _label(10, "turning_right"),  # contradicts the straight kinematics: overridden
            _label(11, "cruising"),  # not a clip anchor: unused, no warning
        ],
    )
    report = convert_wod(
        shards,
        ConvertOptions(out_dir=tmp_path / "out", annotator=AnnotatorChoice("import", labels)),
    )
    assert report.label_warnings == []
    clips = [m for _, m in read_log(log_path(tmp_path / "out", SEQ))["/label/clip"]]
    assert clips[0].intent == "following" and clips[0].annotator == "import"
    assert clips[0].confidence == pytest.approx(0.8)
    assert clips[0].cot_plan == "Follow it." and clips[0].vqa[0].answer == "One."
    assert clips[0].cot_text.endswith("<INTENT>following</INTENT>")
    overridden = clips[1]
    assert overridden.validator_overrode and overridden.proposed_intent == "turning_right"
    assert overridden.intent == overridden.rule_intent == "lane_keeping"
    assert overridden.intent_source == "rules" and "steer" not in overridden.lat_action
    assert "contradicts lateral action maintain" in overridden.validator_reason
    # Clips the file has no line for are labelled by the rules fallback, and say so.
    assert clips[2].annotator == "rules" and clips[2].intent == "lane_keeping"


def test_label_lines_for_frames_not_in_the_input_are_reported(tmp_path: Path, shards) -> None:
    labels = _labels_file(
        tmp_path / "l.jsonl",
        [
            _label(5, "cruising"),
            _label(99, "cruising"),
            {"frame_name": f"{'0' * 32}-001", "intent": None},
        ],
    )
    report = convert_wod(
        shards,
        ConvertOptions(out_dir=tmp_path / "out", annotator=AnnotatorChoice("import", labels)),
    )
    assert report.label_warnings == [
        f"{labels}:2: frame {SEQ}-099 is not in the input",
        f"{labels}:3: frame {'0' * 32}-001 is not in the input",
    ]


@pytest.mark.parametrize(
    ("line", "message"),
    [
        ("{not json", "not JSON"),
        ("[1, 2]", "expected a JSON object"),
        (json.dumps({"intent": "cruising"}), "frame_name: missing"),
        (
            json.dumps({"frame_name": "nodash", "intent": "cruising"}),
            "is not '<sequence id>-<frame",
        ),
        (json.dumps(_label(5, "flying")), "unknown intent 'flying'"),
        (json.dumps(_label(5, "cruising", confidence=2)), "confidence: must be"),
        (json.dumps(_label(5, "cruising", cot={"perceive": "x"})), "cot: must be an object"),
        (
            json.dumps(
                _label(5, "cruising", vqa=[{"category": "gossip", "question": "q", "answer": "a"}])
            ),
            "unknown VQA category",
        ),
    ],
)
def test_bad_label_lines_name_file_and_line(tmp_path: Path, line: str, message: str) -> None:
    path = _labels_file(tmp_path / "bad.jsonl", [_label(0, "cruising"), "", line])
    with pytest.raises(LabelFileError, match=message) as info:
        load_label_file(path)
    assert info.value.line == 3 and str(info.value).startswith(f"{path}:3: ")


def test_duplicate_label_lines(tmp_path: Path) -> None:
    path = _labels_file(tmp_path / "dup.jsonl", [_label(5, "cruising"), _label(5, "following")])
    with pytest.raises(LabelFileError, match="already labelled on line 1"):
        load_label_file(path)


def test_cli_bad_label_file_fails_before_writing_anything(tmp_path: Path, shards) -> None:
    labels = _labels_file(tmp_path / "bad.jsonl", [_label(5, "cruising"), _label(10, "nope")])
    result = subprocess.run(
        [
            *SILOG,
            "convert",
            "wod",
            str(tmp_path / "in"),
            "--out",
            str(tmp_path / "out"),
            "--annotator",
            "import",
            "--labels",
            str(labels),
        ],
        capture_output=True,
        text=True,
    )
    assert result.returncode == 1
    assert f"{labels}:2: unknown intent 'nope'" in result.stderr
    assert not (tmp_path / "out").exists()
    usage = subprocess.run(
        [
            *SILOG,
            "convert",
            "wod",
            str(tmp_path / "in"),
            "--out",
            str(tmp_path / "out"),
            "--annotator",
            "import",
        ],
        capture_output=True,
        text=True,
    )
    assert usage.returncode == 2 and "needs --labels" in usage.stderr


def _raw_messages(path: Path) -> list[tuple[str, int, int, int, bytes]]:
    with open(path, "rb") as stream:
        return [
            (c.topic, m.log_time, m.publish_time, m.sequence, m.data)
            for _, c, m in make_reader(stream).iter_messages(log_time_order=True)
        ]


def _annotate_with_labels(logs: Path, out: Path, labels: Path) -> subprocess.CompletedProcess:
    command = ["annotate", logs, "--out", out, "--annotator", "import", "--labels", labels]
    return subprocess.run(
        [*SILOG, *map(str, command), "--json"], capture_output=True, text=True, timeout=300
    )


def test_annotate_relabels_into_new_files_and_copies_everything_else_bit_exact(
    tmp_path: Path, shards
) -> None:
    convert_wod(shards, ConvertOptions(out_dir=tmp_path / "logs"))
    original = log_path(tmp_path / "logs", SEQ)
    before = original.read_bytes()
    labels = _labels_file(tmp_path / "l.jsonl", [_label(15, "decelerating")])
    result = _annotate_with_labels(tmp_path / "logs", tmp_path / "relabelled", labels)
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout)["clips"] == 4
    assert original.read_bytes() == before  # the original is untouched
    new = tmp_path / "relabelled" / original.name
    old_other = [m for m in _raw_messages(original) if m[0] != "/label/clip"]
    new_other = [m for m in _raw_messages(new) if m[0] != "/label/clip"]
    assert new_other == old_other
    clips = [m for _, m in read_log(new)["/label/clip"]]
    assert [c.annotator for c in clips] == ["rules", "rules", "import", "rules"]
    assert clips[2].intent == "decelerating" or clips[2].validator_overrode
    metadata = read_metadata(new)
    assert metadata["annotation"]["annotator"] == "import"
    assert metadata["annotation"]["relabelled_from"] == original.name
    assert metadata["wod"] == read_metadata(original)["wod"]


def test_annotate_refuses_to_overwrite_the_original(tmp_path: Path, shards) -> None:
    convert_wod(shards, ConvertOptions(out_dir=tmp_path / "logs"))
    original = log_path(tmp_path / "logs", SEQ)
    with pytest.raises(ValueError, match="overwrite the original"):
        relabel_log(original, original, RulesAnnotator())


def test_info_counts_labels(tmp_path: Path, shards) -> None:
    convert_wod(shards, ConvertOptions(out_dir=tmp_path / "out"))
    result = subprocess.run(
        [*SILOG, "info", str(log_path(tmp_path / "out", SEQ)), "--json"],
        capture_output=True,
        text=True,
        check=True,
    )
    labels = json.loads(result.stdout)["labels"]
    assert labels["intent"] == {"lane_keeping": 4}
    assert labels["lon_action"] == {"maintain_speed": 4}
    assert labels["lat_action"] == {"maintain": 4}
    assert labels["validator"] == {"overridden": 0}


def test_test_split_clips_have_no_kinematics_and_keep_imported_intents(tmp_path: Path) -> None:
    frames = sequence_frames(SEQ, 11)
    for frame in frames:
        frame.future = type(frame.future)()  # the test split carries no future
    shards = write_shards(tmp_path / "in", frames, shards=1, split="test")
    convert_wod(shards, ConvertOptions(out_dir=tmp_path / "rules"))
    rules = [m for _, m in read_log(log_path(tmp_path / "rules", SEQ))["/label/clip"]]
    assert [c.frame_index for c in rules] == [0, 5, 10]
    assert all(not c.has_kinematics and c.intent == "" and c.intent_index == -1 for c in rules)
    assert all(c.lon_action == "" and len(c.future.pos_x) == 0 for c in rules)
    labels = _labels_file(tmp_path / "l.jsonl", [_label(5, "yielding")])
    convert_wod(
        shards,
        ConvertOptions(out_dir=tmp_path / "import", annotator=AnnotatorChoice("import", labels)),
    )
    imported = [m for _, m in read_log(log_path(tmp_path / "import", SEQ))["/label/clip"]]
    assert imported[1].intent == "yielding" and not imported[1].validator_overrode
    assert imported[1].intent_source == "import" and imported[0].intent == ""


def test_annotate_takes_the_sequence_from_the_log_not_its_file_name(tmp_path: Path, shards) -> None:
    convert_wod(shards, ConvertOptions(out_dir=tmp_path / "logs"))
    renamed = tmp_path / "cuts" / "val_cut_1500-2500.mcap"  # as export names its cuts
    renamed.parent.mkdir()
    log_path(tmp_path / "logs", SEQ).rename(renamed)
    labels = _labels_file(tmp_path / "l.jsonl", [_label(15, "decelerating")])
    result = _annotate_with_labels(renamed, tmp_path / "relabelled", labels)
    assert result.returncode == 0, result.stderr
    clips = [m for _, m in read_log(tmp_path / "relabelled" / renamed.name)["/label/clip"]]
    assert [c.annotator for c in clips] == ["rules", "rules", "import", "rules"]
