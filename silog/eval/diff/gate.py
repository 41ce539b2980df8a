"""The regression gate: a limit on the mean distance between the runs, and per metric a limit
on how much run ``b`` may do worse than run ``a``."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Any

from silog.eval.diff.errors import GateSpecError, GateUnmeasurableError
from silog.eval.diff.metrics import METRIC_LABELS, METRICS
from silog.eval.diff.summary import DiffSummary

# Lower is better for the displacement errors, higher for RFS: the gate needs the direction.
HIGHER_IS_BETTER: frozenset[str] = frozenset({"rfs"})
GATE_METRICS: tuple[str, ...] = (*METRICS, "intent_agreement")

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
