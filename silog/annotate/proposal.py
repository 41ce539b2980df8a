"""What an annotator proposes for one clip, before the consistency validator sees it."""

from __future__ import annotations

from dataclasses import dataclass, field

from silog.annotate.cot import EMPTY_COT, ChainOfThought

VQA_CATEGORIES = ("existence", "counting", "spatial_ref", "occlusion", "motion", "common_sense")


@dataclass(frozen=True)
class VqaPair:
    category: str
    question: str
    answer: str


@dataclass(frozen=True)
class Counterfactual:
    """Membership of a counterfactual pair (two sequences that share the ego's past up to a
    decision and whose correct futures differ only by what the cameras show)."""

    group: str  # "<family>-<8 hex>", shared by the pair
    variant: str  # e.g. "red" / "green"
    decision: bool  # a decision clip: identical pasts, different futures


@dataclass(frozen=True)
class Proposal:
    intent: str | None
    confidence: float
    cot: ChainOfThought = EMPTY_COT
    vqa: tuple[VqaPair, ...] = field(default_factory=tuple)
    source: str | None = None  # the annotator that really produced it, when not the one asked
    counterfactual: Counterfactual | None = None  # only label files carry it
