"""Planner evaluation metrics on hand-made trajectories whose answers are known in closed form."""

import math

import numpy as np
import pytest

from silog.eval.baselines import (
    BASELINES,
    FUTURE_T,
    constant_turn_rate,
    constant_velocity,
    turn_rate,
)
from silog.eval.counterfactual import NO_INTENT, PairContext, score_pairs
from silog.eval.displacement import ade, displacement_metrics, fde, plan_roughness
from silog.eval.diversity import (
    label_classes,
    pairwise_ade,
    pairwise_endpoint_distance,
    sweep_diversity,
)
from silog.eval.faithfulness import (
    faithfulness,
    is_faithful,
    labeler_ceiling,
    sweep_faithfulness,
    trajectory_meta_actions,
)
from silog.logformat.taxonomy import INTENT_INDEX, INTENTS

PAST_T = np.arange(-15, 1) / 4.0  # -3.75 ... 0 s


def _arc(t: np.ndarray, speed: float, omega: float, heading: float) -> np.ndarray:
    """(len(t), 6) states on a constant-speed circle through the origin, tangent at ``heading``;
    omega = 0 is the straight line."""
    if omega == 0.0:
        x, y = speed * t, np.zeros_like(t)
        vx, vy = np.full_like(t, speed), np.zeros_like(t)
    else:
        r = speed / omega
        x, y = r * np.sin(omega * t), r * (1 - np.cos(omega * t))
        vx, vy = speed * np.cos(omega * t), speed * np.sin(omega * t)
    ax, ay = -omega * vy, omega * vx
    c, s = math.cos(heading), math.sin(heading)
    return np.stack(
        [
            c * x - s * y,
            s * x + c * y,
            c * vx - s * vy,
            s * vx + c * vy,
            c * ax - s * ay,
            s * ax + c * ay,
        ],
        axis=-1,
    )


def _past(speed: float, omega: float = 0.0, heading: float = 0.0) -> np.ndarray:
    return _arc(PAST_T, speed, omega, heading)


def _future(speed: float, omega: float = 0.0, heading: float = 0.0) -> np.ndarray:
    return _arc(FUTURE_T, speed, omega, heading)[:, :2]


def _stop_future(speed: float, stop_at_s: float) -> np.ndarray:
    t = np.minimum(FUTURE_T, stop_at_s)
    decel = speed / stop_at_s
    return np.stack([speed * t - decel * t**2 / 2, np.zeros_like(t)], axis=-1)


# ---------------------------------------------------------------- displacement
def test_ade_fde_by_hand() -> None:
    truth = np.zeros((20, 2))
    truth[:12, 0] = 1.0  # 1 m off for the first 3 s
    truth[12:] = [3.0, 4.0]  # 5 m off afterwards
    pred = np.zeros((20, 2))
    assert ade(pred, truth, 3.0) == pytest.approx(1.0)
    assert fde(pred, truth, 3.0) == pytest.approx(1.0)
    assert ade(pred, truth, 5.0) == pytest.approx((12 * 1 + 8 * 5) / 20)
    assert fde(pred, truth, 5.0) == pytest.approx(5.0)


def test_displacement_vectorised_and_batch_means() -> None:
    truth = np.zeros((2, 3, 20, 2))
    truth[1, :, :, 1] = 2.0
    assert ade(np.zeros_like(truth), truth, 5.0).shape == (2, 3)
    np.testing.assert_allclose(fde(np.zeros_like(truth), truth, 3.0), [[0, 0, 0], [2, 2, 2]])
    metrics = displacement_metrics(np.zeros((2, 20, 2)), truth[:, 0])
    assert metrics == pytest.approx({"ade3": 1.0, "ade5": 1.0, "fde3": 1.0, "fde5": 1.0})


def test_horizon_off_the_grid_is_an_error() -> None:
    with pytest.raises(ValueError, match="horizon"):
        ade(np.zeros((20, 2)), np.zeros((20, 2)), 3.1)
    with pytest.raises(ValueError, match="horizon"):
        fde(np.zeros((12, 2)), np.zeros((12, 2)), 5.0)


