"""CLI audit: unwritable outputs, query and annotate exit codes, label file warnings, VLM
fallbacks and readable reports, on small logs made by the tool itself."""

from __future__ import annotations

import errno
import json
import os
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import click
import pytest
from click.testing import CliRunner

from silog.cli import main
from silog.replay.zenoh_config import free_loopback_port
from silog.windows import write_windows
from tests.cli_helpers import unwrapped
from tests.rosbag_builders import write_bag, write_mapping

SILOG = [sys.executable, "-m", "silog"]
CPU = ("--device", "cpu")


def _silog(*args: Any) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if "proxy" not in k.lower()}  # VLM on loopback
    return subprocess.run(
        [*SILOG, *map(str, args)], capture_output=True, text=True, env=env, timeout=120
    )


def _ok(*args: Any) -> subprocess.CompletedProcess[str]:
    result = _silog(*args)
    assert result.returncode == 0, result.stderr
    return result


@dataclass(frozen=True)
class Data:
    root: Path
    shards: Path
    logs: Path
    index: Path
    checkpoint: Path
    cache: Path
    bag: Path
    mapping: Path
    sequences: list[str]

    @property
    def ground_truth(self) -> list[str]:
        return (self.shards / "val_silog_ground_truth.jsonl").read_text().splitlines()


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> Data:
    root = tmp_path_factory.mktemp("audit")
    shards, logs, index = root / "shards", root / "logs", root / "index"
    checkpoint, cache = root / "ckpt", root / "cache"
    synth = ["synth", "wod", "--out", shards, "--sequences", 2, "--seed", 1, "--frames", 30]
    _ok(*synth, "--image-size", "64x48")
    _ok("convert", "wod", shards, "--out", logs)
    _ok("index", "build", logs, "--index", index)
    train = ["train", logs, "--out", checkpoint, "--preset", "tiny", "--epochs", 1]
    _ok(*train, "--cache-dir", cache, *CPU)
    bag, _ = write_bag(root / "bag", "ros1")
    mapping = write_mapping(root / "mapping.yaml")
    (root / "afile").write_text("not a directory\n")
    sequences = sorted(p.stem for p in logs.glob("*.mcap"))
    return Data(root, shards, logs, index, checkpoint, cache, bag, mapping, sequences)


# --- 1. an output that cannot be created --------------------------------------------------


def _unwritable_command(d: Data, case: str, blocked: Path) -> list[Any]:
    planner = ["--cache-dir", d.cache, *CPU]
    commands = {
        "index build --index": ["index", "build", d.logs, "--index", blocked],
        "synth wod --out": ["synth", "wod", "--out", blocked, "--sequences", 1, "--frames", 10],
        "convert wod --out": ["convert", "wod", d.shards, "--out", blocked],
        "convert rosbag --out": ["convert", "rosbag", d.bag, "--out", blocked, "--map", d.mapping],
        "annotate --out": ["annotate", d.logs, "--out", blocked],
        "plan --out": [
            *("plan", d.logs, "--checkpoint", d.checkpoint, "--run", "r"),
            *("--out", blocked, *planner),
        ],
        "train --out": ["train", d.logs, "--out", blocked, "--preset", "tiny", *planner],
        "train --cache-dir": [
            *("train", d.logs, "--out", d.root / "unused", "--preset", "tiny"),
            *("--cache-dir", blocked, *CPU),
        ],
        "distill --out": ["distill", "--teacher", d.checkpoint, "--out", blocked, *planner],
        "query --windows-out": ["query", "true", "--index", d.index, "--windows-out", blocked],
    }
    return commands[case]


UNWRITABLE = (
    "index build --index",
    "synth wod --out",
    "convert wod --out",
    "convert rosbag --out",
    "annotate --out",
    "plan --out",
    "train --out",
    "train --cache-dir",
    "distill --out",
    "query --windows-out",
)


