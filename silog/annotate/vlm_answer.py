"""The ``vlm`` annotator's answers: the model's JSON parsed and validated into a
:class:`VlmAnswer`, the form the cache holds too."""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from typing import Any

from silog.annotate.cot import ChainOfThought
from silog.annotate.proposal import VQA_CATEGORIES, Proposal, VqaPair
from silog.logformat.taxonomy import INTENT_INDEX

CONFIDENCE: dict[str, float] = {"high": 0.9, "medium": 0.6, "low": 0.3}
COT_STEPS = ("perceive", "predict", "judge", "plan")


class InvalidAnswer(ValueError):
    """The server answered, but not with a usable label; worth asking again."""


@dataclass(frozen=True)
class VlmAnswer:
    """A validated answer; what the cache holds."""

    intent: str
    confidence: str  # high | medium | low
    cot: ChainOfThought
    vqa: tuple[VqaPair, ...]
    rationale: str = ""
    coherent_with_cot: bool = True

    def proposal(self) -> Proposal:
        level = self.confidence if self.coherent_with_cot else "low"  # the model doubts itself
        return Proposal(self.intent, CONFIDENCE[level], self.cot, self.vqa)

    def to_json(self) -> dict[str, Any]:
        return {
            "intent": self.intent,
            "confidence": self.confidence,
            "rationale": self.rationale,
            "coherent_with_cot": self.coherent_with_cot,
            "cot": {step: getattr(self.cot, step) for step in COT_STEPS},
            "vqa": [
                {"category": p.category, "question": p.question, "answer": p.answer}
                for p in self.vqa
            ],
        }


FENCE = re.compile(r"^\s*```[A-Za-z]*\s*\n?(.*?)\n?\s*```\s*$", re.DOTALL)


def parse_answer(text: str) -> VlmAnswer:
    """Parse and validate the model's JSON (```json fences tolerated). Bad VQA entries are
    dropped; anything else wrong raises :class:`InvalidAnswer`."""
    fenced = FENCE.match(text)
    body = fenced.group(1) if fenced else text
    try:
        record = json.loads(body)
    except json.JSONDecodeError:
        record = _embedded_object(body)
    return validate_answer(record)


def _embedded_object(text: str) -> Any:
    # Some models wrap the object in a sentence; take the outermost braces before giving up.
    start, end = text.find("{"), text.rfind("}")
    if start < 0 or end <= start:
        raise InvalidAnswer(f"answer is not JSON: {text[:80]!r}")
    try:
        return json.loads(text[start : end + 1])
    except json.JSONDecodeError as exc:
        raise InvalidAnswer(f"answer is not JSON: {exc.msg}") from None


def validate_answer(record: Any) -> VlmAnswer:
    if not isinstance(record, dict):
        raise InvalidAnswer("answer is not a JSON object")
    intent = record.get("intent")
    if not isinstance(intent, str) or intent.strip() not in INTENT_INDEX:
        raise InvalidAnswer(f"unknown intent {intent!r}")
    confidence = record.get("confidence")
    level = confidence.strip().lower() if isinstance(confidence, str) else None
    if level not in CONFIDENCE:
        raise InvalidAnswer(f"confidence must be high, medium or low, got {confidence!r}")
    cot = record.get("cot")
    if not isinstance(cot, dict) or not all(
        isinstance(cot.get(step), str) and cot[step].strip() for step in COT_STEPS
    ):
        raise InvalidAnswer("'cot' needs non-empty string perceive, predict, judge and plan")
    rationale = record.get("rationale")
    return VlmAnswer(
        intent=intent.strip(),
        confidence=level,
        cot=ChainOfThought(*(cot[step].strip() for step in COT_STEPS)),
        vqa=_valid_vqa(record.get("vqa")),
        rationale=rationale.strip() if isinstance(rationale, str) else "",
        coherent_with_cot=record.get("coherent_with_cot") is not False,
    )


def _valid_vqa(entries: Any) -> tuple[VqaPair, ...]:
    # VQA is auxiliary: a bad pair costs that pair, not the clip's intent.
    if not isinstance(entries, list):
        return ()
    pairs = []
    for entry in entries:
        if not isinstance(entry, dict):
            continue
        category, question, answer = (entry.get(k) for k in ("category", "question", "answer"))
        if (
            category in VQA_CATEGORIES
            and isinstance(question, str)
            and question.strip()
            and isinstance(answer, str)
            and answer.strip()
        ):
            pairs.append(VqaPair(category, question.strip(), answer.strip()))
    return tuple(pairs)
