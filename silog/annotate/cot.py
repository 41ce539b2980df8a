"""The 4-step chain-of-thought: Perceive, Predict, Judge, Plan, then <INTENT>name</INTENT>."""

from __future__ import annotations

import re
from dataclasses import dataclass

INTENT_SPAN = re.compile(r"<INTENT>\s*([a-z_]+)\s*</INTENT>")


@dataclass(frozen=True)
class ChainOfThought:
    perceive: str
    predict: str
    judge: str
    plan: str

    def text(self, intent: str) -> str:
        return (
            f"Perceive: {self.perceive} Predict: {self.predict} Judge: {self.judge} "
            f"Plan: {self.plan} <INTENT>{intent}</INTENT>"
        )


EMPTY_COT = ChainOfThought("", "", "", "")
