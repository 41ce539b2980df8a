"""A plan run's trajectories at the test split's submission frames -> a WOD-E2E submission.

The frames come from ``test_sequence_frames_for_submission.json`` (or its ``_as_list.txt``) or,
by default, from each log's ``wod`` metadata (``submission_frame_name``, stored by the
converter). Each frame's prediction is the run's ``/plan/<run>/trajectory`` message of that
frame name: the converter and ``silog annotate`` make the submission frame a clip, so a run
over the logs plans it. Logs are only read.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from silog.converters.wod.submission import (
    DEFAULT_NAME,
    FramePrediction,
    PredictionValueError,
    SubmissionError,
    SubmissionMetadata,
    SubmissionMetadataError,
    WrittenSubmission,
    check_prediction,
    verify_submission,
    write_submission,
)
from silog.log_reader import LogSummary, iter_raw_messages, read_summary
from silog.logformat import topics
from silog.logformat.frames import frame_name, split_frame_name
from silog.logs.decoding import decode_or_raise
from silog.schema_decoder import SchemaDecoder

FROM_LOG_METADATA = "log metadata (wod.submission_frame_name)"


class SubmissionInputError(ValueError):
    """Logs or a frames file that cannot say which frames to submit: a usage error."""


class MissingPredictionsError(SubmissionError):
    """Requested frames the run has no trajectory for."""

    def __init__(self, run: str, missing: list[str], hint: str = "") -> None:
        self.missing = missing
        shown = ", ".join(missing[:20]) + (
            f" ... ({len(missing)} in all)" if len(missing) > 20 else ""
        )
        super().__init__(
            f"plan run {run!r} has no trajectory for {len(missing)} requested frame(s): {shown}"
            + (f"; {hint}" if hint else "")
            + " (--allow-missing writes the submission without them)"
        )


@dataclass(frozen=True)
class SubmissionExport:
    """What ``export_wod_submission`` did."""

    run: str
    frames_source: str
    frames_requested: int
    written: WrittenSubmission
    missing: list[str]  # requested frames without a prediction (only with allow_missing)
    unrequested: int  # the run's trajectories at frames not requested: left out
    logs: list[str]
    logs_without_run: list[str]
    metadata: SubmissionMetadata
    problems: list[str] = field(default_factory=list)  # read-back differences; empty: verified

    @property
    def verified(self) -> bool:
        return not self.problems

    def to_json(self) -> dict[str, Any]:
        return {
            "run": self.run,
            "frames_source": self.frames_source,
            "frames_requested": self.frames_requested,
            "predictions": self.written.predictions,
            "missing": self.missing,
            "unrequested_predictions": self.unrequested,
            "shards": [str(p) for p in self.written.shards],
            "archive": str(self.written.archive),
            "archive_bytes": self.written.archive.stat().st_size,
            "removed_stale_shards": [str(p) for p in self.written.removed_stale],
            "logs": self.logs,
            "logs_without_run": self.logs_without_run,
            "metadata": self.metadata.to_json(),
            "verified": self.verified,
            "problems": self.problems,
        }


def find_logs(sources: Iterable[Path]) -> list[Path]:
    """Log files, and the ``*.mcap`` under directories (recursively, hidden files skipped)."""
    found: set[Path] = set()
    for source in sources:
        source = Path(source)
        if source.is_dir():
            found.update(p.resolve() for p in source.rglob("*.mcap") if not p.name.startswith("."))
        elif source.is_file():
            found.add(source.resolve())
        else:
            raise SubmissionInputError(f"no such log or directory: {source}")
    if not found:
        raise SubmissionInputError(f"no *.mcap logs in {', '.join(map(str, sources))}")
    return sorted(found)


def read_frames_file(path: Path) -> list[str]:
    """Frame names from ``test_sequence_frames_for_submission.json`` (``{"<sequence id>":
    frame_index}``) or from a text file of one frame name per line (the ``_as_list.txt``)."""
    try:
        text = path.read_text()
    except OSError as exc:
        raise SubmissionInputError(f"cannot read frames file {path}: {exc}") from exc
    if path.suffix.lower() != ".json":
        names = []
        for number, line in enumerate(text.splitlines(), start=1):
            if line.strip():
                try:
                    split_frame_name(line.strip())
                except ValueError as exc:
                    raise SubmissionInputError(f"{path}:{number}: {exc}") from None
                names.append(line.strip())
        return sorted(set(names))
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise SubmissionInputError(f"{path}: not JSON: {exc}") from None
    if not isinstance(data, dict):
        raise SubmissionInputError(f"{path}: expected a JSON object {{sequence id: frame index}}")
    names = []
    for sequence_id, index in data.items():
        # bool is an int to Python, and never a frame index.
        if not isinstance(index, int) or isinstance(index, bool) or index < 0:
            raise SubmissionInputError(
                f"{path}: sequence {sequence_id}: frame index {index!r} is not an integer >= 0"
            )
        names.append(frame_name(sequence_id, index))
    return sorted(names)


def frames_from_logs(summaries: list[LogSummary]) -> list[str]:
    """Each log's submission frame, from its ``wod`` metadata record."""
    names: set[str] = set()
    without: list[str] = []
    for summary in summaries:
        name = summary.metadata.get("wod", {}).get("submission_frame_name", "")
        if name:
            names.add(name)
        else:
            without.append(str(summary.path))
    if without:
        raise SubmissionInputError(
            f"{len(without)} log(s) name no submission frame in their metadata (not converted "
            f"from the test split with its test_sequence_frames_for_submission.json?): "
            f"{', '.join(without[:5])}{' ...' if len(without) > 5 else ''}; pass --frames"
        )
    return sorted(names)


