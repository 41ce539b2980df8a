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

from silog.annotate.cot import EMPTY_COT, ChainOfThought
from silog.annotate.intents import RuleIntent
from silog.annotate.meta_actions import MetaActions
from silog.annotate.proposal import VQA_CATEGORIES, Counterfactual, Proposal, VqaPair
from silog.logformat.clips import ClipInput
from silog.logformat.frames import split_frame_name
from silog.logformat.taxonomy import INTENT_INDEX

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
    """Read and check every line; raises :class:`LabelFileError` at the first bad one.

    Lines end at ``\n`` only, as JSONL defines them: U+2028, U+0085 and friends are valid
    inside JSON strings and must not split a record (``str.splitlines`` would). Each line is
    decoded on its own so that bad UTF-8 is reported with its line number.
    """
    labels: dict[str, ImportedLabel] = {}
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise LabelFileError(path, 0, f"cannot read: {exc.strerror or exc}") from exc
    for number, raw in enumerate(data.split(b"\n"), start=1):
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise LabelFileError(
                path, number, f"not UTF-8 (byte {exc.start} of the line)"
            ) from None
        if not text.strip():
            continue
        record = _json_line(path, number, text)
        name, proposal = _parse_record(path, number, record)
        if name in labels:
            raise LabelFileError(
                path, number, f"frame {name} already labelled on line {labels[name].line}"
            )
        labels[name] = ImportedLabel(number, proposal)
    return labels


# A label record is at most three levels deep (record -> vqa list -> entry); anything much
# deeper is not a label, and Python's parser would need a frame per level.
_MAX_DEPTH = 32


def _json_line(path: Path, number: int, text: str) -> Any:
    if _nesting_depth(text) > _MAX_DEPTH:
        raise LabelFileError(path, number, f"nested more than {_MAX_DEPTH} levels deep")
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise LabelFileError(path, number, f"not JSON: {exc.msg} (column {exc.colno})") from None
    except RecursionError:  # the depth scan above is a bound, this a last resort
        raise LabelFileError(path, number, "nested too deeply") from None


def _nesting_depth(text: str) -> int:
    """The deepest bracket nesting outside strings, without parsing (linear, no recursion)."""
    if "[" not in text and "{" not in text:
        return 0
    depth = deepest = 0
    in_string = escaped = False
    for char in text:
        if in_string:
            if escaped:
                escaped = False
            elif char == "\\":
                escaped = True
            elif char == '"':
                in_string = False
        elif char == '"':
            in_string = True
        elif char in "[{":
            depth += 1
            if depth > deepest:
                deepest = depth
                if deepest > _MAX_DEPTH:
                    return deepest
        elif char in "]}":
            depth -= 1
    return deepest


def _parse_record(path: Path, line: int, record: Any) -> tuple[str, Proposal]:
    def bad(message: str) -> LabelFileError:
        return LabelFileError(path, line, message)

    if not isinstance(record, dict):
        raise bad(f"expected a JSON object, got {_json_type(record)}")
    _no_lone_surrogates(record, "", bad)
    name = record.get("frame_name")
    if name is None:
        raise bad("frame_name: missing")
    if not isinstance(name, str):
        raise bad(f"frame_name: must be a string, got {_json_type(name)}")
    try:
        split_frame_name(name)
    except ValueError as exc:
        raise bad(f"frame_name: {exc}") from None
    intent = record.get("intent")
    if intent is not None and not isinstance(intent, str):
        raise bad(f"intent: must be a string or null, got {_json_type(intent)}")
    if intent is not None and intent not in INTENT_INDEX:
        raise bad(f"unknown intent {intent!r}; expected one of {', '.join(INTENT_INDEX)}")
    confidence = record.get("confidence", 1.0)
    # bool is an int to Python, but `true` is not a confidence.
    if (
        isinstance(confidence, bool)
        or not isinstance(confidence, int | float)
        or not 0.0 <= confidence <= 1.0
    ):
        raise bad(f"confidence: must be a number in [0, 1], got {json.dumps(confidence)}")
    cot_record = record.get("cot")
    cot = EMPTY_COT
    if cot_record is not None:
        steps = ("perceive", "predict", "judge", "plan")
        if not isinstance(cot_record, dict) or not all(
            isinstance(cot_record.get(k), str) for k in steps
        ):
            raise bad("cot: must be an object with string perceive, predict, judge and plan")
        cot = ChainOfThought(*(cot_record[k] for k in steps))
    vqa_record = record.get("vqa")
    if vqa_record is not None and not isinstance(vqa_record, list):
        raise bad(f"vqa: must be a list of entries or null, got {_json_type(vqa_record)}")
    vqa: list[VqaPair] = []
    for number, item in enumerate(vqa_record or []):
        if not isinstance(item, dict) or not all(
            isinstance(item.get(k), str) for k in ("category", "question", "answer")
        ):
            raise bad(f"vqa[{number}]: needs string category, question and answer")
        if item["category"] not in VQA_CATEGORIES:
            raise bad(f"vqa[{number}]: unknown VQA category {item['category']!r}")
        vqa.append(VqaPair(item["category"], item["question"], item["answer"]))
    counterfactual = _counterfactual(record.get("counterfactual"), bad)
    return name, Proposal(intent, float(confidence), cot, tuple(vqa), counterfactual=counterfactual)


def _no_lone_surrogates(value: Any, where: str, bad: Callable[[str], LabelFileError]) -> None:
    """JSON's ``\\ud800`` escapes can name half a surrogate pair, which no UTF-8 writer can
    encode: caught here, with its field, rather than when the label is written."""
    if isinstance(value, str):
        if any("\ud800" <= c <= "\udfff" for c in value):
            raise bad(f"{where or 'value'}: a lone surrogate (\\ud800-\\udfff) is not text")
    elif isinstance(value, dict):
        for key, item in value.items():
            _no_lone_surrogates(key, where or "key", bad)
            _no_lone_surrogates(item, f"{where}.{key}" if where else key, bad)
    elif isinstance(value, list):
        for number, item in enumerate(value):
            _no_lone_surrogates(item, f"{where}[{number}]", bad)


def _json_type(value: object) -> str:
    names = {dict: "an object", list: "a list", bool: "a boolean", str: "a string"}
    if value is None:
        return "null"
    return names.get(type(value), "a number" if isinstance(value, int | float) else "a value")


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
