"""The frames of the log: a fixed grid clocked by one camera, each camera's nearest image within
half a period of each grid time, and which frames have a full past and future."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from silog.converters.rosbag.bag_scan import BagScan
from silog.converters.rosbag.ego_track import (
    FUTURE_NS,
    FUTURE_STEPS,
    PAST_NS,
    PAST_STEPS,
    STATE_STEP_NS,
    EgoTrack,
)
from silog.converters.rosbag.errors import BagTooShortError
from silog.converters.rosbag.import_report import ImportIssue
from silog.converters.rosbag.mapping import BagMapping
from silog.logformat.clips import CLIP_PERIOD_FRAMES
from silog.logformat.frames import frame_name


@dataclass(frozen=True)
class GridFrame:
    index: int
    source_ns: int  # the frame time in the bag's time base
    images: dict[str, int]  # camera -> ordinal of its message in the stream
    image_stamps: dict[str, int]
    has_future: bool

    @property
    def is_clip(self) -> bool:
        # Every written frame has its full past; on the grid it anchors a clip, with or without
        # a future, exactly where `silog annotate` would put one.
        return self.index % CLIP_PERIOD_FRAMES == 0


@dataclass(frozen=True)
class FramePlan:
    start_ns: int  # frame index 0 / log time 0 in the bag's time base
    frames: list[GridFrame]
    without_past: int
    issues: list[ImportIssue]

    def log_time(self, source_ns: int) -> int:
        return source_ns - self.start_ns


def plan_frames(
    mapping: BagMapping, scan: BagScan, track: EgoTrack, label: str, sequence_id: str
) -> FramePlan:
    """The frame grid: clocked by one camera, each camera's nearest image within half a period
    of each grid time, and which frames have a full past and future."""
    period = round(1e9 / mapping.frame_rate_hz)
    clock = np.array(sorted(scan.camera_times[mapping.clock_camera]), dtype=np.int64)
    start = int(clock[0, 0])
    count = round((int(clock[-1, 0]) - start) / period) + 1
    grid = start + np.arange(count, dtype=np.int64) * period
    chosen = {c.name: _nearest(scan.camera_times[c.name], grid, period) for c in mapping.cameras}
    steps = np.arange(-(PAST_STEPS - 1), FUTURE_STEPS + 1, dtype=np.int64) * STATE_STEP_NS
    covered = track.covered((grid[:, None] + steps[None, :]).reshape(-1)).reshape(count, -1)
    has_past = covered[:, :PAST_STEPS].all(axis=1)
    has_future = covered[:, PAST_STEPS:].all(axis=1)
    has_clock = chosen[mapping.clock_camera][0] >= 0

    issues: list[ImportIssue] = []
    frames: list[GridFrame] = []
    written = np.flatnonzero(has_past & has_clock)
    for k in range(count):
        if not has_past[k]:
            continue
        name = frame_name(sequence_id, k)
        if not has_clock[k]:
            if len(written) and written[0] < k < written[-1]:
                issues.append(
                    ImportIssue(
                        "frame_without_clock_image",
                        mapping.camera(mapping.clock_camera).topic,
                        f"no image within half a frame period; frame {k} left out",
                        (grid[k] - start) / 1e9,
                        name,
                    )
                )
            continue
        images, stamps = {}, {}
        for camera in mapping.cameras:
            ordinal, stamp = chosen[camera.name][0][k], chosen[camera.name][1][k]
            if ordinal < 0:
                issues.append(
                    ImportIssue(
                        "missing_image",
                        camera.topic,
                        f"no image within half a frame period; frame {k} has no {camera.name}",
                        (grid[k] - start) / 1e9,
                        name,
                    )
                )
                continue
            images[camera.name] = int(ordinal)
            stamps[camera.name] = int(stamp)
        frames.append(GridFrame(k, int(grid[k]), images, stamps, bool(has_future[k])))
    for gap_start, gap_end in track.gaps():
        issues.append(
            ImportIssue(
                "ego_gap",
                mapping.ego_topic,
                f"no ego motion for {(gap_end - gap_start) / 1e9:.3f} s; frames whose past or "
                "future crosses the gap lose it",
                (gap_start - start) / 1e9,
            )
        )
    without_past = int((has_clock & ~has_past).sum())
    if not any(f.is_clip and f.has_future for f in frames):
        raise BagTooShortError(
            f"{label}: no clip with kinematics: that needs a frame on the "
            f"{CLIP_PERIOD_FRAMES}-frame grid with {PAST_NS / 1e9:.2f} s of ego motion before "
            f"it and {FUTURE_NS / 1e9:.0f} s after it; {mapping.ego_topic} covers "
            f"{track.span_s:.2f} s and the frame clock "
            f"{mapping.camera(mapping.clock_camera).topic} {(clock[-1, 0] - start) / 1e9:.2f} s"
        )
    return FramePlan(start, frames, without_past, issues)


def _nearest(
    times: list[tuple[int, int]], grid: np.ndarray, period: int
) -> tuple[np.ndarray, np.ndarray]:
    """Per grid time, (ordinal, stamp) of the message nearest to it within [-P/2, P/2), or
    (-1, 0): the window is half open, so no message serves two frames."""
    ordinals = np.full(len(grid), -1, dtype=np.int64)
    stamps = np.zeros(len(grid), dtype=np.int64)
    if not times:
        return ordinals, stamps
    table = np.array(sorted(times), dtype=np.int64)
    t = table[:, 0]
    after = np.clip(np.searchsorted(t, grid), 0, len(t) - 1)
    before = np.clip(after - 1, 0, len(t) - 1)
    pick = np.where(np.abs(t[before] - grid) < np.abs(t[after] - grid), before, after)
    offset = t[pick] - grid
    ok = (offset >= -(period // 2)) & (offset < period - period // 2)
    ordinals[ok] = table[pick[ok], 1]
    stamps[ok] = t[pick[ok]]
    return ordinals, stamps
