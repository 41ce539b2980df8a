"""Two plan runs compared clip by clip, summarised, gated, and written as a log for viewers.

Plans are paired in one of two ways: two runs stored in the same logs (:func:`load_same_logs`),
or one run in each of two logs of the same sequence (:func:`load_log_pair`, clips matched by
frame name). Run ``a`` is the reference: every delta is ``b - a``, and a regression is ``b``
doing worse than ``a``.

Per clip: the mean and 5 s endpoint distance between the two trajectories, each run's ADE@3s,
ADE@5s and FDE@5s against the logged future (where there is one), the RFS of each on rated
frames (when ``silog.eval.rfs`` is installed), and the intent each run was conditioned on.
"""

from __future__ import annotations

import heapq
import math
import re
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from silog import __version__
from silog.eval.collect import EvalClip, EvalInputError, RunPlan, collect
from silog.eval.displacement import ade, fde
from silog.log_reader import LogError, LogSummary, iter_raw_messages, read_summary
from silog.logformat import ros_builders as ros
from silog.logformat import topics
from silog.logformat.log_writer import LogWriter
from silog.logformat.messages import message_class
from silog.logformat.taxonomy import INTENT_INDEX
from silog.logformat.trajectory import STATE_RATE_HZ

METRICS: tuple[str, ...] = ("ade3", "ade5", "fde5", "rfs")
METRIC_LABELS: dict[str, str] = {"ade3": "ADE@3s", "ade5": "ADE@5s", "fde5": "FDE@5s", "rfs": "RFS"}
# Lower is better for the displacement errors, higher for RFS: the gate needs the direction.
HIGHER_IS_BETTER: frozenset[str] = frozenset({"rfs"})
GROUPINGS: tuple[str, ...] = ("intent", "lon_action", "lat_action", "route")
GATE_METRICS: tuple[str, ...] = (*METRICS, "intent_agreement")
UNLABELLED = "(none)"

DIFF_A_PATH = "/diff/a/path"
DIFF_B_PATH = "/diff/b/path"
DIFF_CLIP = "/diff/clip"
PLAN_DIFF_TYPE = "silog_msgs/msg/PlanDiff"
PATH_TYPE = "nav_msgs/msg/Path"
STEP_NS = int(1e9 / STATE_RATE_HZ)

Progress = Callable[[int, int], None]
FrameRfs = Callable[..., tuple[float, bool]]


class DiffError(Exception):
    """Logs or runs that cannot be compared."""


class UnknownRunError(DiffError):
    """A run name that the logs do not hold (the message lists the runs they do)."""


class AmbiguousRunError(DiffError):
    """No run named and the log holds several."""


class NoClipsError(DiffError):
    """Nothing to compare: the logs have no labelled clips."""


class ClipSetMismatchError(DiffError):
    """The two logs of a two-log diff do not hold the same clips."""


class GateSpecError(DiffError, ValueError):
    """A ``METRIC=VALUE`` regression limit that does not parse."""


class GateUnmeasurableError(DiffError):
    """A gated metric the clips cannot measure (no logged futures, no rated frames)."""


# ---------------------------------------------------------------------------------------------
# Pairing plans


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


# ---------------------------------------------------------------------------------------------
# Per clip


@dataclass(frozen=True)
class ClipDiff:
    """One clip's comparison. A metric is None where the clip cannot have it."""

    log: str
    log_b: str
    log_key: str
    frame_name: str
    time_ns: int
    intent: str  # the label's intent ("" when unlabelled)
    lon_action: str
    lat_action: str
    route: str
    intent_a: str  # what each run's action head was conditioned on
    intent_b: str
    mean_distance: float
    endpoint_distance: float
    metrics_a: dict[str, float | None]
    metrics_b: dict[str, float | None]

    @property
    def intents_agree(self) -> bool:
        return self.intent_a == self.intent_b

    def group(self, by: str) -> str:
        if by not in GROUPINGS:
            raise ValueError(f"unknown grouping {by!r}: one of {', '.join(GROUPINGS)}")
        return str(getattr(self, by)) or UNLABELLED

    def delta(self, metric: str) -> float | None:
        a, b = self.metrics_a[metric], self.metrics_b[metric]
        return None if a is None or b is None else b - a

    def to_dict(self) -> dict[str, Any]:
        return {
            "log": self.log,
            "log_b": self.log_b,
            "log_key": self.log_key,
            "frame_name": self.frame_name,
            "time_ns": self.time_ns,
            "intent": self.intent,
            "lon_action": self.lon_action,
            "lat_action": self.lat_action,
            "route": self.route,
            "intent_a": self.intent_a,
            "intent_b": self.intent_b,
            "intents_agree": self.intents_agree,
            "mean_distance": self.mean_distance,
            "endpoint_distance": self.endpoint_distance,
            "a": dict(self.metrics_a),
            "b": dict(self.metrics_b),
            "delta": {m: self.delta(m) for m in METRICS},
        }


