"""The ``import`` annotator: labels from a JSONL file keyed by frame name.

One JSON object per line: ``frame_name`` (required), ``intent`` (a taxonomy name or null),
``confidence`` (0..1, default 1), ``cot`` ({"perceive", "predict", "judge", "plan"}), ``vqa``
([{"category", "question", "answer"}]), ``counterfactual`` (null, or {"group", "variant",
"decision"}: string, string, boolean; the synthetic generator's counterfactual pairs). The
synthetic generator's ground truth is such a file; offline VLM output comes in the same way.
Other keys are ignored.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from converters.wod.frame import split_frame_name
from silog.annotate.clips import ClipInput
from silog.annotate.cot import EMPTY_COT, ChainOfThought
from silog.annotate.intents import RuleIntent
from silog.annotate.meta_actions import MetaActions
from silog.annotate.proposal import VQA_CATEGORIES, Counterfactual, Proposal, VqaPair
from silog.annotate.taxonomy import INTENT_INDEX

if TYPE_CHECKING:
    from silog.annotate.label import Annotator


class LabelFileError(ValueError):
    """A bad line in a label file; names the file and line."""

    def __init__(self, path: Path, line: int, message: str) -> None:
        self.path, self.line = path, line
        super().__init__(f"{path}:{line}: {message}")


@dataclass(frozen=True)
class ImportedLabel:
    line: int
    proposal: Proposal


def load_label_file(path: Path) -> dict[str, ImportedLabel]:
    """Read and check every line; raises :class:`LabelFileError` at the first bad one."""
    labels: dict[str, ImportedLabel] = {}
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise LabelFileError(path, 0, f"cannot read: {exc}") from exc
    for number, text in enumerate(lines, start=1):
        if not text.strip():
            continue
        try:
            record = json.loads(text)
        except json.JSONDecodeError as exc:
            raise LabelFileError(path, number, f"not JSON: {exc.msg}") from None
        name, proposal = _parse_record(path, number, record)
        if name in labels:
            raise LabelFileError(
                path, number, f"frame {name} already labelled on line {labels[name].line}"
            )
        labels[name] = ImportedLabel(number, proposal)
    return labels


def _parse_record(path: Path, line: int, record: Any) -> tuple[str, Proposal]:
    def bad(message: str) -> LabelFileError:
        return LabelFileError(path, line, message)

    if not isinstance(record, dict):
        raise bad("expected a JSON object")
    name = record.get("frame_name")
    if not isinstance(name, str):
        raise bad("missing 'frame_name'")
    try:
        split_frame_name(name)
    except ValueError as exc:
        raise bad(str(exc)) from None
    intent = record.get("intent")
    if intent is not None and intent not in INTENT_INDEX:
        raise bad(f"unknown intent {intent!r}; expected one of {', '.join(INTENT_INDEX)}")
    confidence = record.get("confidence", 1.0)
    if not isinstance(confidence, int | float) or not 0.0 <= confidence <= 1.0:
        raise bad(f"confidence must be a number in [0, 1], got {confidence!r}")
    cot_record = record.get("cot")
    cot = EMPTY_COT
    if cot_record is not None:
        steps = ("perceive", "predict", "judge", "plan")
        if not isinstance(cot_record, dict) or not all(
            isinstance(cot_record.get(k), str) for k in steps
        ):
            raise bad("'cot' must be an object with string perceive, predict, judge and plan")
        cot = ChainOfThought(*(cot_record[k] for k in steps))
    vqa: list[VqaPair] = []
    for item in record.get("vqa") or []:
        if not isinstance(item, dict) or not all(
            isinstance(item.get(k), str) for k in ("category", "question", "answer")
        ):
            raise bad("each 'vqa' entry needs string category, question and answer")
        if item["category"] not in VQA_CATEGORIES:
            raise bad(f"unknown VQA category {item['category']!r}")
        vqa.append(VqaPair(item["category"], item["question"], item["answer"]))
    counterfactual = _counterfactual(record.get("counterfactual"), bad)
    return name, Proposal(intent, float(confidence), cot, tuple(vqa), counterfactual=counterfactual)


def _counterfactual(value: Any, bad: Callable[[str], LabelFileError]) -> Counterfactual | None:
    if value is None:
        return None
    if (
        not isinstance(value, dict)
        or not isinstance(value.get("group"), str)
        or not isinstance(value.get("variant"), str)
        or not isinstance(value.get("decision"), bool)
    ):
        raise bad(
            "'counterfactual' must be null or an object with string group, string variant "
            "and boolean decision"
        )
    if not value["group"] or not value["variant"]:
        raise bad("'counterfactual' needs a non-empty group and variant")
    return Counterfactual(value["group"], value["variant"], value["decision"])


def group_labels_by_sequence(
    labels: dict[str, ImportedLabel],
) -> dict[str, dict[str, ImportedLabel]]:
    grouped: dict[str, dict[str, ImportedLabel]] = {}
    for name, label in labels.items():
        grouped.setdefault(split_frame_name(name)[0], {})[name] = label
    return grouped


class ImportAnnotator:
    """Proposes the imported label of each clip; clips without a line go to ``fallback`` and
    keep its name as their source."""

    name = "import"
    version = "1"
    needs_images = False

    def __init__(self, labels: dict[str, ImportedLabel], fallback: Annotator) -> None:
        self.labels = labels
        self.fallback = fallback

    def annotate(
        self, clip: ClipInput, actions: MetaActions | None, rule: RuleIntent | None
    ) -> Proposal:
        imported = self.labels.get(clip.frame_name)
        if imported is None:
            return replace(self.fallback.annotate(clip, actions, rule), source=self.fallback.name)
        return imported.proposal
