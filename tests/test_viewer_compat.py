"""Logs as Foxglove and Lichtblick read them: their own MCAP and ROS 2 libraries, in Node."""

import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from silog.converters.wod.convert import ConvertOptions, convert_wod, log_path
from tests.wod_builders import sequence_frames, write_shards

CHECK = Path(__file__).resolve().parent.parent / "tools" / "viewer_check"
SEQ = "5" * 32


def _require_node() -> str:
    node = shutil.which("node")
    ready = node is not None and (CHECK / "node_modules" / "@mcap" / "core").is_dir()
    if not ready:
        if os.environ.get("CI"):
            pytest.fail("CI must run the viewer check: node and `bash scripts/setup.sh` needed")
        pytest.skip("node or tools/viewer_check/node_modules missing (run scripts/setup.sh)")
    return node


@pytest.mark.parametrize("compression", ["lz4", "zstd", "none"])
def test_viewer_libraries_decode_every_message_and_connect_every_frame(
    tmp_path: Path, compression: str
) -> None:
    node = _require_node()
    frames = sequence_frames(SEQ, 6)
    convert_wod(
        write_shards(tmp_path / "in", frames, shards=2),
        ConvertOptions(out_dir=tmp_path / "out", compression=compression),
    )
    result = subprocess.run(
        [node, str(CHECK / "check.mjs"), str(log_path(tmp_path / "out", SEQ))],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary["jpegImages"] == 6 * 8
    assert summary["counts"]["/ego/future_path"] == 6
    assert {"base_link", "camera_front_optical", "camera_rear_optical"} <= set(summary["frames"])


def test_viewer_check_catches_a_disconnected_frame(tmp_path: Path) -> None:
    """The check itself can fail: a log without /tf_static leaves camera frames dangling."""
    node = _require_node()
    from silog.logformat.log_writer import LogWriter
    from silog.logformat.messages import message_class
    from silog.logformat.ros_builders import header

    path = tmp_path / "dangling.mcap"
    with LogWriter(path) as log:
        image = message_class("sensor_msgs/msg/CompressedImage")
        log.write(
            "/camera/front/image",
            "sensor_msgs/msg/CompressedImage",
            0,
            image(
                header=header(0, "camera_front_optical"),
                format="jpeg",
                data=np.frombuffer(b"\xff\xd8\xff", dtype=np.uint8),
            ),
        )
    result = subprocess.run(
        [node, str(CHECK / "check.mjs"), str(path)], capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 1 and "not connected" in result.stderr
