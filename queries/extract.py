"""One log -> its rows of the ``clips`` and ``logs`` tables.

Only the summary and the ``/label/clip`` and ``/wod/rated_trajectories`` channels are read
(the mcap reader seeks to their chunks), decoded with the schema text stored in the log.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

import pyarrow as pa

from silog.log_reader import LogSummary, iter_raw_messages, read_summary
from silog.logformat import topics
from silog.logformat.clips import CLIP_PERIOD_FRAMES
from silog.logs.decoding import decode_or_raise
from silog.queries.tables import CLIPS, LOGS, WINDOW_FUTURE_S, WINDOW_PAST_S
from silog.schema_decoder import SchemaDecoder

_HASH_BLOCK = 1 << 20
# Shared by every log of a build: decoders are built once per distinct schema text.
_DECODER = SchemaDecoder()
_CLIP_SLOT_NS = int(CLIP_PERIOD_FRAMES * 1e8)  # a clip owns the 0.5 s that follow its anchor


def log_key(path: Path) -> str:
    """A stable file name for a log's fragments: a hash of its absolute path."""
    return hashlib.blake2b(str(path.resolve()).encode(), digest_size=8).hexdigest()


def content_hash(path: Path) -> str:
    digest = hashlib.blake2b(digest_size=16)
    with open(path, "rb") as stream:
        while block := stream.read(_HASH_BLOCK):
            digest.update(block)
    return digest.hexdigest()


def extract_log(
    path: Path, summary: LogSummary | None = None, *, check_crc: bool = True
) -> tuple[pa.Table, pa.Table]:
    """The clips and logs rows of one log (``summary``: its summary, where read already).
    Raises silog.log_reader.LogError on bad files."""
    if summary is None:
        summary = read_summary(path, check_crc=check_crc)
    key = log_key(path)
    wod = summary.metadata.get("wod", {})
    silog_meta = summary.metadata.get("silog", {})
    sequence_id = wod.get("sequence_id") or silog_meta.get("sequence_id") or path.stem
    split = wod.get("split", "")
    cluster = wod.get("scenario_cluster", "")
    start_ns = summary.statistics.message_start_time
    end_ns = summary.statistics.message_end_time
    present = {c.topic for c in summary.channels.values()}

    rated_times: list[int] = []
    labels: list[tuple[int, Any]] = []
    wanted = [t for t in (topics.LABEL_CLIP, topics.WOD_RATED) if t in present]
    decoder = _DECODER
    if wanted:
        for schema, channel, message in iter_raw_messages(summary, wanted, check_crc=check_crc):
            if channel.topic == topics.WOD_RATED:
                rated_times.append(message.log_time)
            elif schema is not None:
                label = decode_or_raise(decoder, summary, channel.topic, schema, message.data)
                labels.append((message.log_time, label))
    rows = [
        _clip_row(t, label, path, key, sequence_id, split, cluster, start_ns, end_ns, rated_times)
        for t, label in labels
    ]
    clips = pa.Table.from_pylist(rows, schema=CLIPS)
    log_row = {
        "log": str(path.resolve()),
        "log_key": key,
        "content_hash": content_hash(path),
        "size_bytes": summary.size,
        "sequence_id": sequence_id,
        "split": split,
        "scenario_cluster": cluster,
        "start": start_ns / 1e9,
        "end": end_ns / 1e9,
        "duration": (end_ns - start_ns) / 1e9,
        "message_count": summary.statistics.message_count,
        "clip_count": len(rows),
        "topics": sorted(present),
        "annotator": summary.metadata.get("annotation", {}).get("annotator", ""),
    }
    return clips, pa.Table.from_pylist([log_row], schema=LOGS)


def _clip_row(
    t: int,
    label: Any,
    path: Path,
    key: str,
    sequence_id: str,
    split: str,
    cluster: str,
    start_ns: int,
    end_ns: int,
    rated_times: list[int],
) -> dict[str, object]:
    facts = label.facts
    return {
        "log": str(path.resolve()),
        "log_key": key,
        "sequence_id": sequence_id,
        "split": split,
        "scenario_cluster": cluster,
        "clip_index": label.clip_index,
        "frame_name": label.frame_name,
        "frame_index": label.frame_index,
        "t_anchor": t / 1e9,
        "t_start": max(start_ns, t - int(WINDOW_PAST_S * 1e9)) / 1e9,
        "t_end": min(end_ns, t + int(WINDOW_FUTURE_S * 1e9)) / 1e9,
        "route_command": label.route_command,
        "has_kinematics": label.has_kinematics,
        "lon_action": label.lon_action,
        "lat_action": label.lat_action,
        "intent": label.intent,
        "intent_source": label.intent_source,
        "rule_intent": label.rule_intent,
        "needs_llm": label.needs_llm,
        "validator_overrode": label.validator_overrode,
        "proposed_intent": label.proposed_intent,
        "confidence": label.confidence,
        "annotator": label.annotator,
        "speed_start": facts.start_speed,
        "speed_end": facts.end_speed,
        "heading_change": facts.heading_change_deg,
        "lateral_offset": facts.lateral_displacement,
        "forward_offset": facts.forward_displacement,
        "has_rated_trajectories": any(t <= r < t + _CLIP_SLOT_NS for r in rated_times),
        "cot_text": label.cot_text,
        "vqa_count": len(label.vqa),
        # Logs labelled before counterfactual pairs existed have a ClipLabel without them.
        "counterfactual_group": getattr(label, "counterfactual_group", ""),
        "counterfactual_variant": getattr(label, "counterfactual_variant", ""),
        "counterfactual_decision": getattr(label, "counterfactual_decision", False),
    }
