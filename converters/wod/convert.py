"""``silog convert wod``: a split's shards -> one MCAP log per sequence.

Two passes: :func:`catalog_split` finds every sequence's records, then each sequence is read by
offset and written by one worker process. Logs appear under their final names only when complete,
so ``resume`` can trust that a log that exists is finished.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import time
from collections import Counter
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from silog.annotate.choice import AnnotatorChoice
from silog.annotate.label import Annotator
from silog.converters.interface import Frame, SequenceMetadata, write_sequence
from silog.converters.wod.catalog import RecordLocation, catalog_split, find_shards
from silog.converters.wod.codec import FrameDecodeError, decode_frame
from silog.converters.wod.frame import CameraName
from silog.converters.wod.issues import InputIssue, IssueKind, StrictModeError, count_by_kind
from silog.converters.wod.side_files import (
    SCENARIO_CLUSTERS_FILE,
    SUBMISSION_FRAMES_FILE,
    SideFiles,
    read_side_files,
)
from silog.converters.wod.splits import split_of_shard
from silog.converters.wod.tfrecord import TFRecordError, read_payload
from silog.converters.wod.to_mcap import FrameBuilder
from silog.log_reader import is_complete_mcap
from silog.logformat.clips import extra_anchors
from silog.orphans import exit_with_parent
from silog.output_lock import hold_workers_lock, output_lock

CONVERTER = "converters.wod"

__all__ = ["SCENARIO_CLUSTERS_FILE", "SUBMISSION_FRAMES_FILE", "ConvertOptions", "convert_wod"]


@dataclass(frozen=True)
class ConvertOptions:
    out_dir: Path
    cameras: tuple[CameraName, ...] = tuple(CameraName)[1:]
    workers: int = 1
    resume: bool = False
    strict: bool = False
    compression: str = "none"
    split: str | None = None  # inferred from shard names when None
    scenario_clusters: Path | None = None
    submission_frames: Path | None = None
    annotator: AnnotatorChoice = field(default_factory=AnnotatorChoice)


@dataclass(frozen=True)
class SequenceResult:
    sequence_id: str
    path: Path | None  # None when no frame could be written
    frames: int
    images: int
    bytes_read: int
    issues: list[InputIssue]
    label_counts: dict[str, int] = field(default_factory=dict)
    fell_back_to_rules: int = 0  # clips the annotator left to its rules fallback


@dataclass
class ConvertReport:
    shards: int = 0
    input_bytes: int = 0
    sequences_written: int = 0
    sequences_skipped: int = 0  # already converted (--resume)
    sequences_failed: int = 0
    frames: int = 0
    images: int = 0
    output_bytes: int = 0
    seconds: float = 0.0
    logs: list[str] = field(default_factory=list)
    issues: list[InputIssue] = field(default_factory=list)
    label_counts: Counter[str] = field(default_factory=Counter)
    label_warnings: list[str] = field(default_factory=list)
    fell_back_to_rules: int = 0
    warnings: list[str] = field(default_factory=list)  # nothing skipped, but worth saying

    def to_json(self) -> dict[str, Any]:
        return {
            "shards": self.shards,
            "input_bytes": self.input_bytes,
            "sequences_written": self.sequences_written,
            "sequences_skipped": self.sequences_skipped,
            "sequences_failed": self.sequences_failed,
            "frames": self.frames,
            "images": self.images,
            "output_bytes": self.output_bytes,
            "seconds": round(self.seconds, 3),
            "logs": self.logs,
            "label_counts": dict(sorted(self.label_counts.items())),
            "label_warnings": self.label_warnings,
            "fell_back_to_rules": self.fell_back_to_rules,
            "warnings": self.warnings,
            "issue_counts": count_by_kind(self.issues),
            "issues": [i.to_json() for i in self.issues],
        }


class ConvertProgress:
    """Callbacks the CLI turns into progress bars; all run in the main process."""

    def catalog_started(self, shards: int, total_bytes: int) -> None: ...
    def shard_cataloged(self, shard: Path, records: int) -> None: ...
    def conversion_started(self, frames: int, total_bytes: int, skipped_frames: int) -> None: ...
    def frames_done(self, frames: int, payload_bytes: int) -> None: ...


def log_path(out_dir: Path, sequence_id: str) -> Path:
    return out_dir / f"{sequence_id}.mcap"


def convert_wod(
    sources: list[Path], options: ConvertOptions, progress: ConvertProgress | None = None
) -> ConvertReport:
    """Convert every sequence found in ``sources`` (shard files or directories)."""
    progress = progress or ConvertProgress()
    started = time.monotonic()
    shards = find_shards(sources)
    if not shards:
        raise FileNotFoundError(f"no *.tfrecord* shards in {', '.join(map(str, sources))}")
    split = options.split or _common_split(shards)
    side = read_side_files(shards, options.scenario_clusters, options.submission_frames)
    # Everything that reads only the input comes first; then the folder is ours alone.
    with output_lock(options.out_dir) as workers_lock:
        return _convert_locked(shards, split, side, options, progress, workers_lock, started)


def _convert_locked(
    shards: list[Path],
    split: str,
    side: SideFiles,
    options: ConvertOptions,
    progress: ConvertProgress,
    workers_lock: Path,
    started: float,
) -> ConvertReport:
    _remove_partials(options.out_dir)
    report = ConvertReport(shards=len(shards))
    if split == "unknown":
        report.warnings.append(
            "no shard name starts with a split name (training_, val_, test_): the logs say "
            "split 'unknown'; pass --split to name it"
        )
    progress.catalog_started(len(shards), sum(p.stat().st_size for p in shards))
    catalog = catalog_split(shards, strict=options.strict, on_shard_done=progress.shard_cataloged)
    if len(catalog.empty_shards) == len(shards):
        raise ValueError(
            f"every shard is empty (no record): {', '.join(map(str, catalog.empty_shards))}"
        )
    report.warnings.extend(f"{p}: empty shard (no record)" for p in catalog.empty_shards)
    report.input_bytes = catalog.total_bytes
    report.issues.extend(catalog.issues)
    report.label_warnings = options.annotator.unmatched_labels(
        {s: {r.index for r in records} for s, records in catalog.sequences.items()}
    )

    todo: list[str] = []
    skipped_frames = 0
    for sequence_id, records in catalog.sequences.items():
        target = log_path(options.out_dir, sequence_id)
        if options.resume and is_complete_mcap(target):
            report.sequences_skipped += 1
            report.logs.append(str(target))
            skipped_frames += len(records)
        else:
            todo.append(sequence_id)
    progress.conversion_started(
        sum(len(catalog.sequences[s]) for s in todo),
        sum(catalog.sequence_bytes(s) for s in todo),
        skipped_frames,
    )

    jobs = [
        _SequenceJob(
            sequence_id=s,
            records=catalog.sequences[s],
            shards=catalog.shards,
            options=options,
            wod_metadata=_wod_metadata(s, split, side),
            annotator=options.annotator.for_sequence(s),
        )
        for s in todo
    ]
    for result in _run_jobs(jobs, options.workers, progress, workers_lock):
        report.issues.extend(result.issues)
        report.frames += result.frames
        report.images += result.images
        report.label_counts.update(result.label_counts)
        report.fell_back_to_rules += result.fell_back_to_rules
        if result.path is None:
            report.sequences_failed += 1
        else:
            report.sequences_written += 1
            report.logs.append(str(result.path))
            report.output_bytes += result.path.stat().st_size
    report.logs.sort()
    report.seconds = time.monotonic() - started
    return report


@dataclass(frozen=True)
class _SequenceJob:
    sequence_id: str
    records: list[RecordLocation]
    shards: list[Path]
    options: ConvertOptions
    wod_metadata: dict[str, str]  # the log's "wod" metadata record
    annotator: Annotator | None


_progress_queue: Any = None


def _init_worker(queue: Any, parent_pid: int, workers_lock: Path) -> None:
    global _progress_queue, _workers_lock_fd
    exit_with_parent(parent_pid)
    _workers_lock_fd = hold_workers_lock(workers_lock)
    _progress_queue = queue


_workers_lock_fd: int | None = None  # held for the worker's life; the kernel drops it at exit


def _run_jobs(
    jobs: list[_SequenceJob], workers: int, progress: ConvertProgress, workers_lock: Path
) -> list[SequenceResult]:
    if workers <= 1 or len(jobs) <= 1:
        return [convert_sequence(job, progress.frames_done) for job in jobs]
    context = multiprocessing.get_context("spawn")
    queue = context.Queue()
    results: list[SequenceResult] = []
    pool = ProcessPoolExecutor(
        max_workers=workers,
        mp_context=context,
        initializer=_init_worker,
        initargs=(queue, os.getpid(), workers_lock),
    )
    try:
        pending = {pool.submit(_convert_in_worker, job) for job in jobs}
        while pending:
            _drain(queue, progress)
            done = {f for f in pending if f.done()}
            for future in done:
                results.append(future.result())
            pending -= done
            if pending:
                time.sleep(0.05)
        _drain(queue, progress)
    finally:
        # After a failure (--strict, Ctrl-C) the sequences not yet started are not started.
        pool.shutdown(wait=True, cancel_futures=True)
    return results


def _drain(queue: Any, progress: ConvertProgress) -> None:
    while not queue.empty():
        frames, payload_bytes = queue.get_nowait()
        progress.frames_done(frames, payload_bytes)


def _convert_in_worker(job: _SequenceJob) -> SequenceResult:
    return convert_sequence(job, lambda frames, size: _progress_queue.put((frames, size)))


def convert_sequence(job: _SequenceJob, on_frame: Callable[[int, int], None]) -> SequenceResult:
    """Read one sequence's records by offset and write its log."""
    issues: list[InputIssue] = []

    def report(issue: InputIssue) -> None:
        if job.options.strict:
            raise StrictModeError(issue)
        issues.append(issue)

    sequence = _WodSequence(job, report, on_frame)
    written = write_sequence(
        sequence,
        log_path(job.options.out_dir, job.sequence_id),
        annotator=job.annotator,
        compression=job.options.compression,
    )
    if written is None:
        return SequenceResult(job.sequence_id, None, 0, 0, sequence.bytes_read, issues)
    return SequenceResult(
        job.sequence_id,
        written.path,
        written.frames,
        written.images,
        sequence.bytes_read,
        issues,
        written.label_counts,
        written.fell_back_to_rules,
    )


