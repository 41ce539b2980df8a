"""The index's tables: one Parquet fragment per log and table, with these Arrow schemas.

``docs/INDEX.md`` describes every column. Times are seconds of log time (the 10 Hz frame index
times 0.1 s for WOD-E2E logs); a clip's window is its anchor frame's 4 s past and 5 s future,
clamped to the log.
"""

from __future__ import annotations

import pyarrow as pa

CLIPS = pa.schema(
    [
        ("log", pa.string()),
        ("log_key", pa.string()),
        ("sequence_id", pa.string()),
        ("split", pa.string()),
        ("scenario_cluster", pa.string()),
        ("clip_index", pa.int32()),
        ("frame_name", pa.string()),
        ("frame_index", pa.int32()),
        ("t_anchor", pa.float64()),
        ("t_start", pa.float64()),
        ("t_end", pa.float64()),
        ("route_command", pa.string()),
        ("has_kinematics", pa.bool_()),
        ("lon_action", pa.string()),
        ("lat_action", pa.string()),
        ("intent", pa.string()),
        ("intent_source", pa.string()),
        ("rule_intent", pa.string()),
        ("needs_llm", pa.bool_()),
        ("validator_overrode", pa.bool_()),
        ("proposed_intent", pa.string()),
        ("confidence", pa.float32()),
        ("annotator", pa.string()),
        ("speed_start", pa.float32()),
        ("speed_end", pa.float32()),
        ("heading_change", pa.float32()),
        ("lateral_offset", pa.float32()),
        ("forward_offset", pa.float32()),
        ("has_rated_trajectories", pa.bool_()),
        ("cot_text", pa.string()),
        ("vqa_count", pa.int32()),
        ("counterfactual_group", pa.string()),
        ("counterfactual_variant", pa.string()),
        ("counterfactual_decision", pa.bool_()),
    ]
)

LOGS = pa.schema(
    [
        ("log", pa.string()),
        ("log_key", pa.string()),
        ("content_hash", pa.string()),
        ("size_bytes", pa.int64()),
        ("sequence_id", pa.string()),
        ("split", pa.string()),
        ("scenario_cluster", pa.string()),
        ("start", pa.float64()),
        ("end", pa.float64()),
        ("duration", pa.float64()),
        ("message_count", pa.int64()),
        ("clip_count", pa.int32()),
        ("topics", pa.list_(pa.string())),
        ("annotator", pa.string()),
    ]
)

# One row per evaluated clip and plan run, written by `silog eval --index`; joined onto the
# clips (by frame name) when `silog query --run NAME` filters.
PREDICTIONS = pa.schema(
    [
        ("run", pa.string()),
        ("checkpoint", pa.string()),
        ("log", pa.string()),
        ("log_key", pa.string()),
        ("frame_name", pa.string()),
        ("clip_index", pa.int32()),
        ("planned_intent", pa.string()),
        ("decoded_intent", pa.string()),
        ("intent_correct", pa.bool_()),
        ("parse_ok", pa.bool_()),
        ("ade3", pa.float32()),
        ("ade5", pa.float32()),
        ("fde3", pa.float32()),
        ("fde5", pa.float32()),
        ("rfs", pa.float32()),
        ("inside_trust_region", pa.bool_()),
        ("top_rated_ade5", pa.float32()),
        ("rfs_best_intent", pa.float32()),
        ("rfs_decoded_intent", pa.float32()),
        ("mped5", pa.float32()),
        ("distilled", pa.bool_()),
        ("guidance_scale", pa.float32()),
    ]
)

TABLES: dict[str, pa.Schema] = {"clips": CLIPS, "logs": LOGS, "predictions": PREDICTIONS}

# A clip's window around its anchor: the horizon its past and future states cover.
WINDOW_PAST_S = 4.0
WINDOW_FUTURE_S = 5.0
