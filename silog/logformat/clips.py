"""Stage 1: 2 Hz streaming clips from the 10 Hz frames.

A clip is anchored on every frame whose index is a multiple of 5 (0.5 s at 10 Hz), so clip
times do not depend on which frame a sequence happens to start at. A log may name extra anchors:
the test split's submission frame, the one frame per sequence the challenge scores, is rarely on
that grid and must be a clip for the planner to plan it. Each clip carries its anchor frame's
16-step past and 20-point future, its index within the sequence and a link to the clip before
it: the order the planner's streaming memory runs in.
"""

from __future__ import annotations

from collections.abc import Mapping, Set
from dataclasses import dataclass, field

from silog.logformat.trajectory import TrajectoryStates

CLIP_PERIOD_FRAMES = 5  # 10 Hz -> 2 Hz
FRONT_CAMERAS = ("front_left", "front", "front_right")  # left to right, as stitched


def is_clip_anchor(frame_index: int, extra_anchors: Set[int] = frozenset()) -> bool:
    return frame_index % CLIP_PERIOD_FRAMES == 0 or frame_index in extra_anchors


def extra_anchors(wod_metadata: Mapping[str, str]) -> frozenset[int]:
    """The frame indices a log's ``wod`` metadata record makes clips besides the 2 Hz grid: its
    ``submission_frame_index``. Raises ValueError when the value is not a frame index."""
    value = wod_metadata.get("submission_frame_index")
    if value is None or value == "":
        return frozenset()
    try:
        index = int(value)
    except ValueError:
        index = -1
    if index < 0:
        raise ValueError(f"submission_frame_index {value!r} is not a frame index")
    return frozenset({index})


@dataclass(frozen=True)
class ClipInput:
    """Everything an annotator may look at for one clip."""

    sequence_id: str
    frame_name: str
    frame_index: int
    clip_index: int
    previous_frame_name: str | None
    route_command: str
    past: TrajectoryStates
    future: TrajectoryStates
    front_images: dict[str, bytes] = field(default_factory=dict)  # camera slug -> JPEG

    @property
    def has_future(self) -> bool:
        return len(self.future) >= 12 and len(self.past) >= 2


class ClipSequencer:
    """Numbers the clips of one sequence as its frames arrive in index order."""

    def __init__(self) -> None:
        self._count = 0
        self._previous: str | None = None

    def next_clip(
        self,
        sequence_id: str,
        frame_name: str,
        frame_index: int,
        route_command: str,
        past: TrajectoryStates,
        future: TrajectoryStates,
        front_images: dict[str, bytes],
    ) -> ClipInput:
        clip = ClipInput(
            sequence_id,
            frame_name,
            frame_index,
            self._count,
            self._previous,
            route_command,
            past,
            future,
            front_images,
        )
        self._count += 1
        self._previous = frame_name
        return clip