def load_frame_rfs() -> FrameRfs | None:
    """The RFS of ``silog.eval.rfs`` when it is installed; diff works without it."""
    try:
        from silog.eval.rfs import frame_rfs
    except ImportError:
        return None
    return frame_rfs


def clip_diff(pair: PairedClip, frame_rfs: FrameRfs | None = None) -> ClipDiff:
    clip = pair.clip
    a, b = pair.a.trajectory, pair.b.trajectory
    gaps = np.linalg.norm(b - a, axis=-1)
    return ClipDiff(
        log=str(clip.log),
        log_b=str(pair.log_b),
        log_key=clip.log_key,
        frame_name=clip.frame_name,
        time_ns=clip.time_ns,
        intent=clip.intent,
        lon_action=clip.lon_action,
        lat_action=clip.lat_action,
        route=clip.route,
        intent_a=pair.a.intent,
        intent_b=pair.b.intent,
        mean_distance=float(gaps.mean()),
        endpoint_distance=float(gaps[-1]),
        metrics_a=trajectory_metrics(clip, a, frame_rfs),
        metrics_b=trajectory_metrics(clip, b, frame_rfs),
    )


def compare(pairs: Sequence[PairedClip], frame_rfs: FrameRfs | None = None) -> list[ClipDiff]:
    return [clip_diff(pair, frame_rfs) for pair in pairs]


def trajectory_metrics(
    clip: EvalClip, trajectory: np.ndarray, frame_rfs: FrameRfs | None = None
) -> dict[str, float | None]:
    """ADE@3s, ADE@5s, FDE@5s against the logged future and RFS against the raters."""
    found: dict[str, float | None] = dict.fromkeys(METRICS)
    if clip.future is not None:
        found["ade3"] = float(ade(trajectory, clip.future, 3.0))
        found["ade5"] = float(ade(trajectory, clip.future, 5.0))
        found["fde5"] = float(fde(trajectory, clip.future, 5.0))
    if frame_rfs is not None and is_rated(clip):
        score, _inside = frame_rfs(
            trajectory, list(clip.rated), np.asarray(clip.rated_scores), clip.init_speed
        )
        # A non-finite score would poison every mean it enters; count it as not measured.
        found["rfs"] = float(score) if math.isfinite(score) else None
    return found


def is_rated(clip: EvalClip) -> bool:
    return bool(clip.rated) and clip.rated_scores is not None and len(clip.rated_scores) > 0


# ---------------------------------------------------------------------------------------------
# Summary


@dataclass(frozen=True)
class MetricDelta:
    """Means of a metric over the clips that have it; None when none has."""

    metric: str
    a: float | None
    b: float | None
    clips: int

    @property
    def delta(self) -> float | None:
        return None if self.a is None or self.b is None else self.b - self.a

    def to_dict(self) -> dict[str, Any]:
        return {"a": self.a, "b": self.b, "delta": self.delta, "clips": self.clips}


@dataclass(frozen=True)
class GroupSummary:
    key: str
    clips: int
    mean_distance: float
    endpoint_distance: float
    intent_agreement: float
    metrics: dict[str, MetricDelta]

    def to_dict(self) -> dict[str, Any]:
        return {
            "clips": self.clips,
            "mean_distance": self.mean_distance,
            "endpoint_distance": self.endpoint_distance,
            "intent_agreement": self.intent_agreement,
            "metrics": {m: d.to_dict() for m, d in self.metrics.items()},
        }


@dataclass(frozen=True)
class IntentMatrix:
    """Clip counts of (intent of a, intent of b): rows a, columns b, over the intents that occur
    in either run (taxonomy order), so agreement is the diagonal."""

    intents: tuple[str, ...]
    counts: tuple[tuple[int, ...], ...]

    @property
    def disagreements(self) -> int:
        return sum(n for i, row in enumerate(self.counts) for j, n in enumerate(row) if i != j)

    def count(self, intent_a: str, intent_b: str) -> int:
        return self.counts[self.intents.index(intent_a)][self.intents.index(intent_b)]

    def to_dict(self) -> dict[str, Any]:
        return {
            "intents": list(self.intents),
            "counts": [list(row) for row in self.counts],
            "disagreements": self.disagreements,
        }


