"""What an import tells its caller: the report of a finished import, the input it left out, and
the progress callbacks of its two passes."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

from silog.converters.interface import input_problem_line


@dataclass(frozen=True)
class ImportIssue:
    """Input left out of an otherwise finished log (exit code 3)."""

    kind: str  # frame_without_clock_image, missing_image, ego_gap, self_transform
    topic: str
    message: str
    time_s: float | None = None  # log time
    frame: str | None = None

    def __str__(self) -> str:
        where = self.topic if self.time_s is None else f"{self.topic} @ {self.time_s:.3f} s"
        return input_problem_line(self.kind, where, self.frame, self.message)

    def to_json(self) -> dict[str, object]:
        return asdict(self)


@dataclass
class SelfTransforms:
    """The bag's transforms from a frame to itself, left out of the log: tf2 rejects every one
    (TF_SELF_TRANSFORM), so a copy would only make each tf listener warn, and renamed (``map ->
    map`` with ``map`` the ego's world frame becomes ``odom -> odom``) it would look like a
    transform of the log's own. One issue per topic and frame, at its first log time."""

    seen: dict[tuple[str, str], tuple[float | None, int]] = field(default_factory=dict)

    def add(self, topic: str, frame: str, time_s: float | None) -> None:
        first, count = self.seen.get((topic, frame), (time_s, 0))
        self.seen[(topic, frame)] = (first, count + 1)

    def issues(self) -> list[ImportIssue]:
        return [
            ImportIssue(
                "self_transform",
                topic,
                f"{count} transform{'s' if count > 1 else ''} from frame {frame!r} to itself "
                "left out (tf2 rejects a self-transform)",
                first,
            )
            for (topic, frame), (first, count) in self.seen.items()
        ]


@dataclass
class ImportReport:
    bag: str
    bag_format: str
    log: str = ""
    sequence_id: str = ""
    frames: int = 0
    frames_with_future: int = 0
    frames_without_past: int = 0  # left out: less than 3.75 s of ego motion before them
    clips: int = 0
    images: int = 0
    images_encoded: int = 0  # raw sensor_msgs/Image (or non-JPEG) turned into JPEG
    tf_messages: int = 0  # copied from the bag's /tf
    output_bytes: int = 0
    seconds: float = 0.0
    label_counts: dict[str, int] = field(default_factory=dict)
    issues: list[ImportIssue] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        counts: dict[str, int] = {}
        for issue in self.issues:
            counts[issue.kind] = counts.get(issue.kind, 0) + 1
        return {
            "bag": self.bag,
            "bag_format": self.bag_format,
            "log": self.log,
            "sequence_id": self.sequence_id,
            "frames": self.frames,
            "frames_with_future": self.frames_with_future,
            "frames_without_past": self.frames_without_past,
            "clips": self.clips,
            "images": self.images,
            "images_encoded": self.images_encoded,
            "tf_messages": self.tf_messages,
            "output_bytes": self.output_bytes,
            "seconds": round(self.seconds, 3),
            "label_counts": dict(sorted(self.label_counts.items())),
            "issue_counts": dict(sorted(counts.items())),
            "issues": [i.to_json() for i in self.issues],
        }


class ImportProgress:
    """Callbacks the CLI turns into progress bars: one pass to scan, one to write."""

    def pass_started(self, name: str, messages: int) -> None: ...
    def messages_done(self, count: int) -> None: ...
