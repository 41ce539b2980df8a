"""An example dataset adapter (docs/ADAPTERS.md), and a tiny hand-made dataset for it.

The dataset: one folder a drive, named by its sequence id, holding ``frames.csv`` (one row a
frame at 10 Hz: ``index``, the ego pose ``x``, ``y`` in metres and ``yaw`` in radians in a fixed
world frame, and the routing command ``route``, a :class:`RouteIntent` name) and
``images/<index>_<camera>.jpg`` for the three front cameras. The adapter derives each frame's
4 Hz past and 5 s future from the poses, by linear interpolation, in the frame's own ego
frame, and leaves out the frames that have less than 3.75 s of poses before them or 5 s after
them (a dataset that knows no future for its last frames writes them with ``future=None``).

A real adapter lives in ``converters/<dataset>/`` and is called from the command line; this one
lives in the tests, which convert with :func:`~silog.converters.interface.write_sequences`.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
from PIL import Image

from silog.converters.interface import (
    CameraImage,
    EgoPose,
    Frame,
    SequenceMetadata,
    SequenceSource,
)
from silog.logformat.clips import FRONT_CAMERAS, is_clip_anchor
from silog.logformat.frames import RouteIntent, frame_name
from silog.logformat.trajectory import FUTURE_STEPS, PAST_STEPS, STATE_RATE_HZ, TrajectoryStates

CONVERTER = "tests.example_adapter"
FRAME_PERIOD_S = 0.1
STATE_STEP_S = 1.0 / STATE_RATE_HZ


class ExampleAdapter:
    """The drives in ``folders``, one sequence each."""

    def __init__(self, folders: Sequence[Path]) -> None:
        self.folders = list(folders)

    def sequences(self) -> Iterator[SequenceSource]:
        for folder in self.folders:
            yield ExampleSequence(folder)


class ExampleSequence:
    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.sequence_id = folder.name
        with open(folder / "frames.csv", newline="") as stream:
            rows = list(csv.DictReader(stream))
        self.index = np.array([int(r["index"]) for r in rows])
        self.t = self.index * FRAME_PERIOD_S
        self.x = np.array([float(r["x"]) for r in rows])
        self.y = np.array([float(r["y"]) for r in rows])
        self.yaw = np.unwrap([float(r["yaw"]) for r in rows])
        self.route = [RouteIntent[r["route"]] for r in rows]
        # World-frame velocities and accelerations at the frames, interpolated between them.
        self.vx, self.vy = np.gradient(self.x, self.t), np.gradient(self.y, self.t)
        self.ax, self.ay = np.gradient(self.vx, self.t), np.gradient(self.vy, self.t)
        self.yaw_rate = np.gradient(self.yaw, self.t)

    def frames(self) -> Iterator[Frame]:
        for k, index in enumerate(self.index):
            t = float(self.t[k])
            past_t = t + np.arange(-(PAST_STEPS - 1), 1) * STATE_STEP_S
            future_t = t + np.arange(1, FUTURE_STEPS + 1) * STATE_STEP_S
            if past_t[0] < self.t[0] - 1e-9 or future_t[-1] > self.t[-1] + 1e-9:
                continue
            yield Frame(
                name=frame_name(self.sequence_id, int(index)),
                index=int(index),
                t=round(t * 1e9),
                pose=EgoPose(float(self.x[k]), float(self.y[k]), float(self.yaw[k])),
                yaw_rate=float(self.yaw_rate[k]),
                route=self.route[k],
                past=self._states(k, past_t, kinematics=True),
                future=self._states(k, future_t),
                cameras=[
                    CameraImage(
                        camera, (self.folder / "images" / f"{index}_{camera}.jpg").read_bytes()
                    )
                    for camera in FRONT_CAMERAS
                ],
                clip=is_clip_anchor(int(index)),
            )

    def metadata(self) -> SequenceMetadata:
        return SequenceMetadata(
            converter=CONVERTER,
            source={"source_folder": self.folder.name},
            cameras=FRONT_CAMERAS,
            records={"example": {"frames_csv": str(self.folder / "frames.csv")}},
        )

    def _states(self, k: int, times: np.ndarray, kinematics: bool = False) -> TrajectoryStates:
        """The ego at ``times``, in the ego frame of frame ``k`` (x forward, y left)."""
        cos, sin = math.cos(self.yaw[k]), math.sin(self.yaw[k])

        def in_ego(wx: np.ndarray, wy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            return cos * wx + sin * wy, -sin * wx + cos * wy

        def at(values: np.ndarray) -> np.ndarray:
            return np.interp(times, self.t, values)

        pos_x, pos_y = in_ego(at(self.x) - self.x[k], at(self.y) - self.y[k])
        if not kinematics:
            return TrajectoryStates(pos_x=pos_x, pos_y=pos_y, pos_z=np.zeros(len(times)))
        vel_x, vel_y = in_ego(at(self.vx), at(self.vy))
        accel_x, accel_y = in_ego(at(self.ax), at(self.ay))
        return TrajectoryStates(
            pos_x=pos_x, pos_y=pos_y, vel_x=vel_x, vel_y=vel_y, accel_x=accel_x, accel_y=accel_y
        )


def write_example_drive(folder: Path, frames: int = 110, size: tuple[int, int] = (32, 24)) -> Path:
    """A drive for :class:`ExampleAdapter`: 11 s of a gentle left curve, speeding up from
    5 m/s, going straight on, with small images whose shade moves with the frame."""
    (folder / "images").mkdir(parents=True, exist_ok=True)
    with open(folder / "frames.csv", "w", newline="") as stream:
        writer = csv.writer(stream)
        writer.writerow(["index", "x", "y", "yaw", "route"])
        for index in range(frames):
            t = index * FRAME_PERIOD_S
            distance = 5.0 * t + 0.25 * t * t
            yaw = 0.02 * distance / 5.0
            writer.writerow(
                [
                    index,
                    f"{distance * math.cos(yaw):.4f}",
                    f"{distance * math.sin(yaw):.4f}",
                    f"{yaw:.5f}",
                    "GO_STRAIGHT",
                ]
            )
            for n, camera in enumerate(FRONT_CAMERAS):
                shade = (40 * n + 2 * index) % 256
                out = io.BytesIO()
                Image.new("RGB", size, (shade, 128, 255 - shade)).save(out, format="JPEG")
                (folder / "images" / f"{index}_{camera}.jpg").write_bytes(out.getvalue())
    return folder
