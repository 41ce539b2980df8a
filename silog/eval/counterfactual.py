"""Counterfactual pair accuracy: does a planner act on what the cameras show?

A counterfactual group is a set of sequences with the same ego history and route at their
decision clips but different correct futures, and the difference is visible only in the
cameras. A model that ignores the images gives every member the same plan and intent, so
per-clip averages can still look good while it fails every pair. Pair accuracy scores the
members jointly: a pair (or a group of more than two variants) is solved only when every
member's decoded intent is its own label *and* every member's plan is strictly closer (ADE
over the 20 waypoints) to its own logged future than to any partner's. A tie is not closer,
so identical plans for all members never count.

Members are matched by their decision moment (a key the caller chooses, e.g. the clip index
within the log): one group with two decision clips per variant gives two pairs.
"""

from __future__ import annotations

import re
from collections.abc import Hashable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from silog.eval.displacement import ade

NO_INTENT = -1  # a decoded intent that failed to parse, or a model without intents
_FAMILY = re.compile(r"^(?P<family>.+)-[0-9a-f]{8}$")


@dataclass(frozen=True)
class CounterfactualClip:
    """One clip's part in pair accuracy."""

    group: str  # counterfactual group id, "" when none
    variant: str
    decision: bool  # a decision clip of its group
    moment: Hashable  # matches members of a group at the same decision
    decoded_intent: int  # taxonomy index; NO_INTENT (-1) for a parse failure
    label_intent: int  # taxonomy index; -1 without a trusted label (never counts as right)
    plan: np.ndarray  # (20, 2)
    future: np.ndarray  # (20, 2) the logged future


@dataclass(frozen=True)
class PairScore:
    """Counts over pairs (or groups of more than two variants) and the three shares."""

    pairs: int
    solved: int
    intent_solved: int
    plan_solved: int

    @property
    def accuracy(self) -> float | None:
        return self.solved / self.pairs if self.pairs else None

    @property
    def intent_accuracy(self) -> float | None:
        return self.intent_solved / self.pairs if self.pairs else None

    @property
    def plan_accuracy(self) -> float | None:
        return self.plan_solved / self.pairs if self.pairs else None

    def to_dict(self) -> dict[str, Any]:
        return {
            "pairs": self.pairs,
            "accuracy": self.accuracy,
            "intent_accuracy": self.intent_accuracy,
            "plan_accuracy": self.plan_accuracy,
        }


@dataclass(frozen=True)
class PairAccuracy(PairScore):
    """``PairScore`` over every pair, with the decision clips that formed none and the score
    per family (group ids shaped ``<family>-<8 hex>``)."""

    unpaired: int = 0  # decision clips with no partner of another variant at their moment
    ambiguous: int = 0  # decision clips at a moment where some variant appears twice
    per_family: dict[str, PairScore] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            **super().to_dict(),
            "unpaired_decision_clips": self.unpaired,
            "ambiguous_decision_clips": self.ambiguous,
            "per_family": {name: score.to_dict() for name, score in self.per_family.items()},
        }


@dataclass(frozen=True)
class PairContext:
    """What a clip brings to pair accuracy whatever the planner: ``CounterfactualClip`` less
    the plan and the decoded intent."""

    group: str
    variant: str
    decision: bool
    moment: Hashable
    label_intent: int  # -1 without a trusted label
    future: np.ndarray | None  # (20, 2); None without a logged future


def score_pairs(
    contexts: Sequence[PairContext], plans: Sequence[np.ndarray], decoded: Sequence[int]
) -> dict[str, Any]:
    """Pair accuracy (as ``PairAccuracy.to_dict``) of one planner's ``plans`` and ``decoded``
    intent indices (NO_INTENT for a parse failure or a model without intents), one of each per
    context. A clip without a logged future takes no part: no plan can be closer to it."""
    members = [
        CounterfactualClip(c.group, c.variant, c.decision, c.moment, int(d), c.label_intent, p, f)
        for c, p, d in zip(contexts, plans, decoded, strict=True)
        if (f := c.future) is not None
    ]
    return pair_accuracy(members).to_dict()


def family_of(group: str) -> str | None:
    """The family of a group id ``<family>-<8 hex>``; None for an id of another shape."""
    match = _FAMILY.match(group)
    return match.group("family") if match else None


def _plans_closer(members: Sequence[CounterfactualClip]) -> bool:
    """Every member's plan strictly closer to its own future than to each partner's."""
    for i, member in enumerate(members):
        own = float(ade(member.plan, member.future))
        for j, partner in enumerate(members):
            if i != j and not own < float(ade(member.plan, partner.future)):
                return False
    return True


def _intents_right(members: Sequence[CounterfactualClip]) -> bool:
    return all(m.decoded_intent >= 0 and m.decoded_intent == m.label_intent for m in members)


def _check(clip: CounterfactualClip) -> None:
    for name in ("plan", "future"):
        value = np.asarray(getattr(clip, name), dtype=np.float64)
        if value.shape != (20, 2) or not np.isfinite(value).all():
            raise ValueError(
                f"group {clip.group!r}, variant {clip.variant!r}: {name} must be finite (20, 2), "
                f"got {value.shape}"
            )


def pair_units(
    clips: Sequence[CounterfactualClip],
) -> tuple[list[list[CounterfactualClip]], int, int]:
    """The pairs/groups of decision clips (in first-seen order of group and moment, members
    sorted by variant) and the counts of unpaired and ambiguous decision clips.

    A unit is the decision clips of one group at one moment when they hold at least two
    variants, each exactly once. A moment with a repeated variant (the same log given twice,
    say) cannot be matched one to one and is counted as ambiguous instead.
    """
    buckets: dict[tuple[str, Hashable], list[CounterfactualClip]] = {}
    unpaired = 0
    for clip in clips:
        if not clip.decision:
            continue
        if not clip.group:
            unpaired += 1
            continue
        buckets.setdefault((clip.group, clip.moment), []).append(clip)
    units, ambiguous = [], 0
    for members in buckets.values():
        variants = [m.variant for m in members]
        if len(set(variants)) != len(variants):
            ambiguous += len(members)
        elif len(members) < 2:
            unpaired += len(members)
        else:
            units.append(sorted(members, key=lambda m: m.variant))
    return units, unpaired, ambiguous


def pair_accuracy(clips: Sequence[CounterfactualClip]) -> PairAccuracy:
    """Pair accuracy over ``clips``; non-decision clips are ignored."""
    for clip in clips:
        if clip.decision and clip.group:
            _check(clip)
    units, unpaired, ambiguous = pair_units(clips)
    totals: dict[str, list[int]] = {}
    overall = [0, 0, 0, 0]
    for members in units:
        intents, plans = _intents_right(members), _plans_closer(members)
        outcome = (1, int(intents and plans), int(intents), int(plans))
        overall = [a + b for a, b in zip(overall, outcome, strict=True)]
        family = family_of(members[0].group)
        if family is not None:
            counts = totals.setdefault(family, [0, 0, 0, 0])
            totals[family] = [a + b for a, b in zip(counts, outcome, strict=True)]
    per_family = {name: PairScore(*totals[name]) for name in sorted(totals)}
    return PairAccuracy(*overall, unpaired=unpaired, ambiguous=ambiguous, per_family=per_family)