@dataclass(frozen=True)
class RunInfo:
    run: str
    logs: tuple[str, ...]
    checkpoint_hash: str
    distilled: bool
    guidance_scale: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "run": self.run,
            "logs": list(self.logs),
            "checkpoint_hash": self.checkpoint_hash,
            "distilled": self.distilled,
            "guidance_scale": self.guidance_scale,
        }


@dataclass(frozen=True)
class DiffSummary:
    mode: str  # "runs": two runs in the same logs; "logs": one run in each of two logs
    a: RunInfo
    b: RunInfo
    clips: int
    logs: int
    mean_distance: float  # mean over clips of the per-clip mean waypoint distance
    endpoint_distance: float
    max_distance: float
    intent_agree: int
    matrix: IntentMatrix
    metrics: dict[str, MetricDelta]
    groups: dict[str, dict[str, GroupSummary]]  # grouping -> group -> summary
    worst: tuple[ClipDiff, ...]
    per_clip: tuple[ClipDiff, ...]
    rfs_available: bool

    @property
    def intent_agreement(self) -> float:
        return self.intent_agree / self.clips

    def to_dict(self) -> dict[str, Any]:
        return {
            "mode": self.mode,
            "a": self.a.to_dict(),
            "b": self.b.to_dict(),
            "clips": self.clips,
            "logs": self.logs,
            "mean_distance": self.mean_distance,
            "endpoint_distance": self.endpoint_distance,
            "max_distance": self.max_distance,
            "intent_agreement": {
                "rate": self.intent_agreement,
                "agree": self.intent_agree,
                "clips": self.clips,
            },
            "intent_matrix": self.matrix.to_dict(),
            "metrics": {m: d.to_dict() for m, d in self.metrics.items()},
            "rfs_available": self.rfs_available,
            "groups": {
                by: {key: g.to_dict() for key, g in groups.items()}
                for by, groups in self.groups.items()
            },
            "worst": [d.to_dict() for d in self.worst],
            "per_clip": [d.to_dict() for d in self.per_clip],
        }


def summarize(
    pairs: Sequence[PairedClip],
    diffs: Sequence[ClipDiff],
    *,
    mode: str,
    worst: int = 10,
    rfs_available: bool = False,
) -> DiffSummary:
    if not diffs:
        raise NoClipsError("no clips to compare")
    distances = np.array([d.mean_distance for d in diffs])
    ranked = sorted(diffs, key=lambda d: (-d.mean_distance, d.log, d.frame_name))
    return DiffSummary(
        mode=mode,
        a=_run_info(pairs, "a"),
        b=_run_info(pairs, "b"),
        clips=len(diffs),
        logs=len({(d.log, d.log_b) for d in diffs}),
        mean_distance=float(distances.mean()),
        endpoint_distance=float(np.mean([d.endpoint_distance for d in diffs])),
        max_distance=float(distances.max()),
        intent_agree=sum(d.intents_agree for d in diffs),
        matrix=intent_matrix(diffs),
        metrics=metric_deltas(diffs),
        groups={by: group_summaries(diffs, by) for by in GROUPINGS},
        worst=tuple(ranked[:worst]),
        per_clip=tuple(diffs),
        rfs_available=rfs_available,
    )


def metric_deltas(diffs: Sequence[ClipDiff]) -> dict[str, MetricDelta]:
    found = {}
    for metric in METRICS:
        rows = [
            (d.metrics_a[metric], d.metrics_b[metric])
            for d in diffs
            if d.metrics_a[metric] is not None and d.metrics_b[metric] is not None
        ]
        if rows:
            values = np.array(rows, dtype=np.float64)
            found[metric] = MetricDelta(
                metric, float(values[:, 0].mean()), float(values[:, 1].mean()), len(rows)
            )
        else:
            found[metric] = MetricDelta(metric, None, None, 0)
    return found


def group_summaries(diffs: Sequence[ClipDiff], by: str) -> dict[str, GroupSummary]:
    """Per value of ``by`` (the label's intent, meta-actions or route), biggest group first."""
    members: dict[str, list[ClipDiff]] = {}
    for d in diffs:
        members.setdefault(d.group(by), []).append(d)
    order = sorted(members, key=lambda key: (-len(members[key]), key))
    return {
        key: GroupSummary(
            key=key,
            clips=len(members[key]),
            mean_distance=float(np.mean([d.mean_distance for d in members[key]])),
            endpoint_distance=float(np.mean([d.endpoint_distance for d in members[key]])),
            intent_agreement=sum(d.intents_agree for d in members[key]) / len(members[key]),
            metrics=metric_deltas(members[key]),
        )
        for key in order
    }


