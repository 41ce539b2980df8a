"""The closed label spaces of the SI paper (appendix, "Intent and Meta-Action Taxonomies").

Indices are part of the contract: the planner's CFG embedder rows, the tokenizer and every
stored label use them, so the order of these tuples never changes.
"""

from __future__ import annotations

import re

INTENTS: tuple[str, ...] = (
    "cruising",  # 0
    "lane_keeping",  # 1
    "following",  # 2
    "lane_change_left",  # 3
    "lane_change_right",  # 4
    "turning_left",  # 5
    "turning_right",  # 6
    "u_turn",  # 7
    "starting",  # 8
    "stopping",  # 9
    "waiting",  # 10
    "accelerating",  # 11
    "decelerating",  # 12
    "braking",  # 13
    "yielding",  # 14
    "overtaking",  # 15
    "merging",  # 16
    "avoiding_obstacle",  # 17
    "parking",  # 18
    "reversing",  # 19
)
INTENT_INDEX: dict[str, int] = {name: index for index, name in enumerate(INTENTS)}

INTENT_GROUPS: dict[str, tuple[str, ...]] = {
    "longitudinal": (
        "cruising",
        "lane_keeping",
        "following",
        "starting",
        "stopping",
        "waiting",
        "accelerating",
        "decelerating",
        "braking",
    ),
    "lateral": ("lane_change_left", "lane_change_right", "turning_left", "turning_right", "u_turn"),
    "complex": ("yielding", "overtaking", "merging", "avoiding_obstacle"),
    "special_low_speed": ("parking", "reversing"),
}

# The intent span closes a chain of thought: ``<INTENT>name</INTENT>``, written so by
# :func:`intent_span`. Read back, the tags match in any case and a span is whatever sits between
# an opening and the next closing tag, with no tag inside ("<INTENT>a <INTENT>b</INTENT>" holds
# "b"). The name inside is compared lower-cased. Labelers write the upper-case tags, but the
# planner's tokenizer lower-cases text and a language model may echo either spelling, so
# "<intent>Yielding</intent>" is the same intent as "<INTENT>yielding</INTENT>": the bridge reads
# it as yielding and a plan log does not count it as reasoning.
INTENT_SPAN = re.compile(r"<intent>([^<]*)</intent>", re.IGNORECASE)
INTENT_SPAN_OPEN = re.compile(r"<intent>", re.IGNORECASE)


def intent_span(name: str) -> str:
    """The span that states intent ``name`` at the end of a chain of thought."""
    return f"<INTENT>{name}</INTENT>"


# Rare in real driving: the long tail, as the SI paper calls it.
LONG_TAIL_INTENTS: frozenset[str] = frozenset(
    {"u_turn", "reversing", "parking", "yielding", "avoiding_obstacle", "overtaking", "merging"}
)

LONGITUDINAL_ACTIONS: tuple[str, ...] = (
    "stop",
    "reverse",
    "stopping",
    "starting",
    "accelerate",
    "decelerate",
    "maintain_speed",
)
LATERAL_ACTIONS: tuple[str, ...] = (
    "steer_left",
    "steer_right",
    "nudge_left",
    "nudge_right",
    "reverse_left",
    "reverse_right",
    "maintain",
)
