"""Hand-built WOD-E2E frames and shards for tests that need exact control over the bytes."""

from __future__ import annotations

import io
import random
from pathlib import Path

import numpy as np
from PIL import Image

from silog.converters.wod.codec import encode_frame
from silog.converters.wod.frame import CameraCalibration, CameraImage, CameraName, WodFrame
from silog.converters.wod.splits import shard_name
from silog.converters.wod.tfrecord import encode_record
from silog.logformat.frames import RouteIntent, frame_name
from silog.logformat.trajectory import TrajectoryStates

CAMERAS = [c for c in CameraName if c is not CameraName.UNKNOWN]


def jpeg(color: tuple[int, int, int], size: tuple[int, int] = (32, 36)) -> bytes:
    buffer = io.BytesIO()
    Image.new("RGB", size, color).save(buffer, "JPEG")
    return buffer.getvalue()


def calibration(camera: CameraName) -> CameraCalibration:
    extrinsic = np.eye(4)
    yaw = {1: 0, 2: 45, 3: -45, 4: 90, 5: -90, 6: 135, 7: 180, 8: -135}[int(camera)]
    c, s = np.cos(np.radians(yaw)), np.sin(np.radians(yaw))
    extrinsic[:2, :2] = [[c, -s], [s, c]]
    extrinsic[:3, 3] = [1.5, 0.1 * int(camera), 2.0]
    return CameraCalibration(
        camera,
        [40.0 + camera, 41.0, 16.0, 18.0, -0.1, 0.01, 0.001, -0.002, 0.0003],
        extrinsic,
        32,
        36,
        2,
    )


def straight_frame(sequence_id: str, index: int, speed: float = 5.0) -> WodFrame:
    """A frame of an ego driving straight at ``speed`` m/s; images coloured by index."""
    past_t = (np.arange(16) - 15) * 0.25
    future_t = np.arange(1, 21) * 0.25
    past = TrajectoryStates(
        pos_x=past_t * speed,
        pos_y=np.zeros(16),
        vel_x=np.full(16, speed),
        vel_y=np.zeros(16),
        accel_x=np.zeros(16),
        accel_y=np.zeros(16),
    )
    future = TrajectoryStates(
        pos_x=future_t * speed, pos_y=future_t * 0.01, pos_z=np.full(20, 0.02)
    )
    return WodFrame(
        name=frame_name(sequence_id, index),
        images=[CameraImage(c, jpeg((index * 7 % 256, int(c) * 30, 90))) for c in CAMERAS],
        # Reversed on purpose: images must be matched to calibrations by name.
        calibrations=[calibration(c) for c in reversed(CAMERAS)],
        past=past,
        future=future,
        intent=RouteIntent.GO_LEFT,
    )


def write_shards(
    directory: Path, frames: list[WodFrame], shards: int = 3, seed: int = 0, split: str = "val"
) -> list[Path]:
    """Frames shuffled across ``shards`` shard files, as the released splits are."""
    directory.mkdir(parents=True, exist_ok=True)
    records = [encode_record(encode_frame(f)) for f in frames]
    random.Random(seed).shuffle(records)
    paths = []
    for number in range(shards):
        path = directory / shard_name(split, number, shards)
        path.write_bytes(b"".join(records[number::shards]))
        paths.append(path)
    return paths


def sequence_frames(sequence_id: str, count: int, start: int = 0) -> list[WodFrame]:
    return [straight_frame(sequence_id, i) for i in range(start, start + count)]
