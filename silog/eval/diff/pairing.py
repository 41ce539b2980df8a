"""Plans paired clip by clip: two runs stored in the same logs (:func:`load_same_logs`), or one
run in each of two logs of the same sequence (:func:`load_log_pair`, clips matched by frame
name)."""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from silog.eval.collect import EvalClip, EvalInputError, RunPlan, collect
from silog.eval.diff.errors import (
    AmbiguousRunError,
    ClipSetMismatchError,
    DiffError,
    NoClipsError,
    UnknownRunError,
)
from silog.log_reader import LogError, LogSummary, read_summary
from silog.logformat import topics

Progress = Callable[[int, int], None]


@dataclass(frozen=True)
class PairedClip:
    """One clip with both runs' plans; ``clip`` carries the ground truth and context (from run
    a's log in the two-log form)."""

    clip: EvalClip
    log_b: Path
    run_a: str
    run_b: str
    a: RunPlan
    b: RunPlan


def same_sequence(log_a: Path, log_b: Path, *, check_crc: bool = True) -> bool:
    """Both logs name the same sequence in their metadata."""
    first, second = (_summary(p, check_crc).sequence_id for p in (log_a, log_b))
    return first is not None and first == second


def load_same_logs(
    logs: Sequence[Path],
    run_a: str,
    run_b: str,
    progress: Progress | None = None,
    *,
    on_damaged: Callable[[str], None] | None = None,
    check_crc: bool = True,
) -> list[PairedClip]:
    """Every clip of ``logs`` with the plans of both runs, which every log must hold. With
    ``on_damaged``, a log damaged past its summary is handed to it and adds no clip (the
    others still compare); without it, DiffError."""
    _check_names(run_a, run_b)
    summaries = [_summary(Path(p), check_crc) for p in logs]
    labelled = [s for s in summaries if _label_count(s)]
    if not labelled:
        raise NoClipsError(f"no /label/clip messages in {_paths_text(logs)}: nothing to compare")
    runs = {s.path: _runs(s) for s in labelled}
    for run in dict.fromkeys((run_a, run_b)):
        missing = [path for path, present in runs.items() if run not in present]
        if missing:
            raise UnknownRunError(
                f"no plan run {run!r} in {len(missing)} of {len(runs)} logs (first: {missing[0]});"
                f" runs present: {_runs_present(runs)}"
            )
    pairs: list[PairedClip] = []
    for done, summary in enumerate(labelled, start=1):
        for clip in _collect(summary.path, [run_a, run_b], check_crc, on_damaged):
            pairs.append(
                PairedClip(clip, summary.path, run_a, run_b, clip.plans[run_a], clip.plans[run_b])
            )
        if progress is not None:
            progress(done, len(labelled))
    return pairs


def load_log_pair(
    log_a: Path,
    log_b: Path,
    run_a: str | None = None,
    run_b: str | None = None,
    progress: Progress | None = None,
    *,
    check_crc: bool = True,
) -> list[PairedClip]:
    """Run ``run_a`` of ``log_a`` against ``run_b`` of ``log_b``, clip by clip (matched by frame
    name); a run left out is the single run its log holds."""
    log_a, log_b = Path(log_a), Path(log_b)
    chosen_a = choose_run(log_a, run_a, "--a", check_crc=check_crc)
    chosen_b = choose_run(log_b, run_b, "--b", check_crc=check_crc)
    _check_names(chosen_a, chosen_b)
    # No skipping here: a pair with one side left out has nothing to compare.
    clips_a = _collect(log_a, [chosen_a], check_crc)
    if progress is not None:
        progress(1, 2)
    clips_b = _collect(log_b, [chosen_b], check_crc)
    if progress is not None:
        progress(2, 2)
    by_name_b = {c.frame_name: c for c in clips_b}
    names_a = {c.frame_name for c in clips_a}
    only_a = sorted(names_a - by_name_b.keys())
    only_b = sorted(by_name_b.keys() - names_a)
    if only_a or only_b:
        raise ClipSetMismatchError(
            f"{log_a} and {log_b} do not hold the same clips: {len(only_a)} only in the first"
            f"{_examples(only_a)}, {len(only_b)} only in the second{_examples(only_b)}"
        )
    return [
        PairedClip(clip, log_b, chosen_a, chosen_b, clip.plans[chosen_a], other.plans[chosen_b])
        for clip in clips_a
        for other in [by_name_b[clip.frame_name]]
    ]


def choose_run(log: Path, run: str | None, option: str, *, check_crc: bool = True) -> str:
    """``run`` if ``log`` holds it; the log's only run when ``run`` is None."""
    summary = _summary(log, check_crc)
    present = _runs(summary)
    if run is None:
        if len(present) == 1:
            return present[0]
        if not present:
            raise UnknownRunError(f"{log}: holds no plan run (no /plan/<run>/ channels)")
        raise AmbiguousRunError(
            f"{log} holds several plan runs ({', '.join(present)}): choose one with {option}"
        )
    if run not in present:
        raise UnknownRunError(
            f"{log}: no plan run {run!r}; runs present: {', '.join(present) or 'none'}"
        )
    return run


def _check_names(*runs: str) -> None:
    for run in runs:
        try:
            topics.validate_run_name(run)
        except topics.InvalidRunName as exc:
            raise UnknownRunError(str(exc)) from exc


def _summary(path: Path, check_crc: bool = True) -> LogSummary:
    try:
        return read_summary(path, check_crc=check_crc)
    except LogError as exc:
        raise DiffError(str(exc)) from exc


def _collect(
    path: Path,
    runs: list[str],
    check_crc: bool = True,
    on_damaged: Callable[[str], None] | None = None,
) -> list[EvalClip]:
    try:
        return collect(
            [path], list(dict.fromkeys(runs)), on_damaged=on_damaged, check_crc=check_crc
        )
    except EvalInputError as exc:
        raise DiffError(str(exc)) from exc


def _runs(summary: LogSummary) -> list[str]:
    found = {topics.plan_run_of_topic(c.topic) for c in summary.channels.values()}
    return sorted(r for r in found if r)


def _label_count(summary: LogSummary) -> int:
    counts = summary.statistics.channel_message_counts
    return sum(
        counts.get(i, 0) for i, c in summary.channels.items() if c.topic == topics.LABEL_CLIP
    )


def _runs_present(runs: dict[Path, list[str]]) -> str:
    counts = Counter(r for present in runs.values() for r in present)
    if not counts:
        return "none"
    return ", ".join(f"{run} ({n} of {len(runs)} logs)" for run, n in sorted(counts.items()))


def _paths_text(paths: Sequence[Path]) -> str:
    return ", ".join(map(str, paths[:3])) + (
        f" and {len(paths) - 3} more" if len(paths) > 3 else ""
    )


def _examples(names: list[str], limit: int = 3) -> str:
    if not names:
        return ""
    more = ", ..." if len(names) > limit else ""
    return " (" + ", ".join(names[:limit]) + more + ")"
