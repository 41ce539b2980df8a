"""Problems found in WOD-E2E input, each naming file, byte offset and frame where known."""

from __future__ import annotations

import enum
from collections import Counter
from dataclasses import asdict, dataclass

from silog.converters.interface import input_problem_line


class IssueKind(enum.StrEnum):
    CORRUPT_LENGTH = "corrupt_length"  # the length CRC fails: the rest of the shard is lost
    CORRUPT_DATA = "corrupt_data"  # the data CRC fails: one record is lost
    TRUNCATED = "truncated"  # the shard ends inside a record
    NOT_A_FRAME = "not_a_frame"  # the record is not an E2EDFrame
    DUPLICATE_FRAME = "duplicate_frame"  # a frame index seen twice in a sequence; first kept
    MISSING_FRAMES = "missing_frames"  # gaps in a sequence's frame indices
    IMAGE_WITHOUT_CALIBRATION = "image_without_calibration"  # the image is left out


@dataclass(frozen=True)
class InputIssue:
    kind: IssueKind
    path: str
    message: str
    offset: int | None = None
    frame: str | None = None

    def __str__(self) -> str:
        where = self.path if self.offset is None else f"{self.path} @ offset {self.offset}"
        return input_problem_line(self.kind.value, where, self.frame, self.message)

    def to_json(self) -> dict[str, object]:
        return {**asdict(self), "kind": self.kind.value}


class StrictModeError(Exception):
    """Raised under ``--strict`` at the first input issue."""

    def __init__(self, issue: InputIssue) -> None:
        self.issue = issue
        super().__init__(issue)  # the issue itself, so the error survives pickling from a worker

    def __str__(self) -> str:
        return str(self.issue)


def count_by_kind(issues: list[InputIssue]) -> dict[str, int]:
    return dict(sorted(Counter(i.kind.value for i in issues).items()))
