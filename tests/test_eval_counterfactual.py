"""Counterfactual pair accuracy on hand-made plans and futures."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from silog.eval.counterfactual import (
    NO_INTENT,
    CounterfactualClip,
    family_of,
    pair_accuracy,
    pair_units,
)

T = np.arange(1, 21)[:, None] / 4.0
LEFT = np.hstack([5.0 * T, 0.3 * T**2])  # the futures of the variants: left, straight, right
STRAIGHT = np.hstack([5.0 * T, 0.0 * T])
RIGHT = np.hstack([5.0 * T, -0.3 * T**2])
GO, STOP = 1, 9  # taxonomy indices of two intents


def _clip(
    variant: str,
    future: np.ndarray,
    plan: np.ndarray | None = None,
    *,
    group: str = "yield-0123abcd",
    decision: bool = True,
    moment: Any = 4,
    decoded: int = GO,
    label: int = GO,
) -> CounterfactualClip:
    return CounterfactualClip(
        group=group,
        variant=variant,
        decision=decision,
        moment=moment,
        decoded_intent=decoded,
        label_intent=label,
        plan=future if plan is None else plan,
        future=future,
    )


def _pair(**b: Any) -> list[CounterfactualClip]:
    """Variant a goes left (intent GO), variant b goes right (intent STOP); b's plan, decoded
    intent and label as given, by default right."""
    fields = {"decoded": STOP, "label": STOP, **b}
    return [_clip("a", LEFT), _clip("b", RIGHT, **fields)]


def test_correct_plans_and_intents_solve_the_pair() -> None:
    result = pair_accuracy(_pair())
    assert (result.pairs, result.solved) == (1, 1)
    assert result.accuracy == result.intent_accuracy == result.plan_accuracy == 1.0
    assert result.unpaired == result.ambiguous == 0
    # a plan need not be exact, only closer to its own future than to the partner's
    near = pair_accuracy(_pair(plan=RIGHT + 0.4))
    assert near.accuracy == 1.0


def test_identical_plans_never_count() -> None:
    for plan in (LEFT, RIGHT, STRAIGHT, (LEFT + RIGHT) / 2):
        members = [_clip("a", LEFT, plan), _clip("b", RIGHT, plan, decoded=STOP, label=STOP)]
        result = pair_accuracy(members)
        assert result.plan_accuracy == 0.0 and result.accuracy == 0.0
        assert result.intent_accuracy == 1.0
    # the exact tie: both plans midway are as close to either future, and a tie is not closer
    mid = (LEFT + RIGHT) / 2
    tie = pair_accuracy([_clip("a", LEFT, mid), _clip("b", RIGHT, mid)])
    assert tie.plan_accuracy == 0.0
    # two variants with the same future cannot be told apart by any plan
    same = pair_accuracy([_clip("a", LEFT), _clip("b", LEFT)])
    assert same.plan_accuracy == 0.0


def test_swapped_plans_fail() -> None:
    members = [_clip("a", LEFT, RIGHT), _clip("b", RIGHT, LEFT, decoded=STOP, label=STOP)]
    result = pair_accuracy(members)
    assert result.plan_accuracy == 0.0 and result.accuracy == 0.0 and result.intent_accuracy == 1.0
    # one member right is not enough either
    assert pair_accuracy(_pair(plan=LEFT)).plan_accuracy == 0.0


def test_parse_failures_and_wrong_intents_fail_the_intent_part() -> None:
    failed = pair_accuracy(_pair(decoded=NO_INTENT))
    assert failed.intent_accuracy == 0.0 and failed.accuracy == 0.0
    assert failed.plan_accuracy == 1.0
    # a parse failure is never right, not even against a missing label
    assert pair_accuracy(_pair(decoded=NO_INTENT, label=NO_INTENT)).intent_accuracy == 0.0
    wrong = pair_accuracy(_pair(decoded=GO))  # b said GO where its label is STOP
    assert wrong.intent_accuracy == 0.0 and wrong.plan_accuracy == 1.0


def test_unpaired_and_non_decision_clips() -> None:
    clips = [
        *_pair(),
        _clip("a", LEFT, group="merge-89abcdef"),  # no partner variant at its moment
        _clip("a", LEFT, moment=9),  # the group's other variant is at moment 4 only
        _clip("a", LEFT, group=""),  # a decision clip of no group
        _clip("b", RIGHT, moment=9, decision=False),  # not a decision clip: ignored
        _clip("c", STRAIGHT, group="", decision=False),
    ]
    result = pair_accuracy(clips)
    assert result.pairs == 1 and result.accuracy == 1.0
    assert result.unpaired == 3 and result.ambiguous == 0
    assert pair_accuracy(clips[2:]).pairs == 0
    none = pair_accuracy(clips[2:])
    assert none.accuracy is None and none.intent_accuracy is None and none.plan_accuracy is None
    assert none.to_dict()["accuracy"] is None
    assert pair_accuracy([]).pairs == 0


def test_two_decision_moments_per_variant_give_two_pairs() -> None:
    clips = [
        _clip("a", LEFT, moment=2),
        _clip("b", RIGHT, moment=2),
        _clip("a", LEFT, moment=5),
        _clip("b", RIGHT, LEFT, moment=5),  # wrong plan at the second decision
    ]
    result = pair_accuracy(clips)
    assert result.pairs == 2 and result.solved == 1 and result.accuracy == 0.5
    units, _, _ = pair_units(clips)
    assert [[m.moment for m in unit] for unit in units] == [[2, 2], [5, 5]]


def test_a_group_of_three_variants_counts_once_and_needs_all() -> None:
    three = [_clip("a", LEFT), _clip("b", STRAIGHT), _clip("c", RIGHT)]
    assert pair_accuracy(three).pairs == 1 and pair_accuracy(three).accuracy == 1.0
    # straight's plan nudged right is still closer to its own future than to either turn;
    # pushed all the way to the right future it is not
    nudged = [three[0], _clip("b", STRAIGHT, STRAIGHT + np.array([0.0, -0.2])), three[2]]
    assert pair_accuracy(nudged).accuracy == 1.0
    pushed = [three[0], _clip("b", STRAIGHT, RIGHT), three[2]]
    assert pair_accuracy(pushed).accuracy == 0.0


def test_a_repeated_variant_at_one_moment_is_ambiguous() -> None:
    clips = [*_pair(), _clip("a", LEFT)]
    result = pair_accuracy(clips)
    assert result.pairs == 0 and result.ambiguous == 3 and result.unpaired == 0


def test_per_family_scores() -> None:
    clips = [
        *_pair(),
        _clip("a", LEFT, group="merge-89abcdef"),
        _clip("b", RIGHT, LEFT, group="merge-89abcdef"),  # a failed merge pair
        _clip("a", LEFT, group="odd group"),
        _clip("b", RIGHT, group="odd group"),  # no family: overall only
    ]
    result = pair_accuracy(clips)
    assert result.pairs == 3 and result.solved == 2
    assert sorted(result.per_family) == ["merge", "yield"]
    assert result.per_family["yield"].accuracy == 1.0
    assert result.per_family["merge"].accuracy == 0.0
    assert result.to_dict()["per_family"]["merge"] == {
        "pairs": 1,
        "accuracy": 0.0,
        "intent_accuracy": 1.0,
        "plan_accuracy": 0.0,
    }


def test_family_names() -> None:
    assert family_of("yield-0123abcd") == "yield"
    assert family_of("lane-merge-deadbeef") == "lane-merge"
    assert family_of("yield-0123ABCD") is None  # lower-case hex only
    assert family_of("yield-0123abc") is None
    assert family_of("") is None


def test_malformed_trajectories_are_refused() -> None:
    with pytest.raises(ValueError, match=r"variant 'b': plan must be finite \(20, 2\)"):
        pair_accuracy([_clip("a", LEFT), _clip("b", RIGHT, RIGHT[:12])])
    bad = RIGHT.copy()
    bad[3, 0] = np.nan
    with pytest.raises(ValueError, match="future must be finite"):
        pair_accuracy([_clip("a", LEFT), _clip("b", bad, RIGHT)])
