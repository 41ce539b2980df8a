"""The intent bridge: decoded CoT text -> one of the 20 intent classes for the action head.

The SI paper's bridge regex-extracts ``<INTENT>name</INTENT>`` and looks the name up in the
fixed taxonomy; a missing span or an unknown name falls back to a default class so the flow
head always gets a well-formed condition. :class:`ParseStats` counts the fallbacks, and
``silog plan`` reports their share as ``parse_failure_rate``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from silog.logformat.taxonomy import INTENT_INDEX, INTENT_SPAN, INTENT_SPAN_OPEN

# A parse failure means we do not know what the reasoning decided, so the fallback must not
# invent a manoeuvre: lane_keeping continues the current lane at a steady speed, whereas a
# lane change, turn or stop (braking included) would act on something the model never said.
DEFAULT_INTENT = "lane_keeping"

# The span's content is checked after INTENT_SPAN has found it, so that an empty or malformed
# span gets its own reason instead of reading as "no span".
_NAME = re.compile(r"[a-z_]+")


@dataclass(frozen=True)
class IntentParse:
    index: int  # 0..19; the fallback class when not ok
    name: str
    ok: bool
    reason: str  # "" when ok


def _fallback(reason: str) -> IntentParse:
    return IntentParse(INTENT_INDEX[DEFAULT_INTENT], DEFAULT_INTENT, False, reason)


def parse_intent(text: str) -> IntentParse:
    """The class of the last ``<INTENT> name </INTENT>`` span (tags in any case, whitespace
    around the name allowed), or the fallback with the reason it was taken."""
    spans = INTENT_SPAN.findall(text)
    if not spans:
        # A decode cut off by the length budget opens the span but never closes it.
        if INTENT_SPAN_OPEN.search(text):
            return _fallback("unterminated intent span")
        return _fallback("no intent span")
    # The last span wins: it is the model's final word if it revised itself.
    content = spans[-1].strip()
    if not content:
        return _fallback("empty intent span")
    name = content.lower()
    if not _NAME.fullmatch(name):
        return _fallback(f"malformed intent {content!r}")
    if name not in INTENT_INDEX:
        return _fallback(f"unknown intent {name!r}")
    return IntentParse(INTENT_INDEX[name], name, True, "")


@dataclass
class ParseStats:
    """Running parse-failure rate of the bridge."""

    total: int = 0
    failures: int = 0

    def add(self, parse: IntentParse) -> None:
        self.total += 1
        if not parse.ok:
            self.failures += 1

    @property
    def rate(self) -> float:
        """Failures per parse; 0.0 before the first parse."""
        return self.failures / self.total if self.total else 0.0
