"""Stages 2 and 3 for one clip: meta-actions, rule pre-class, the annotator's proposal, the
validator, and the provenance of the result."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from silog.annotate.cot import EMPTY_COT, ChainOfThought
from silog.annotate.intents import RuleIntent, rule_intent, validate_intent
from silog.annotate.meta_actions import MetaActions, label_meta_actions
from silog.annotate.proposal import Counterfactual, Proposal, VqaPair
from silog.logformat.clips import ClipInput
from silog.logformat.taxonomy import INTENT_INDEX


class Annotator(Protocol):
    name: str
    version: str

    def annotate(
        self, clip: ClipInput, actions: MetaActions | None, rule: RuleIntent | None
    ) -> Proposal: ...


@dataclass(frozen=True)
class ClipLabel:
    clip: ClipInput
    actions: MetaActions | None
    rule: RuleIntent | None
    intent: str | None
    proposed_intent: str | None
    validator_overrode: bool
    validator_reason: str | None
    confidence: float
    annotator: str
    annotator_version: str
    cot: ChainOfThought
    vqa: tuple[VqaPair, ...]
    counterfactual: Counterfactual | None = None  # from a label file; never from a rule

    @property
    def cot_text(self) -> str:
        return self.cot.text(self.intent) if self.intent and self.cot != EMPTY_COT else ""


def label_clips(clips: list[ClipInput], annotator: Annotator) -> list[ClipLabel]:
    """Label the clips of a sequence (in order): meta-actions and rule pre-class, the
    annotator's proposals, then the validator."""
    items = [(clip, *_kinematics(clip)) for clip in clips]
    batch = getattr(annotator, "annotate_batch", None)
    proposals = batch(items) if batch is not None else [annotator.annotate(*i) for i in items]
    return [
        _validated(clip, actions, rule, proposal, annotator)
        for (clip, actions, rule), proposal in zip(items, proposals, strict=True)
    ]


def _kinematics(clip: ClipInput) -> tuple[MetaActions | None, RuleIntent | None]:
    if not clip.has_future:
        return None, None
    actions = label_meta_actions(
        clip.past.pos_x, clip.past.pos_y, clip.future.pos_x, clip.future.pos_y
    )
    return actions, rule_intent(actions, clip.route_command)


def _validated(
    clip: ClipInput,
    actions: MetaActions | None,
    rule: RuleIntent | None,
    proposal: Proposal,
    annotator: Annotator,
) -> ClipLabel:
    intent, overrode, reason = proposal.intent, False, None
    if proposal.intent is not None and actions is not None and rule is not None:
        checked = validate_intent(proposal.intent, actions, rule)
        intent, overrode, reason = checked.intent, checked.overridden, checked.reason
    elif proposal.intent is not None and proposal.intent not in INTENT_INDEX:
        intent, reason = None, f"unknown intent {proposal.intent!r}"
    return ClipLabel(
        clip=clip,
        actions=actions,
        rule=rule,
        intent=intent,
        proposed_intent=proposal.intent,
        validator_overrode=overrode,
        validator_reason=reason,
        # A label the validator had to replace is only as good as the rule behind it.
        confidence=min(proposal.confidence, 0.5) if overrode else proposal.confidence,
        annotator=proposal.source or annotator.name,
        annotator_version=annotator.version,
        cot=proposal.cot,
        vqa=proposal.vqa,
        counterfactual=proposal.counterfactual,
    )
