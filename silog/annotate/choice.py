"""Choosing an annotator by name, as ``convert --annotator`` and ``annotate --annotator`` do."""

from __future__ import annotations

from collections.abc import Mapping, Set
from pathlib import Path

from silog.annotate.imported import (
    ImportAnnotator,
    ImportedLabel,
    group_labels_by_sequence,
    load_label_file,
)
from silog.annotate.label import Annotator
from silog.annotate.rules import RulesAnnotator
from silog.annotate.vlm import VlmAnnotator
from silog.annotate.vlm_config import VlmConfig
from silog.logformat.frames import split_frame_name

ANNOTATOR_NAMES = ("rules", "import", "vlm", "none")


class AnnotatorChoice:
    """An annotator name and its settings, checked up front; hands each sequence (each worker)
    the annotator it needs. ``none`` writes no labels."""

    def __init__(
        self, name: str = "rules", labels: Path | None = None, vlm: VlmConfig | None = None
    ) -> None:
        if name not in ANNOTATOR_NAMES:
            raise ValueError(
                f"unknown annotator {name!r}; choose from {', '.join(ANNOTATOR_NAMES)}"
            )
        if name == "import" and labels is None:
            raise ValueError("--annotator import needs --labels FILE (a JSONL keyed by frame name)")
        if name != "import" and labels is not None:
            raise ValueError("--labels is only used with --annotator import")
        if name == "vlm" and vlm is None:
            raise ValueError("--annotator vlm needs a VLM endpoint and model (see --help)")
        self.name = name
        self.labels_path = labels
        self.vlm = vlm
        self._imported: dict[str, dict[str, ImportedLabel]] = (
            group_labels_by_sequence(load_label_file(labels)) if labels is not None else {}
        )

    def for_sequence(self, sequence_id: str) -> Annotator | None:
        if self.name == "none":
            return None
        if self.name == "import":
            return ImportAnnotator(self._imported.get(sequence_id, {}), RulesAnnotator())
        if self.name == "vlm":
            assert self.vlm is not None
            return VlmAnnotator(self.vlm)
        return RulesAnnotator()

    @property
    def labelled_sequences(self) -> frozenset[str]:
        """The sequences the label file (``import``) has lines for."""
        return frozenset(self._imported)

    @property
    def label_lines(self) -> int:
        return sum(len(labels) for labels in self._imported.values())

    def no_line_matched(self, warnings: list[str]) -> bool:
        """Whether every line of the label file (``import``) is among ``unmatched_labels``:
        the wrong file, and every clip fell back to the rules."""
        return self.name == "import" and 0 < self.label_lines == len(warnings)

    def unmatched_labels(self, frames: Mapping[str, Set[int]]) -> list[str]:
        """Label lines naming frames the input does not have: the wrong file or split."""
        warnings = []
        for sequence_id, labels in self._imported.items():
            known = frames.get(sequence_id, frozenset())
            for name, label in labels.items():
                if split_frame_name(name)[1] not in known:
                    warnings.append(
                        f"{self.labels_path}:{label.line}: frame {name} is not in the input"
                    )
        return warnings