@dataclass(frozen=True)
class CollectedPlans:
    predictions: dict[str, FramePrediction]  # requested frame name -> prediction
    unrequested: int
    logs_without_run: list[str]


def collect_predictions(
    summaries: list[LogSummary], run: str, wanted: set[str], *, check_crc: bool = True
) -> CollectedPlans:
    """The run's trajectories at the ``wanted`` frames. The same frame planned in two logs
    (a log given twice, or two copies) must have the same waypoints."""
    topic = topics.plan_trajectory_topic(run)
    decoder = SchemaDecoder()
    found: dict[str, tuple[FramePrediction, Path]] = {}
    unrequested = 0
    without_run: list[str] = []
    for summary in summaries:
        log = summary.path
        if not any(c.topic == topic for c in summary.channels.values()):
            without_run.append(str(log))
            continue
        for schema, _channel, message in iter_raw_messages(
            summary, topics=[topic], check_crc=check_crc
        ):
            if schema is None:
                continue
            planned = decode_or_raise(decoder, summary, topic, schema, message.data)
            name = str(planned.frame_name)
            if name not in wanted:
                unrequested += 1
                continue
            prediction = FramePrediction(
                name,
                np.asarray(planned.trajectory.pos_x),
                np.asarray(planned.trajectory.pos_y),
            )
            try:
                check_prediction(prediction)
            except PredictionValueError as exc:
                raise PredictionValueError(f"{log}: {topic}: {exc}") from None
            earlier = found.get(name)
            if earlier is not None and not earlier[0].same_as(prediction):
                raise PredictionValueError(
                    f"frame {name}: run {run!r} planned it differently in {earlier[1]} and {log}"
                )
            found[name] = (prediction, log)
    return CollectedPlans({k: v for k, (v, _) in found.items()}, unrequested, without_run)


def export_wod_submission(
    sources: Iterable[Path],
    run: str,
    out_dir: Path,
    metadata: SubmissionMetadata,
    *,
    frames_file: Path | None = None,
    name: str = DEFAULT_NAME,
    shards: int = 1,
    allow_missing: bool = False,
    on_cut_short: Callable[[str], None] | None = None,
    check_crc: bool = True,
) -> SubmissionExport:
    """Write the submission of ``run`` and read it back.

    A log cut short is read up to its cut and its warning handed to ``on_cut_short`` (which
    may stop the run); a damaged log raises LogError: a submission missing a log's frames
    would be wrong, so it is not skipped. ``check_crc`` off skips the logs' checksums.

    Raises :class:`SubmissionMetadataError` and :class:`SubmissionInputError` (usage errors)
    before reading any plan, :class:`MissingPredictionsError` when requested frames have no
    trajectory (unless ``allow_missing``), and other :class:`SubmissionError` on bad values.
    """
    topics.validate_run_name(run)
    missing_fields = metadata.missing_required()
    if missing_fields:
        raise SubmissionMetadataError(missing_fields)
    logs = find_logs(sources)
    summaries = [read_summary(log, check_crc=check_crc) for log in logs]
    for summary in summaries:
        if summary.warning is not None and on_cut_short is not None:
            on_cut_short(summary.warning)
    if frames_file is not None:
        requested = read_frames_file(frames_file)
        frames_source = str(frames_file)
    else:
        requested = frames_from_logs(summaries)
        frames_source = FROM_LOG_METADATA
    if not requested:
        raise SubmissionInputError(f"{frames_source} requests no frames")
    collected = collect_predictions(summaries, run, set(requested), check_crc=check_crc)
    missing = [f for f in requested if f not in collected.predictions]
    if missing and not allow_missing:
        if len(collected.logs_without_run) == len(logs):
            hint = f"no log given has the run's {topics.plan_trajectory_topic(run)} channel"
        else:
            # Logs converted before the submission frame became a clip have no clip there.
            hint = (
                "a frame the run did not plan is not a clip of its log: plan logs that "
                "`silog convert` or `silog annotate` wrote with the submission frame as a clip"
            )
        raise MissingPredictionsError(run, missing, hint)
    predictions = [collected.predictions[f] for f in requested if f in collected.predictions]
    written = write_submission(out_dir, predictions, metadata, name=name, shards=shards)
    return SubmissionExport(
        run=run,
        frames_source=frames_source,
        frames_requested=len(requested),
        written=written,
        missing=missing,
        unrequested=collected.unrequested,
        logs=[str(p) for p in logs],
        logs_without_run=collected.logs_without_run,
        metadata=metadata,
        problems=verify_submission(written, predictions, metadata),
    )