@pytest.mark.parametrize("case", UNWRITABLE)
def test_an_output_under_a_regular_file_is_a_one_line_error(data: Data, case: str) -> None:
    afile = data.root / "afile"
    blocked = afile / "x.jsonl" if case.startswith("query") else afile / "x"
    result = _silog(*_unwritable_command(data, case, blocked))
    assert result.returncode == 1, result.stderr
    assert "Traceback" not in result.stderr
    errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1, result.stderr
    # The path named is the one given, or for a file the directory that is in its way.
    assert errors[0].startswith(f"error: cannot write {afile}"), errors[0]
    assert "directory" in errors[0] or "File exists" in errors[0]
    assert afile.read_text() == "not a directory\n"
    assert not (data.root / "unused").exists()


def test_the_handler_takes_only_os_errors_that_name_a_file() -> None:
    group = type(main)(name="t")

    @group.command()
    @click.argument("kind")
    def boom(kind: str) -> None:
        if kind == "named":
            raise NotADirectoryError(errno.ENOTDIR, os.strerror(errno.ENOTDIR), "/x/out")
        if kind == "unnamed":
            raise OSError(errno.EIO, "I/O error")
        if kind == "bug":
            raise KeyError("k")
        raise KeyboardInterrupt

    named = CliRunner().invoke(group, ["boom", "named"])
    assert named.exit_code == 1 and isinstance(named.exception, SystemExit)
    assert unwrapped(named.output) == "error: cannot write /x/out: Not a directory"
    unnamed = CliRunner().invoke(group, ["boom", "unnamed"])
    assert type(unnamed.exception) is OSError  # not swallowed: a traceback as before
    assert isinstance(CliRunner().invoke(group, ["boom", "bug"]).exception, KeyError)
    interrupted = CliRunner().invoke(group, ["boom", "stop"])
    assert interrupted.exit_code == 1 and "Aborted!" in interrupted.output


def test_describe_os_error(tmp_path: Path) -> None:
    from silog.cli.common import describe_os_error

    denied = PermissionError(errno.EACCES, "Permission denied", str(tmp_path / "new"))
    assert describe_os_error(denied) == f"cannot write {tmp_path / 'new'}: Permission denied"
    full = OSError(errno.ENOSPC, "No space left on device", "/d/f", None, "/d/g")
    assert describe_os_error(full) == "cannot write /d/f -> /d/g: No space left on device"
    gone = FileNotFoundError(errno.ENOENT, "No such file or directory", "/nope")
    assert describe_os_error(gone) == "cannot access /nope: No such file or directory"


# --- 2. query exit codes and table cells -------------------------------------------------


@pytest.mark.parametrize(
    ("args", "code", "message"),
    [
        (["intent=="], 2, "syntax error"),
        (["--sql", "SELEC 1"], 2, "syntax error"),
        (["true", "--run", "nope"], 2, "no evaluated run 'nope'"),
        (["clip_index < 0"], 1, "0 rows"),
    ],
)
def test_query_exit_codes(data: Data, args: list[str], code: int, message: str) -> None:
    result = _silog("query", *args, "--index", data.index)
    assert result.returncode == code, result.stderr
    assert message in unwrapped(result.stderr) and "Traceback" not in result.stderr


def test_query_without_an_index_is_a_usage_error(data: Data) -> None:
    result = _silog("query", "true", "--index", data.root / "no-index")
    assert result.returncode == 2
    assert "run `silog index build` first" in result.stderr


def test_query_table_shows_null_as_a_dash_and_counts_one_row(data: Data) -> None:
    result = _silog("query", "--sql", "SELECT 1 AS a, NULL AS b", "--index", data.index)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == ["a", "b", "1", "-"]
    assert result.stderr.splitlines()[-1] == "1 row"
    two = _silog("query", "clip_index = 0", "--index", data.index)
    assert two.returncode == 0 and two.stderr.splitlines()[-1] == "2 rows"
    assert "None" not in two.stdout


def test_query_table_prints_values_as_they_are(data: Data) -> None:
    """Text that looks like rich markup is printed, not interpreted (a closing tag with no
    opening one used to end the table with a MarkupError)."""
    sql = "SELECT '[/x] closing' AS a, '[bold]b[/bold]' AS bb"
    result = _silog("query", "--sql", sql, "--index", data.index)
    assert result.returncode == 0, result.stderr
    assert result.stdout.splitlines() == ["a             bb", "[/x] closing  [bold]b[/bold]"]


