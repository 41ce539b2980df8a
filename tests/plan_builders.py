"""Hand-made plan runs for the eval and diff tests: plans whose trajectories and intents the
test chose, so every metric has a value to check by hand."""

from __future__ import annotations

from typing import Any

import numpy as np

from silog.logformat.taxonomy import INTENT_INDEX
from silog.planner.plan_log import PlanRunInfo
from silog.planner.results import ClipPlan


def hand_made_plan(
    t: int, frame_name: str, trajectory: np.ndarray, intent: str, **fields: Any
) -> ClipPlan:
    return ClipPlan(
        log_time_ns=t,
        frame_name=frame_name,
        trajectory=trajectory.astype(np.float32),
        intent_index=INTENT_INDEX[intent],
        intent_name=intent,
        forced_intent=False,
        decoded_intent_index=INTENT_INDEX[intent],
        parse_ok=True,
        cot_text=f"Plan: hand-made. <INTENT>{intent}</INTENT>",
        cot_latency_ms=1.0,
        action_latency_ms=1.0,
        **fields,
    )


def run_info(run: str, checkpoint_hash: str | None = None) -> PlanRunInfo:
    return PlanRunInfo(
        run, checkpoint_hash or f"sha256:{run * 8}", f"/ckpt/{run}", {}, 1.5, False, None
    )
