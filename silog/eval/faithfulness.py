"""Intent-faithfulness: does a generated plan move the way its requested intent says?

A plan is labelled with the project's stage-2 labeler (``label_meta_actions``, the one
annotation runs on past + logged future), here applied to past + generated future. It gives
one longitudinal and one lateral meta-action over the first 3 s.

What "admits" means: ``intents.COMPATIBLE[k]`` is a pair (allowed longitudinal actions,
allowed lateral actions). Intent k admits a label (lon, lat) iff lon is in the first set AND
lat is in the second, which is exactly when ``intents.contradiction(k, ...)`` finds nothing:
the same test the annotation validator applies before it accepts an annotator's intent. Each
axis is checked on its own, so lon and lat agreement are reported separately too.

It is a consistency test, not identification: intents whose admitted sets coincide (cruising
and lane_keeping, for instance) cannot be told apart by kinematics, and scene-defined intents
(yielding, overtaking) only have to avoid contradicting motion.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from silog.annotate.intents import COMPATIBLE
from silog.annotate.meta_actions import label_meta_actions
from silog.logformat.taxonomy import INTENTS

Label = tuple[str, str]  # (longitudinal, lateral)
Record = tuple[str, np.ndarray, np.ndarray]  # (intent name, past (16, >= 2), plan (20, 2))


def trajectory_meta_actions(past: np.ndarray, trajectory: np.ndarray) -> Label:
    """(longitudinal, lateral) of a plan; ``past`` needs x, y in its first two columns."""
    past, trajectory = np.asarray(past), np.asarray(trajectory)
    if past.ndim != 2 or past.shape[-1] < 2 or trajectory.ndim != 2 or trajectory.shape[-1] != 2:
        raise ValueError(
            f"need past (T, >= 2) and trajectory (T, 2), got {past.shape}, {trajectory.shape}"
        )
    actions = label_meta_actions(past[:, 0], past[:, 1], trajectory[:, 0], trajectory[:, 1])
    return actions.longitudinal, actions.lateral


def _allowed(intent_name: str) -> tuple[frozenset[str], frozenset[str]]:
    # A misspelt intent must fail loudly rather than count as an unfaithful plan.
    if intent_name not in COMPATIBLE:
        raise ValueError(f"unknown intent {intent_name!r}")
    return COMPATIBLE[intent_name]


def admits(intent_name: str, label: Label) -> bool:
    lon_ok, lat_ok = _allowed(intent_name)
    return label[0] in lon_ok and label[1] in lat_ok


def is_faithful(intent_name: str, past: np.ndarray, trajectory: np.ndarray) -> bool:
    return admits(intent_name, trajectory_meta_actions(past, trajectory))


@dataclass(frozen=True)
class IntentScore:
    """One intent's tally; ``labels`` counts the labeler's outputs (a confusion-matrix row)."""

    intent: str
    count: int
    faithful: int
    lon_agree: int
    lat_agree: int
    labels: dict[Label, int] = field(default_factory=dict)

    @property
    def rate(self) -> float:
        return self.faithful / self.count

    @property
    def lon_rate(self) -> float:
        return self.lon_agree / self.count

    @property
    def lat_rate(self) -> float:
        return self.lat_agree / self.count


@dataclass(frozen=True)
class FaithfulnessReport:
    """Macro rates weight every intent present equally; micro rates weight every plan."""

    per_intent: dict[str, IntentScore]  # taxonomy order, intents with >= 1 record only
    macro: float
    macro_lon: float
    macro_lat: float
    micro: float
    count: int

    def to_dict(self) -> dict[str, object]:
        return {
            "macro": self.macro,
            "macro_lon": self.macro_lon,
            "macro_lat": self.macro_lat,
            "micro": self.micro,
            "count": self.count,
            "per_intent": {
                name: {
                    "count": s.count,
                    "rate": s.rate,
                    "lon_rate": s.lon_rate,
                    "lat_rate": s.lat_rate,
                    "labels": {f"{lon}/{lat}": n for (lon, lat), n in s.labels.items()},
                }
                for name, s in self.per_intent.items()
            },
        }


def faithfulness(records: Iterable[Record]) -> FaithfulnessReport:
    """Score (intent name, past, plan) triples, e.g. one per (scene, swept intent)."""
    labels: dict[str, Counter[Label]] = {}
    for intent_name, past, trajectory in records:
        _allowed(intent_name)
        labels.setdefault(intent_name, Counter())[trajectory_meta_actions(past, trajectory)] += 1
    if not labels:
        raise ValueError("faithfulness needs at least one record")
    scores = {name: _score(name, labels[name]) for name in INTENTS if name in labels}
    rows = list(scores.values())
    count = sum(s.count for s in rows)
    return FaithfulnessReport(
        per_intent=scores,
        macro=float(np.mean([s.rate for s in rows])),
        macro_lon=float(np.mean([s.lon_rate for s in rows])),
        macro_lat=float(np.mean([s.lat_rate for s in rows])),
        micro=sum(s.faithful for s in rows) / count,
        count=count,
    )


def sweep_faithfulness(
    scenes: Iterable[tuple[np.ndarray, np.ndarray]],
) -> FaithfulnessReport | None:
    """Faithfulness of intent sweeps: ``scenes`` yields (past, sweep) with the sweep's
    (20, 20, 2) plans in taxonomy order, each plan scored against the intent it was swept with;
    None without a scene."""
    records = [(name, past, sweep[k]) for past, sweep in scenes for k, name in enumerate(INTENTS)]
    return faithfulness(records) if records else None


def _score(intent_name: str, labels: Counter[Label]) -> IntentScore:
    lon_ok, lat_ok = _allowed(intent_name)
    return IntentScore(
        intent=intent_name,
        count=sum(labels.values()),
        faithful=sum(n for (lon, lat), n in labels.items() if lon in lon_ok and lat in lat_ok),
        lon_agree=sum(n for (lon, _), n in labels.items() if lon in lon_ok),
        lat_agree=sum(n for (_, lat), n in labels.items() if lat in lat_ok),
        labels=dict(labels.most_common()),
    )


def labeler_ceiling(records: Iterable[Record]) -> FaithfulnessReport:
    """The same score on (labelled intent, past, logged future) triples: how often the labeler
    agrees with the dataset's own intents, the most a planner's plans can be expected to reach.

    Intents written by this project's annotation already passed the same check on the same
    logged future (the validator swaps a contradicting proposal for the rule pre-class, which
    only rarely contradicts in turn), so on them the ceiling sits near 1 by construction. It
    is informative for intents labelled some other way, and as a check that the evaluation
    pasts and futures match what annotation saw.
    """
    return faithfulness(records)