# --- 3./4. annotate: no logs, label files that match in part or not at all ---------------


def test_annotate_a_folder_without_logs_is_a_usage_error(data: Data) -> None:
    empty = data.root / "empty"
    empty.mkdir(exist_ok=True)
    result = _silog("annotate", empty, "--out", data.root / "empty-out")
    assert result.returncode == 2
    assert f"no .mcap logs found in {empty}" in unwrapped(result.stderr)
    assert not (data.root / "empty-out").exists()


def _moved(line: str, frame: int) -> str:
    """A ground-truth line renamed to another frame of the same sequence."""
    record = json.loads(line)
    record["frame_name"] = f"{record['frame_name'].rsplit('-', 1)[0]}-{frame:03d}"
    return json.dumps(record)


def _annotate_import(data: Data, name: str, lines: list[str], *extra: str) -> Any:
    labels = data.root / f"{name}.jsonl"
    labels.write_text("\n".join(lines) + "\n")
    out = data.root / f"{name}-out"
    args = ["annotate", data.logs, "--out", out, "--annotator", "import", "--labels", labels]
    return labels, out, _silog(*args, *extra)


def test_annotate_lists_label_lines_for_frames_the_logs_lack(data: Data) -> None:
    truth = data.ground_truth
    lines = [*truth[:3], _moved(truth[0], 900), _moved(truth[1], 901)]
    labels, _, result = _annotate_import(data, "partial", lines)
    assert result.returncode == 0, result.stderr  # warnings, as convert wod gives
    sequence = json.loads(truth[0])["frame_name"].rsplit("-", 1)[0]
    text = unwrapped(result.stderr)
    assert f"label {labels}:4: frame {sequence}-900 is not in the input" in text
    assert f"label {labels}:5: frame {sequence}-901 is not in the input" in text
    assert "labelled by the rules: no label line" in text
    _, _, as_json = _annotate_import(data, "partial-json", lines, "--json")
    summary = json.loads(as_json.stdout)
    assert [w.split(": ", 1)[1] for w in summary["label_warnings"]] == [
        f"frame {sequence}-900 is not in the input",
        f"frame {sequence}-901 is not in the input",
    ]
    assert summary["fell_back_to_rules"] == summary["clips"] - 1  # frame 0 is a clip


def test_annotate_with_labels_of_other_sequences_fails_before_writing(data: Data) -> None:
    other = [line.replace(data.sequences[0], "f" * 32) for line in data.ground_truth]
    other = [line for line in other if "f" * 32 in line]
    labels, out, result = _annotate_import(data, "other", other)
    assert result.returncode == 1
    assert f"no line of {labels} is for the sequences of these logs" in unwrapped(result.stderr)
    assert not out.exists()


def test_annotate_with_labels_matching_no_frame_fails(data: Data) -> None:
    lines = [_moved(line, 900 + i) for i, line in enumerate(data.ground_truth[:3])]
    labels, _, result = _annotate_import(data, "frames", lines)
    assert result.returncode == 1
    text = unwrapped(result.stderr)
    assert f"no line of {labels} names a frame of these logs" in text
    assert text.count("is not in the input") == 3


# --- 5. a VLM that never answers ---------------------------------------------------------


def _unreachable_vlm() -> list[str]:
    """VLM annotator options naming a loopback port nothing listens on."""
    url = f"http://127.0.0.1:{free_loopback_port()}/v1"
    options = ["--annotator", "vlm", "--vlm-base-url", url, "--vlm-model", "m"]
    return [*options, "--vlm-retries", "0", "--vlm-timeout", "5"]


