"""A dataset adapter written against the interface alone (tests/example_adapter.py) converts a
hand-made drive into a log that the commands take as they take a converted WOD-E2E log:
``info``, ``index build``, ``replay``, ``plan`` (an untrained tiny checkpoint) and ``eval``."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner, Result

from silog.cli import main
from silog.converters.interface import WrittenSequence, write_sequences
from silog.log_reader import is_complete_mcap
from silog.logformat import topics
from silog.logformat.log_writer import partial_path
from tests.example_adapter import CONVERTER, ExampleAdapter, ExampleSequence, write_example_drive
from tests.hostile_builders import tiny_checkpoint
from tests.readback import read_log

RUN = "tiny"


def _cli(*args: object) -> Result:
    # catch_exceptions=False: a traceback fails the test instead of passing as exit 1.
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


@pytest.fixture(scope="module")
def converted(tmp_path_factory: pytest.TempPathFactory) -> WrittenSequence:
    root = tmp_path_factory.mktemp("example")
    drive = write_example_drive(root / "data" / "drive-1")
    (written,) = write_sequences(ExampleAdapter([drive]), root / "logs")
    return written


def test_the_log_holds_what_the_dataset_says(converted: WrittenSequence) -> None:
    # 110 frames at 10 Hz; 3.75 s of past and 5 s of future leave frames 38 ... 59.
    assert converted.frames == converted.frames_with_future == 22
    assert converted.images == 3 * 22 and converted.clips == 4
    assert is_complete_mcap(converted.path)
    assert not partial_path(converted.path).exists()
    log = read_log(converted.path)
    states = [state for _, state in log[topics.EGO_STATE]]
    assert [s.frame_name for s in states] == [f"drive-1-{k:03d}" for k in range(38, 60)]
    # The ego speeds up from 5 m/s at 0.5 m/s²: 5 + 0.5 * 3.8 s at frame 38.
    assert states[0].speed == pytest.approx(6.9, abs=0.05)
    assert len(states[0].past.pos_x) == 16 and states[0].past.pos_x[-1] == 0.0
    _, future = log[topics.EGO_FUTURE][0]
    assert len(future.pos_x) == 20 and future.pos_x[-1] > 30.0  # 5 s ahead, forwards


def test_info_index_replay_plan_and_eval_take_the_log(
    converted: WrittenSequence, tmp_path: Path
) -> None:
    log = converted.path
    info = _cli("info", log, "--json")
    assert info.exit_code == 0, info.output
    described = json.loads(info.stdout)
    assert described["sequence_id"] == "drive-1"
    assert described["metadata"]["silog"]["converter"] == CONVERTER
    assert described["metadata"]["silog"]["frame_count"] == "22"
    assert sum(described["labels"]["intent"].values()) == 4

    built = _cli("index", "build", log, "--index", tmp_path / "index")
    assert built.exit_code == 0, built.output
    assert "4 clips" in built.output

    replayed = _cli("replay", log, "--publish", "none", "--rate", "max", "--json")
    assert replayed.exit_code == 0, replayed.output
    assert json.loads(replayed.stdout)["messages"] == described["message_count"]

    checkpoint = tiny_checkpoint(tmp_path / "ckpt", max_text_tokens=8, denoise_steps=1)
    planned = _cli(
        "plan",
        log,
        "--checkpoint",
        checkpoint,
        "--run",
        RUN,
        "--out",
        tmp_path / "planned",
        "--cache-dir",
        tmp_path / "cache",
        "--device",
        "cpu",
        "--json",
    )
    assert planned.exit_code == 0, planned.output
    assert json.loads(planned.stdout)["clips"] == 4

    planned_log = tmp_path / "planned" / log.name
    evaluated = _cli("eval", planned_log, "--run", RUN, "--json")
    assert evaluated.exit_code == 0, evaluated.output
    overall = json.loads(evaluated.stdout)["runs"][RUN]["overall"]
    assert overall["clips"] == 4 and overall["ade5_n"] == 4


def test_a_source_that_fails_leaves_no_log(tmp_path: Path) -> None:
    drive = write_example_drive(tmp_path / "data" / "drive-2", frames=100)
    (drive / "images" / "45_front.jpg").unlink()  # frames 38 ... 49 are written
    with pytest.raises(FileNotFoundError):
        write_sequences(ExampleAdapter([drive]), tmp_path / "logs")
    assert list((tmp_path / "logs").iterdir()) == []
    # A sequence without a frame to write (too short for a past and a future) is no log.
    short = write_example_drive(tmp_path / "data" / "drive-3", frames=40)
    assert write_sequences(ExampleAdapter([short]), tmp_path / "logs") == []
    assert list((tmp_path / "logs").iterdir()) == []
    assert list(ExampleSequence(short).frames()) == []