def intent_matrix(diffs: Sequence[ClipDiff]) -> IntentMatrix:
    seen = {d.intent_a for d in diffs} | {d.intent_b for d in diffs}
    # Taxonomy order first; a name outside it (a newer taxonomy) goes last rather than failing.
    intents = tuple(
        sorted(seen, key=lambda name: (INTENT_INDEX.get(name, len(INTENT_INDEX)), name))
    )
    pairs = Counter((d.intent_a, d.intent_b) for d in diffs)
    return IntentMatrix(
        intents, tuple(tuple(pairs[(row, col)] for col in intents) for row in intents)
    )


def _run_info(pairs: Sequence[PairedClip], side: str) -> RunInfo:
    run = pairs[0].run_a if side == "a" else pairs[0].run_b
    logs = dict.fromkeys(str(p.clip.log if side == "a" else p.log_b) for p in pairs)
    plan = pairs[0].a if side == "a" else pairs[0].b
    return RunInfo(run, tuple(logs), plan.checkpoint_hash, plan.distilled, plan.guidance_scale)


# ---------------------------------------------------------------------------------------------
# Regression gate

_GATE_SPEC = re.compile(r"\s*([a-z0-9_]+)\s*=\s*(\S+)\s*")


@dataclass(frozen=True)
class Gate:
    """``tolerance``: the largest mean per-clip distance allowed (m). ``max_regression``: per
    metric, the largest regression allowed: an increase of ADE/FDE (m), a drop of RFS, a drop of
    the intent agreement rate below 1 (a fraction of clips)."""

    tolerance: float | None = None
    max_regression: dict[str, float] = field(default_factory=dict)

    @property
    def active(self) -> bool:
        return self.tolerance is not None or bool(self.max_regression)

    def to_dict(self) -> dict[str, Any]:
        return {"tolerance": self.tolerance, "max_regression": dict(self.max_regression)}


@dataclass(frozen=True)
class GateCheck:
    name: str  # "tolerance" or a gate metric
    value: float  # the measured distance or regression
    limit: float
    passed: bool
    message: str

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "value": self.value,
            "limit": self.limit,
            "passed": self.passed,
            "message": self.message,
        }


def parse_regression(spec: str) -> tuple[str, float]:
    """``"ade5=0.2"`` -> ``("ade5", 0.2)``."""
    match = _GATE_SPEC.fullmatch(spec)
    if match is None:
        raise GateSpecError(f"--max-regression {spec!r}: expected METRIC=VALUE, e.g. ade5=0.2")
    metric, text = match.groups()
    if metric not in GATE_METRICS:
        raise GateSpecError(
            f"--max-regression {spec!r}: unknown metric {metric!r} "
            f"(one of {', '.join(GATE_METRICS)})"
        )
    try:
        value = float(text)
    except ValueError:
        raise GateSpecError(f"--max-regression {spec!r}: {text!r} is not a number") from None
    if not math.isfinite(value) or value < 0:
        raise GateSpecError(f"--max-regression {spec!r}: the limit must be a number >= 0")
    return metric, value


def check_gate(summary: DiffSummary, gate: Gate) -> list[GateCheck]:
    """One check per limit; a limit passes when the measured value does not exceed it (so a
    diff of a run against itself, exactly zero, passes a zero limit)."""
    checks = []
    if gate.tolerance is not None:
        value = summary.mean_distance
        passed = value <= gate.tolerance
        checks.append(
            GateCheck(
                "tolerance",
                value,
                gate.tolerance,
                passed,
                f"mean distance {value:.4f} m {'<=' if passed else '>'} tolerance "
                f"{gate.tolerance:g} m",
            )
        )
    for metric, limit in gate.max_regression.items():
        value, what = _regression(summary, metric)
        passed = value <= limit
        checks.append(
            GateCheck(
                metric, value, limit, passed, f"{what} {'<=' if passed else '>'} limit {limit:g}"
            )
        )
    return checks


def _regression(summary: DiffSummary, metric: str) -> tuple[float, str]:
    if metric == "intent_agreement":
        drop = 1.0 - summary.intent_agreement
        return drop, (f"intent agreement {summary.intent_agree}/{summary.clips}: drop {drop:.4f}")
    found = summary.metrics[metric]
    if found.delta is None:
        why = (
            "silog.eval.rfs is not installed"
            if metric == "rfs" and not summary.rfs_available
            else "no clip has a rated frame"
            if metric == "rfs"
            else "no clip has a logged future"
        )
        raise GateUnmeasurableError(f"cannot gate on {metric}: {why}")
    label = METRIC_LABELS[metric]
    if metric in HIGHER_IS_BETTER:
        return -found.delta, f"{label} drop {-found.delta:+.4f} on {found.clips} clips"
    return found.delta, f"{label} increase {found.delta:+.4f} m on {found.clips} clips"


