"""The 4-step chain-of-thought: Perceive, Predict, Judge, Plan, then <INTENT>name</INTENT>."""

from __future__ import annotations

from dataclasses import dataclass

from silog.logformat.taxonomy import intent_span


@dataclass(frozen=True)
class ChainOfThought:
    perceive: str
    predict: str
    judge: str
    plan: str

    def text(self, intent: str) -> str:
        return (
            f"Perceive: {self.perceive} Predict: {self.predict} Judge: {self.judge} "
            f"Plan: {self.plan} {intent_span(intent)}"
        )


EMPTY_COT = ChainOfThought("", "", "", "")