# ---------------------------------------------------------------- baselines
@pytest.mark.parametrize("heading", [0.0, 0.3, -2.0])
def test_constant_velocity_is_exact_on_a_constant_velocity_past(heading: float) -> None:
    np.testing.assert_allclose(
        constant_velocity(_past(9.0, heading=heading)), _future(9.0, heading=heading), atol=1e-9
    )


def test_constant_velocity_follows_the_velocity_not_the_x_axis() -> None:
    past = _past(10.0, heading=0.05)  # travel 3 degrees off base_link's +x
    assert constant_velocity(past)[-1, 1] == pytest.approx(50 * math.sin(0.05))


@pytest.mark.parametrize(("omega", "heading"), [(0.3, 0.0), (-0.2, 0.1), (0.6, -0.4)])
def test_ctrv_is_exact_on_a_circle(omega: float, heading: float) -> None:
    past = _past(7.0, omega, heading)
    assert turn_rate(past) == pytest.approx(omega)
    truth = _future(7.0, omega, heading)
    np.testing.assert_allclose(constant_turn_rate(past), truth, atol=1e-9)
    assert ade(constant_velocity(past), truth) > 1.0  # the circle is not trivially straight


def test_ctrv_equals_cv_on_a_straight_past_and_at_a_standstill() -> None:
    straight = _past(12.0, heading=0.2)
    np.testing.assert_array_equal(constant_turn_rate(straight), constant_velocity(straight))
    np.testing.assert_array_equal(constant_turn_rate(np.zeros((16, 6))), np.zeros((20, 2)))


def test_baselines_are_vectorised_over_leading_dims() -> None:
    pasts = np.stack([_past(5.0, 0.3), _past(8.0, heading=1.0), np.zeros((16, 6))])
    for name, baseline in BASELINES.items():
        batch = baseline(pasts[None])
        assert batch.shape == (1, 3, 20, 2), name
        for k in range(3):
            np.testing.assert_allclose(batch[0, k], baseline(pasts[k]), atol=1e-12)


# ---------------------------------------------------------------- faithfulness
def test_straight_constant_speed_is_cruising_not_turning() -> None:
    past, plan = _past(10.0), _future(10.0)
    assert trajectory_meta_actions(past, plan) == ("maintain_speed", "maintain")
    assert is_faithful("cruising", past, plan)
    assert is_faithful("lane_keeping", past, plan)
    assert not is_faithful("turning_left", past, plan)


def test_left_arc_is_turning_left() -> None:
    past, plan = _past(8.0), _future(8.0, omega=0.35)  # 60 degrees in 3 s
    assert trajectory_meta_actions(past, plan) == ("maintain_speed", "steer_left")
    assert is_faithful("turning_left", past, plan)
    assert not is_faithful("turning_right", past, plan)
    # A lane may curve, so steady steering is admitted by the lane-following intents too.
    assert is_faithful("cruising", past, plan)


def test_decelerating_to_a_stop_is_stopping() -> None:
    past, plan = _past(8.0), _stop_future(8.0, 2.5)
    assert trajectory_meta_actions(past, plan)[0] == "stopping"
    assert is_faithful("stopping", past, plan)
    assert not is_faithful("cruising", past, plan)


def test_macro_weights_intents_not_plans() -> None:
    straight = (_past(10.0), _future(10.0))
    records = [("cruising", *straight)] * 3 + [("turning_left", *straight)]
    report = faithfulness(records)
    assert list(report.per_intent) == ["cruising", "turning_left"]
    assert report.per_intent["cruising"].count == 3
    assert report.per_intent["turning_left"].count == 1
    assert report.macro == pytest.approx(0.5)
    assert report.micro == pytest.approx(0.75)
    # A straight plan keeps a turn's speed but not its steering.
    assert (report.macro_lon, report.macro_lat) == pytest.approx((1.0, 0.5))
    assert report.per_intent["turning_left"].labels == {("maintain_speed", "maintain"): 1}
    assert report.to_dict()["per_intent"]["cruising"]["rate"] == 1.0