def test_annotate_with_an_unreachable_vlm_counts_the_fallbacks_and_exits_3(data: Data) -> None:
    vlm = _unreachable_vlm()
    result = _silog("annotate", data.logs, "--out", data.root / "vlm", *vlm)
    assert result.returncode == 3, result.stderr
    text = unwrapped(result.stderr)
    assert text.count("falls back to rules") == 14  # the per-clip lines stay
    assert "14 clips (14 labelled by the rules: the VLM gave no answer)" in text
    as_json = _silog("annotate", data.logs, "--out", data.root / "vlm-json", *vlm, "--json")
    assert as_json.returncode == 3
    summary = json.loads(as_json.stdout)
    assert summary["fell_back_to_rules"] == summary["clips"] == 14


# --- 6. readable reports -----------------------------------------------------------------


def test_convert_wod_counts_skipped_input_in_words(data: Data) -> None:
    bad = data.root / "bad-shards"
    shutil.copytree(data.shards, bad)
    shard = sorted(bad.glob("*.tfrecord-*"))[0]
    shard.write_bytes(shard.read_bytes()[: shard.stat().st_size // 2])
    result = _silog("convert", "wod", bad, "--out", data.root / "bad-logs")
    assert result.returncode == 3, result.stderr
    line = next(x for x in result.stderr.splitlines() if x.startswith("skipped input"))
    assert re.fullmatch(r"skipped input: \d+ [a-z_]+(, \d+ [a-z_]+)*", line), line
    assert "1 truncated" in line


def test_distill_prints_no_torch_warning(data: Data) -> None:
    args = ["distill", "--teacher", data.checkpoint, "--out", data.root / "distilled"]
    result = _ok(*args, "--epochs", 1, "--cache-dir", data.cache, *CPU)
    assert "Warning" not in result.stderr and "detach" not in result.stderr
    # Student and teacher are compared on the teacher's own held-out log, and the summary
    # prints a distance, never nan.
    assert not re.search(r"\bnan\b", result.stderr)
    assert "apart on held-out clips" in unwrapped(result.stderr)


def test_convert_rosbag_out_with_a_slash_on_a_file_is_refused(data: Data, tmp_path: Path) -> None:
    afile = tmp_path / "afile"  # its own: the module's afile is asserted unchanged elsewhere
    afile.write_text("keep me\n")
    result = _silog("convert", "rosbag", data.bag, "--out", f"{afile}/", "--map", data.mapping)
    assert result.returncode == 2, result.stderr
    assert "names a folder" in unwrapped(result.stderr)
    assert afile.read_text() == "keep me\n"


def test_a_long_error_stays_on_one_line(data: Data) -> None:
    deep = data.root / ("a-rather-long-folder-name-" * 8) / "missing.mcap"
    windows = data.root / "deep_windows.jsonl"
    write_windows(windows, [{"log": str(deep), "t_start": 0.0, "t_end": 1.0}])
    result = _silog("export", "--windows", windows, "--out", data.root / "deep_cuts")
    assert result.returncode == 1, result.stderr
    errors = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(errors) == 1 and str(deep) in errors[0], result.stderr


def test_convert_with_labels_matching_no_frame_fails(data: Data) -> None:
    labels = data.root / "convert-frames.jsonl"
    moved = [_moved(line, 900 + i) for i, line in enumerate(data.ground_truth[:3])]
    labels.write_text("\n".join(moved) + "\n")
    out = data.root / "convert-frames-out"
    args = ["convert", "wod", data.shards, "--out", out, "--annotator", "import"]
    result = _silog(*args, "--labels", labels)
    assert result.returncode == 1, result.stderr
    assert f"no line of {labels} names a frame of these shards" in unwrapped(result.stderr)


def test_convert_with_an_unreachable_vlm_counts_the_fallbacks_and_exits_3(data: Data) -> None:
    vlm = _unreachable_vlm()
    out = data.root / "convert-vlm"
    result = _silog("convert", "wod", data.shards, "--out", out, *vlm, "--json")
    assert result.returncode == 3, result.stderr
    report = json.loads(result.stdout)
    clips = sum(n for key, n in report["label_counts"].items() if key.startswith("intent:"))
    assert report["fell_back_to_rules"] == clips > 0
    rules = _silog("convert", "wod", data.shards, "--out", data.root / "convert-rules", "--json")
    assert rules.returncode == 0 and json.loads(rules.stdout)["fell_back_to_rules"] == 0