class _WodSequence:
    """One sequence of a split, its records read by offset from the shards: the WOD-E2E
    adapter's :class:`~silog.converters.interface.SequenceSource`."""

    def __init__(
        self,
        job: _SequenceJob,
        report: Callable[[InputIssue], None],
        on_frame: Callable[[int, int], None],
    ) -> None:
        self.job = job
        self.sequence_id = job.sequence_id
        self.report = report
        self.on_frame = on_frame
        self.builder = FrameBuilder(job.options.cameras, report, extra_anchors(job.wod_metadata))
        self.bytes_read = 0

    def frames(self) -> Iterator[Frame]:
        job = self.job
        streams: dict[int, Any] = {}
        try:
            for record in job.records:
                shard = job.shards[record.shard]
                stream = streams.get(record.shard)
                if stream is None:
                    stream = streams[record.shard] = open(shard, "rb")  # noqa: SIM115
                self.bytes_read += record.length
                try:
                    frame = decode_frame(read_payload(stream, shard, record.header))
                except TFRecordError as exc:
                    self.report(
                        InputIssue(
                            IssueKind.CORRUPT_DATA,
                            str(shard),
                            exc.reason,
                            record.offset,
                            f"{job.sequence_id}-{record.index:03d}",
                        )
                    )
                    continue
                except FrameDecodeError as exc:
                    self.report(
                        InputIssue(IssueKind.NOT_A_FRAME, str(shard), str(exc), record.offset)
                    )
                    continue
                yield self.builder.frame(frame, str(shard), record.offset)
                self.on_frame(1, record.length)
        finally:
            for stream in streams.values():
                stream.close()

    def metadata(self) -> SequenceMetadata:
        shards = sorted({self.job.shards[r.shard].name for r in self.job.records})
        return SequenceMetadata(
            converter=CONVERTER,
            source={"source_shards": json.dumps(shards)},
            cameras=[c.slug for c in sorted(self.job.options.cameras)],
            odometry_breaks=self.builder.odometry.breaks,
            records={"wod": dict(self.job.wod_metadata)},
        )


def _wod_metadata(sequence_id: str, split: str, side: SideFiles) -> dict[str, str]:
    wod = {"sequence_id": sequence_id, "split": split}
    cluster = side.scenario_clusters.get(sequence_id)
    if cluster is not None:
        wod["scenario_cluster"] = cluster
    submission_index = side.submission_frames.get(sequence_id)
    if submission_index is not None:
        wod["submission_frame_index"] = str(submission_index)
        wod["submission_frame_name"] = f"{sequence_id}-{submission_index:03d}"
    return wod


def _common_split(shards: list[Path]) -> str:
    splits = {split_of_shard(p.name) for p in shards}
    if len(splits) != 1:
        raise ValueError(
            f"shards of several splits given ({', '.join(sorted(map(str, splits)))}); "
            "convert one split at a time or pass --split"
        )
    return splits.pop()


def _remove_partials(out_dir: Path) -> None:
    """Partial logs of an earlier, killed run: they are redone from scratch."""
    for leftover in out_dir.glob(".*.mcap.partial"):
        leftover.unlink(missing_ok=True)