def test_ceiling_and_errors() -> None:
    gt = [("turning_left", _past(8.0), _future(8.0, omega=0.35))]
    gt.append(("stopping", _past(8.0), _stop_future(8.0, 2.5)))
    assert labeler_ceiling(gt).macro == 1.0
    with pytest.raises(ValueError, match="unknown intent"):
        is_faithful("turn_left", _past(8.0), _future(8.0))
    with pytest.raises(ValueError, match="at least one"):
        faithfulness([])


def test_sweep_faithfulness_scores_each_plan_against_its_intent() -> None:
    past, straight = _past(10.0), _future(10.0)
    sweep = np.stack([straight] * len(INTENTS))
    report = sweep_faithfulness([(past, sweep)])
    assert report is not None and report.count == len(INTENTS)
    expected = faithfulness([(name, past, straight) for name in INTENTS])
    assert report.to_dict() == expected.to_dict()
    assert sweep_faithfulness([]) is None


def test_plan_roughness_by_hand() -> None:
    straight = _future(10.0)  # equal steps from the origin on: no second difference
    assert plan_roughness(straight[None]) == pytest.approx(0.0, abs=1e-9)
    zigzag = straight.copy()
    zigzag[::2, 1] += 1.0  # 1 m off the line at every other waypoint
    assert plan_roughness(zigzag[None]) > 1.0
    assert math.isnan(plan_roughness(np.zeros((0, 20, 2))))


def test_score_pairs_leaves_out_clips_without_a_future() -> None:
    left, right = _future(8.0, omega=0.35), _future(8.0, omega=-0.35)
    labels = (INTENT_INDEX["turning_left"], INTENT_INDEX["turning_right"])

    def context(variant: str, label: int, future: np.ndarray | None) -> PairContext:
        return PairContext("light-0123abcd", variant, True, 0, label, future)

    contexts = [context("a", labels[0], left), context("b", labels[1], right)]
    solved = score_pairs(contexts, [left, right], labels)
    assert (solved["pairs"], solved["accuracy"]) == (1, 1.0)
    assert solved["per_family"]["light"]["accuracy"] == 1.0
    # The same plan for both members never solves the pair, nor does no intent.
    assert score_pairs(contexts, [left, left], labels)["plan_accuracy"] == 0.0
    assert score_pairs(contexts, [left, right], [NO_INTENT] * 2)["intent_accuracy"] == 0.0
    # Without its logged future a member takes no part: its partner is left unpaired.
    alone = score_pairs([contexts[0], context("b", labels[1], None)], [left, right], labels)
    assert (alone["pairs"], alone["unpaired_decision_clips"]) == (0, 1)


# ---------------------------------------------------------------- diversity
def test_identical_plans_have_no_diversity() -> None:
    plans = np.repeat(_future(10.0)[None], 4, axis=0)
    result = sweep_diversity(_past(10.0), plans)
    assert (result.mped3, result.mped5, result.pairwise_ade5) == (0.0, 0.0, 0.0)
    assert (result.label_classes, result.plans) == (1, 4)
    assert pairwise_endpoint_distance(plans[:1]) == 0.0  # one plan, no pair


def test_pairwise_distances_by_hand() -> None:
    a = _future(10.0)
    b = a + np.array([0.0, 2.0])  # 2 m off everywhere
    c = a.copy()
    c[12:, 1] += 4.0  # 4 m off only after 3 s
    plans = np.stack([a, b, c])
    assert pairwise_endpoint_distance(plans, 3.0) == pytest.approx((2 + 0 + 2) / 3)
    assert pairwise_endpoint_distance(plans, 5.0) == pytest.approx((2 + 4 + 2) / 3)
    assert pairwise_ade(plans, 5.0) == pytest.approx((2 + 4 * 8 / 20 + 2) / 3)
    batch = np.stack([plans, np.repeat(a[None], 3, axis=0)])
    np.testing.assert_allclose(pairwise_endpoint_distance(batch, 5.0), [8 / 3, 0.0])


def test_label_classes_count_distinct_manoeuvres() -> None:
    past = _past(8.0)
    plans = np.stack([_future(8.0), _future(8.0), _future(8.0, omega=0.35), _stop_future(8.0, 2.5)])
    assert label_classes(past, plans) == 3
