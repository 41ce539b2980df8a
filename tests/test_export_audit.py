"""`silog export` (windows) and `silog export rosbag2` through the real CLI on real logs: cuts of
logs that share a name (logs/val and logs/val-gt of one sequence) never overwrite each other,
windows with nothing of their log inside are skipped with a warning and exit 3 (1 when nothing
is left), a missing log is named as missing before anything is written, and the README's
rosbag2 examples run one after another."""

from __future__ import annotations

import json
import re
import shutil
from itertools import pairwise
from pathlib import Path

import pytest
from click.testing import CliRunner, Result

from silog.cli import main
from silog.log_reader import iter_raw_messages
from silog.windows import write_windows
from tests.readback import read_metadata

README = Path(__file__).resolve().parent.parent / "README.md"


def _cli(*args: str) -> Result:
    return CliRunner().invoke(main, list(args), catch_exceptions=False)


def _ok(*args: str) -> Result:
    result = _cli(*args)
    assert result.exit_code == 0, result.output
    return result


@pytest.fixture(scope="module")
def root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The README's pipeline, small: two val sequences converted to logs/val, relabelled into
    logs/val-gt, both indexed together, every clip queried as windows."""
    root = tmp_path_factory.mktemp("export-audit")
    data, logs = root / "data", root / "logs"
    _ok("synth", "wod", "--out", str(data), "--split", "val", "--sequences", "2", "--seed", "1",
        "--frames", "20", "--image-size", "160x120")  # fmt: skip
    _ok("convert", "wod", str(data), "--out", str(logs / "val"))
    (labels,) = data.glob("*_silog_ground_truth.jsonl")
    _ok("annotate", str(logs / "val"), "--out", str(logs / "val-gt"), "--annotator", "import",
        "--labels", str(labels))  # fmt: skip
    _ok("index", "build", str(logs), "--index", str(root / "idx"))
    _ok("query", "true", "--index", str(root / "idx"), "--windows-out", str(root / "w.jsonl"))
    return root


def _logs(root: Path, folder: str) -> list[Path]:
    return sorted((root / "logs" / folder).glob("*.mcap"))


def _write_windows(path: Path, windows: list[tuple[Path, float, float]]) -> Path:
    write_windows(path, [{"log": str(p), "t_start": a, "t_end": b} for p, a, b in windows])
    return path


def _export(windows: Path, out: Path, *args: str) -> Result:
    return _cli("export", "--windows", str(windows), "--out", str(out), *args)


def _message_times(log: Path) -> list[int]:
    return [message.log_time for _, _, message in iter_raw_messages(log)]


def test_cuts_of_logs_sharing_a_name_never_overwrite_each_other(root: Path, tmp_path: Path) -> None:
    windows = [json.loads(line) for line in (root / "w.jsonl").read_text().splitlines()]
    logs = {Path(w["log"]) for w in windows}
    assert len(logs) == 4 and len({log.stem for log in logs}) == 2  # the collision exists

    out = tmp_path / "cuts"
    result = _export(root / "w.jsonl", out, "--json")
    assert result.exit_code == 0, result.output
    cuts = json.loads(result.stdout)
    on_disk = sorted(p.name for p in out.iterdir())
    assert len(cuts) == len(on_disk) == len(logs)  # one per log: every clip of a log merges
    assert sorted(Path(c["path"]).name for c in cuts) == on_disk
    for cut in cuts:
        log = Path(cut["log"])
        assert Path(cut["path"]).name.startswith(f"{log.parent.name}_{log.stem}_")
        assert read_metadata(Path(cut["path"]))["export"]["source"] == str(log)

    human = _export(root / "w.jsonl", tmp_path / "human")
    assert human.exit_code == 0
    assert f"{len(windows)} windows -> {len(logs)} files" in human.stderr
    assert len(list((tmp_path / "human").iterdir())) == len(logs)


def test_names_stay_as_before_without_a_collision(root: Path, tmp_path: Path) -> None:
    log = _logs(root, "val")[0]
    windows = _write_windows(tmp_path / "w.jsonl", [(log, 0.5, 1.0), (log, 1.2, 1.5)])
    result = _export(windows, tmp_path / "cuts")
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in (tmp_path / "cuts").iterdir()) == [
        f"{log.stem}_00000500-00001000.mcap",
        f"{log.stem}_00001200-00001500.mcap",
    ]


def test_windows_equal_to_the_millisecond_get_their_own_files(root: Path, tmp_path: Path) -> None:
    log = _logs(root, "val")[0]
    windows = _write_windows(
        tmp_path / "w.jsonl",
        [(log, 0.5, 1.0), (log, 0.5001, 1.0002), (log, 0.5, 1.0)],  # the last is a duplicate
    )
    result = _export(windows, tmp_path / "cuts", "--no-merge", "--json")
    assert result.exit_code == 0, result.output
    cuts = json.loads(result.stdout)
    assert sorted(p.name for p in (tmp_path / "cuts").iterdir()) == [
        f"{log.stem}_00000500-00001000.mcap",
        f"{log.stem}_00000500-00001000_2.mcap",
    ]
    assert sorted(Path(c["path"]).name for c in cuts) == sorted(
        p.name for p in (tmp_path / "cuts").iterdir()
    )
    assert {(c["t_start"], c["t_end"]) for c in cuts} == {(0.5, 1.0), (0.5001, 1.0002)}


def test_windows_with_nothing_inside_are_skipped(root: Path, tmp_path: Path) -> None:
    log = _logs(root, "val")[0]
    times = _message_times(log)
    last = times[-1] / 1e9
    # The widest gap between two messages, shrunk: inside the log, yet holding no message.
    a, b = max(pairwise(sorted(set(times))), key=lambda pair: pair[1] - pair[0])
    gap = ((a + 1_000_000) / 1e9, (b - 1_000_000) / 1e9)
    assert gap[0] < gap[1]
    windows = _write_windows(
        tmp_path / "w.jsonl",
        [(log, 0.5, 1.0), (log, last + 10, last + 20), (log, *gap)],
    )
    out = tmp_path / "cuts"
    result = _export(windows, out, "--pre-roll", "0.5")
    assert result.exit_code == 3, result.output
    assert [p.name for p in out.iterdir()] == [f"{log.stem}_00000500-00001000.mcap"]
    warnings = [line for line in result.stderr.splitlines() if line.startswith("warning:")]
    past, empty = sorted(warnings, key=lambda line: "past the end" not in line)
    assert "past the end of its log" in past and f"[{last + 10:.3f}, {last + 20:.3f}]" in past
    assert "no message of its log inside it" in empty and f"[{gap[0]:.3f}," in empty
    assert "3 windows -> 1 files" in result.stderr and "2 skipped" in result.stderr

    as_json = _export(windows, tmp_path / "json", "--json")
    assert as_json.exit_code == 3
    assert [Path(c["path"]).name for c in json.loads(as_json.stdout)] == [
        f"{log.stem}_00000500-00001000.mcap"
    ]

    only_past = _write_windows(tmp_path / "past.jsonl", [(log, last + 10, last + 20)])
    nothing = _export(only_past, tmp_path / "none")
    assert nothing.exit_code == 1
    assert "past the end of its log" in nothing.stderr
    assert "error: nothing exported" in nothing.stderr
    assert not (tmp_path / "none").exists()


def test_a_missing_log_is_named_before_anything_is_written(root: Path, tmp_path: Path) -> None:
    """A window's log that is missing is skipped with a line naming it (exit 3); with
    --strict the export stops on it before any file is written (exit 1)."""
    log = _logs(root, "val")[0]
    missing = tmp_path / "gone" / log.name
    windows = _write_windows(tmp_path / "w.jsonl", [(log, 0.5, 1.0), (missing, 0.5, 1.0)])
    result = _export(windows, tmp_path / "cuts", "--strict")
    assert result.exit_code == 1
    assert result.stderr.strip() == f"error: {missing}: does not exist"
    assert not (tmp_path / "cuts").exists()
    result = _export(windows, tmp_path / "cuts")
    assert result.exit_code == 3
    assert f"skipped {missing}: does not exist" in result.stderr
    assert [p.name for p in (tmp_path / "cuts").iterdir()] == [f"{log.stem}_00000500-00001000.mcap"]


def _readme_rosbag2_examples(sequence_id: str) -> list[list[str]]:
    """The README's `silog export rosbag2 logs/val...` commands, ready to run in a folder
    holding ``logs/val``."""
    commands = re.findall(r"^silog (export rosbag2 logs/val[ /].*)$", README.read_text(), re.M)
    assert len(commands) >= 2
    return [c.replace("<sequence id>", sequence_id).replace("'", "").split() for c in commands]


def test_readme_rosbag2_examples_run_one_after_another(
    root: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    sequence_id = _logs(root, "val")[0].stem
    (tmp_path / "logs").mkdir()
    (tmp_path / "logs" / "val").symlink_to(root / "logs" / "val")
    monkeypatch.chdir(tmp_path)
    examples = _readme_rosbag2_examples(sequence_id)
    outs = [args[args.index("--out") + 1] for args in examples]
    for args in examples:
        result = _cli(*args)
        assert result.exit_code == 0, (args, result.output)
        if "--json" in args:
            assert json.loads(result.stdout)["bags"]
    assert all((tmp_path / out).is_dir() for out in outs)

    # Run again, each collides with its own bag: one clear error line, no JSON half-written.
    again = _cli(*next(args for args in examples if "--json" in args))
    assert again.exit_code == 1
    (line,) = [line for line in again.stderr.splitlines() if line.strip()]
    assert line.startswith("error: output exists already") and "--out" in line
    assert again.stdout == ""


def test_many_existing_bags_still_make_one_error_line(
    root: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    Path("logs").mkdir()
    for number in range(4):
        for log in _logs(root, "val"):
            shutil.copy(log, Path("logs", f"{log.stem}-{number}.mcap"))  # links count once
    args = ("export", "rosbag2", "logs", "--out", "bags", "--topics", "^/tf_static$")
    _ok(*args)
    again = _cli(*args)
    assert again.exit_code == 1
    (line,) = [line for line in again.stderr.splitlines() if line.strip()]
    first = sorted(Path("bags").iterdir())[0]
    assert line == f"error: output exists already, not overwriting: {first} and 7 more; " + (
        "choose another --out"
    )