# ---------------------------------------------------------------------------------------------
# The diff as a log


@dataclass(frozen=True)
class DiffLogResult:
    target: Path
    clips: int
    copied: int  # /tf and /tf_static messages copied from the sources


def write_diff_log(
    target: Path,
    pairs: Sequence[PairedClip],
    diffs: Sequence[ClipDiff],
    tf_sources: Sequence[Path],
) -> DiffLogResult:
    """A log for viewers: per clip both runs' paths on /diff/a/path and /diff/b/path (base_link,
    like /plan/<run>/path) and the numbers on /diff/clip, with /tf and /tf_static copied from
    ``tf_sources`` so a 3D panel can place base_link. Written atomically."""
    target = Path(target)
    for source in tf_sources:
        if target.resolve() == Path(source).resolve():
            raise DiffError(f"{target}: the diff log would overwrite a source log")
    if len(pairs) != len(diffs):
        raise ValueError("pairs and diffs must be parallel")
    message_type = message_class(PLAN_DIFF_TYPE)
    planned: list[tuple[int, int, str, str, object]] = []
    for order, (pair, diff) in enumerate(zip(pairs, diffs, strict=True)):
        t = pair.clip.time_ns
        for topic, trajectory in (
            (DIFF_A_PATH, pair.a.trajectory),
            (DIFF_B_PATH, pair.b.trajectory),
        ):
            path = ros.path(t, topics.BASE_FRAME, trajectory[:, 0], trajectory[:, 1], None, STEP_NS)
            planned.append((t, order, topic, PATH_TYPE, path))
        planned.append((t, order, DIFF_CLIP, PLAN_DIFF_TYPE, _plan_diff(message_type, pair, diff)))
    planned.sort(key=lambda item: (item[0], item[1]))
    copied = 0
    try:
        with LogWriter(target) as log:
            for item in heapq.merge(
                *(_tf_stream(Path(s), n) for n, s in enumerate(dict.fromkeys(tf_sources))),
                (
                    (t, 1, order, ("diff", (topic, typename, message)))
                    for t, order, topic, typename, message in planned
                ),
                key=lambda item: item[:3],
            ):
                kind, payload = item[3]
                if kind == "copy":
                    log.copy_message(*payload)
                    copied += 1
                else:
                    topic, typename, message = payload
                    log.write(topic, typename, item[0], message)
            log.add_metadata(
                "diff",
                {
                    "run_a": pairs[0].run_a if pairs else "",
                    "run_b": pairs[0].run_b if pairs else "",
                    "clips": str(len(diffs)),
                    "logs": ",".join(dict.fromkeys(d.log for d in diffs)),
                    "silog_version": __version__,
                },
            )
    except LogError as exc:
        raise DiffError(str(exc)) from exc
    return DiffLogResult(target, len(diffs), copied)


def _tf_stream(path: Path, number: int) -> Iterator[tuple[int, int, int, tuple[str, Any]]]:
    # Copies sort before the diff messages of the same time, so a viewer has the pose first.
    for schema, channel, message in iter_raw_messages(path, topics=[topics.TF, topics.TF_STATIC]):
        yield (message.log_time, 0, number, ("copy", (schema, channel, message)))


def _plan_diff(message_type: type, pair: PairedClip, diff: ClipDiff) -> object:
    def value(metrics: dict[str, float | None], metric: str) -> float:
        found = metrics[metric]
        return math.nan if found is None else float(found)

    return message_type(
        header=ros.header(pair.clip.time_ns, topics.BASE_FRAME),
        frame_name=diff.frame_name,
        run_a=pair.run_a,
        run_b=pair.run_b,
        mean_distance=diff.mean_distance,
        endpoint_distance=diff.endpoint_distance,
        ade3_a=value(diff.metrics_a, "ade3"),
        ade3_b=value(diff.metrics_b, "ade3"),
        ade5_a=value(diff.metrics_a, "ade5"),
        ade5_b=value(diff.metrics_b, "ade5"),
        fde5_a=value(diff.metrics_a, "fde5"),
        fde5_b=value(diff.metrics_b, "fde5"),
        rfs_a=value(diff.metrics_a, "rfs"),
        rfs_b=value(diff.metrics_b, "rfs"),
        intent_a=diff.intent_a,
        intent_b=diff.intent_b,
        intents_agree=diff.intents_agree,
    )
