import json
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from silog.cli import main
from silog.converters.wod.convert import ConvertOptions, convert_wod, log_path
from tests.cli_helpers import command_paths
from tests.wod_builders import sequence_frames, write_shards

SEQ = "00112233445566778899aabbccddeeff"


@pytest.mark.parametrize("command", [(), *command_paths(main)], ids=" ".join)
def test_every_command_has_help(command: tuple[str, ...]) -> None:
    result = CliRunner().invoke(main, [*command, "--help"])
    assert result.exit_code == 0, result.output
    assert "Usage:" in result.output


@pytest.fixture(scope="module")
def converted_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("info")
    shards = write_shards(root / "in", sequence_frames(SEQ, 21, start=8), shards=2)
    convert_wod(shards, ConvertOptions(out_dir=root / "out"))
    return log_path(root / "out", SEQ)


def test_info_json(converted_log: Path) -> None:
    result = subprocess.run(
        [sys.executable, "-m", "silog", "info", str(converted_log), "--json"],
        capture_output=True,
        text=True,
        check=True,
    )
    info = json.loads(result.stdout)
    assert info["sequence_id"] == SEQ
    assert info["start_ns"] == 800_000_000 and info["end_ns"] == 2_800_000_000
    assert info["duration_s"] == pytest.approx(2.0)
    topics = {t["topic"]: t for t in info["topics"]}
    assert topics["/camera/front/image"]["count"] == 21
    assert topics["/camera/front/image"]["rate_hz"] == pytest.approx(10.0)
    assert topics["/camera/front/image"]["type"] == "sensor_msgs/msg/CompressedImage"
    assert topics["/tf_static"]["count"] == 1
    # Rates over each topic's own span: 2 Hz clips between 1.0 s and 2.5 s, not the log's 2 s.
    assert topics["/label/clip"]["count"] == 4
    assert topics["/label/clip"]["rate_hz"] == pytest.approx(2.0)
    assert info["metadata"]["wod"]["split"] == "val"


def test_info_table(converted_log: Path) -> None:
    result = CliRunner().invoke(main, ["info", str(converted_log)])
    assert result.exit_code == 0
    assert SEQ in result.output and "/ego/future_path" in result.output
    assert "nav_msgs/msg/Path" in result.output


def test_info_on_a_broken_file_fails_clearly(tmp_path: Path, converted_log: Path) -> None:
    """A log cut short is read up to its cut with a warning (exit 3); a file that is not MCAP
    at all is one line and exit 1."""
    truncated = tmp_path / "cut.mcap"
    truncated.write_bytes(converted_log.read_bytes()[:5000])
    result = subprocess.run(
        [sys.executable, "-m", "silog", "info", str(truncated)], capture_output=True, text=True
    )
    assert result.returncode == 3, result.stderr
    assert "cut short at byte" in result.stderr and str(truncated) in result.stderr
    assert "Traceback" not in result.stderr
    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(b"not an mcap file at all")
    result = subprocess.run(
        [sys.executable, "-m", "silog", "info", str(garbage)], capture_output=True, text=True
    )
    assert result.returncode == 1
    assert "not an MCAP file" in result.stderr and str(garbage) in result.stderr
