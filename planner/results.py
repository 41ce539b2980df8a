"""What the planner produces for one clip: the record ``silog plan`` and ``replay --plan`` write."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class ClipPlan:
    """The planner's output at one 2 Hz clip anchor.

    Trajectories are in the anchor's ego frame (base_link: +x forward, +y left), 20 points at
    4 Hz, t = 0.25 ... 5 s, like ``/ego/future``.
    """

    log_time_ns: int  # the clip's anchor time, the log time of its /label/clip message
    frame_name: str
    trajectory: np.ndarray  # (20, 2) float32
    intent_index: int  # 0..19: the decoded intent, or the forced one
    intent_name: str
    forced_intent: bool  # --intent overrode the decoded intent
    decoded_intent_index: int  # what the CoT said (the fallback class when parsing failed)
    parse_ok: bool  # the CoT ended in a well-formed <INTENT>name</INTENT> span
    cot_text: str
    cot_latency_ms: float
    action_latency_ms: float
    sweep: np.ndarray | None = None  # (20, 20, 2): one trajectory per intent, taxonomy order
    # The decoding constraint overrode the model's own choice to give the CoT its span.
    constrained: bool = False
    extra: dict[str, float] = field(default_factory=dict)
