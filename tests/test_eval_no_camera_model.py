"""The learned no-camera baseline on synthetic numpy data whose future is decided by the route
and the speed, which constant velocity cannot know: straight on GO_STRAIGHT, a left or right
turn (tighter when slower) on GO_LEFT / GO_RIGHT, braking to a stop on UNKNOWN."""

from __future__ import annotations

import json

import numpy as np
import pytest

from silog.eval.baselines import FUTURE_T, constant_turn_rate, constant_velocity
from silog.eval.displacement import ade
from silog.eval.no_camera import (
    FEATURE_NAMES,
    MIN_SAMPLES,
    NoCameraBaseline,
    features,
    route_index,
)
from silog.logformat.taxonomy import INTENT_INDEX, INTENTS

PAST_T = np.arange(-15, 1) / 4.0
ROUTE_INTENT = {
    0: INTENT_INDEX["stopping"],
    1: INTENT_INDEX["cruising"],
    2: INTENT_INDEX["turning_left"],
    3: INTENT_INDEX["turning_right"],
}


def _data(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    speed = rng.uniform(2.0, 15.0, n)
    route = rng.integers(0, 4, n)
    past = np.zeros((n, 16, 6))
    past[:, :, 0] = speed[:, None] * PAST_T
    past[:, :, 2] = speed[:, None]
    past[:, :-1] += rng.normal(0.0, 0.02, (n, 15, 6))  # the last row stays the origin
    future = np.zeros((n, 20, 2))
    for i in range(n):
        v = speed[i]
        if route[i] == 1:
            future[i, :, 0] = v * FUTURE_T
        elif route[i] == 0:
            future[i, :, 0] = v * FUTURE_T - 0.5 * (v / 5.0) * FUTURE_T**2
        else:
            omega = (1.0 if route[i] == 2 else -1.0) * 2.0 / max(v, 3.0)
            future[i, :, 0] = v / omega * np.sin(omega * FUTURE_T)
            future[i, :, 1] = v / omega * (1.0 - np.cos(omega * FUTURE_T))
    intent = np.array([ROUTE_INTENT[int(r)] for r in route])
    return past, route, future, intent


@pytest.fixture(scope="module")
def train() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    return _data(400, 0)


@pytest.fixture(scope="module")
def model(train: tuple[np.ndarray, ...]) -> NoCameraBaseline:
    return NoCameraBaseline.fit(*train)


def test_it_beats_the_kinematic_baselines_where_the_route_decides(
    model: NoCameraBaseline,
) -> None:
    past, route, future, intent = _data(200, 1)
    learned = float(ade(model.predict_trajectory(past, route), future).mean())
    cv = float(ade(constant_velocity(past), future).mean())
    ctrv = float(ade(constant_turn_rate(past), future).mean())
    assert cv > 3.0 and ctrv > 3.0
    assert learned < 0.15 * min(cv, ctrv)
    assert float((model.predict_intent(past, route) == intent).mean()) > 0.95
    # the held-out fold that chose the penalty saw the same
    assert model.holdout["ridge_ade5"] < 0.15 * model.holdout["cv_ade5"]


def test_shapes_and_probabilities(model: NoCameraBaseline) -> None:
    past, route, _, _ = _data(7, 2)
    assert model.predict_trajectory(past, route).shape == (7, 20, 2)
    assert model.predict_trajectory(past[:1], route[:1]).shape == (1, 20, 2)
    intents = model.predict_intent(past, route)
    assert intents.shape == (7,) and np.issubdtype(intents.dtype, np.integer)
    probs = model.predict_intent_proba(past, route)
    assert probs.shape == (7, len(INTENTS))
    assert np.allclose(probs.sum(axis=1), 1.0)
    assert model.intent_classes == tuple(sorted(ROUTE_INTENT.values()))
    unseen = [k for k in range(len(INTENTS)) if k not in model.intent_classes]
    assert (probs[:, unseen] == 0.0).all()  # never seen in training: never predicted
    assert features(past, route).shape == (7, len(FEATURE_NAMES))
    assert model.samples == model.intent_samples == 400


def test_fitting_is_deterministic(train: tuple[np.ndarray, ...], model: NoCameraBaseline) -> None:
    again = NoCameraBaseline.fit(*train)
    assert again.to_json() == model.to_json()


def test_json_round_trip_is_plain_and_exact(model: NoCameraBaseline) -> None:
    text = model.to_json()

    def refuse(name: str) -> None:
        raise AssertionError(f"not plain JSON: {name}")

    data = json.loads(text, parse_constant=refuse)
    assert data["features"] == list(FEATURE_NAMES)
    back = NoCameraBaseline.from_json(text)
    assert back.to_json() == text
    past, route, _, _ = _data(20, 3)
    assert np.array_equal(
        back.predict_trajectory(past, route), model.predict_trajectory(past, route)
    )
    assert np.array_equal(
        back.predict_intent_proba(past, route), model.predict_intent_proba(past, route)
    )
    assert (back.ridge_penalty, back.intent_penalty) == (model.ridge_penalty, model.intent_penalty)


def test_a_constant_velocity_future_gives_constant_velocity(train: tuple[np.ndarray, ...]) -> None:
    past, route, _, intent = train
    fitted = NoCameraBaseline.fit(past, route, constant_velocity(past), intent)
    np.testing.assert_allclose(
        fitted.predict_trajectory(past, route), constant_velocity(past), atol=1e-9
    )


def test_masked_out_samples_may_hold_anything(train: tuple[np.ndarray, ...]) -> None:
    past, route, future, intent = train
    keep = np.arange(len(past)) % 3 != 0
    future, intent, route = future.copy(), intent.copy(), route.copy()
    future[~keep] = np.nan
    intent[~keep] = 99
    route[~keep] = 7
    masked = NoCameraBaseline.fit(past, route, future, intent, sample_mask=keep)
    subset = NoCameraBaseline.fit(past[keep], route[keep], future[keep], intent[keep])
    assert masked.to_json() == subset.to_json()


def test_unlabelled_samples_train_the_trajectory_only(train: tuple[np.ndarray, ...]) -> None:
    past, route, future, intent = train
    partly = intent.copy()
    partly[::2] = -1
    fitted = NoCameraBaseline.fit(past, route, future, partly)
    assert fitted.samples == 400 and fitted.intent_samples == 200
    one_class = np.where(route == 1, INTENT_INDEX["cruising"], -1)
    single = NoCameraBaseline.fit(past, route, future, one_class)
    assert single.intent_classes == (INTENT_INDEX["cruising"],)
    assert (single.predict_intent(past[:5], route[:5]) == INTENT_INDEX["cruising"]).all()


def test_groups_hold_out_whole_sequences(train: tuple[np.ndarray, ...]) -> None:
    past, route, future, intent = train
    groups = [f"seq-{i // 8}" for i in range(len(past))]
    fitted = NoCameraBaseline.fit(past, route, future, intent, groups=groups)
    assert fitted.holdout["ridge_ade5"] < fitted.holdout["cv_ade5"]
    with pytest.raises(ValueError, match="groups must name each"):
        NoCameraBaseline.fit(past, route, future, intent, groups=groups[:-1])


def test_route_names() -> None:
    assert [route_index(n) for n in ("UNKNOWN", "GO_STRAIGHT", "go_left", "GO_RIGHT")] == [
        0,
        1,
        2,
        3,
    ]
    with pytest.raises(ValueError, match="unknown route command 'GO_BACK'"):
        route_index("GO_BACK")


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda d: {**d, "past": d["past"][:, :15]}, r"past must be \(N, 16, 6\)"),
        (lambda d: {**d, "past": d["past"][..., :4]}, r"past must be \(N, 16, 6\)"),
        (lambda d: {**d, "route": d["route"][:-1]}, r"route must be \(40,\)"),
        (lambda d: {**d, "route": d["route"] + 4}, "route codes must be 0..3"),
        (lambda d: {**d, "route": d["route"] + 0.5}, "integer codes"),
        (lambda d: {**d, "future": d["future"][:, :12]}, r"future must be \(40, 20, 2\)"),
        (lambda d: {**d, "intent": d["intent"] + 20}, "intent indices must be 0..19"),
        (lambda d: {**d, "intent": d["intent"] * 1.0}, "integer taxonomy indices"),
        (lambda d: {**d, "intent": np.full(40, -1)}, "no training sample has an intent label"),
        (lambda d: {**d, "sample_mask": np.ones(40)}, "sample_mask must be"),
        (lambda d: {**d, "sample_mask": np.arange(40) < 4}, "at least 5 training samples, got 4"),
    ],
)
def test_bad_training_input_is_refused(change: object, message: str) -> None:
    past, route, future, intent = _data(40, 4)
    arguments = {"past": past, "route": route, "future": future, "intent": intent}
    changed = change(arguments)  # type: ignore[operator]
    mask = changed.pop("sample_mask", None)
    with pytest.raises(ValueError, match=message):
        NoCameraBaseline.fit(**changed, sample_mask=mask)


def test_non_finite_training_values_are_refused() -> None:
    past, route, future, intent = _data(40, 5)
    bad_past = past.copy()
    bad_past[3, 2, 1] = np.nan
    with pytest.raises(
        ValueError, match=r"past has non-finite values in 1 samples \(first: sample 3\)"
    ):
        NoCameraBaseline.fit(bad_past, route, future, intent)
    bad_future = future.copy()
    bad_future[7, -1, 0] = np.inf
    with pytest.raises(ValueError, match=r"future has non-finite values .* sample 7"):
        NoCameraBaseline.fit(past, route, bad_future, intent)
    assert MIN_SAMPLES == 5
    with pytest.raises(ValueError, match="at least 5 training samples, got 2"):
        NoCameraBaseline.fit(past[:2], route[:2], future[:2], intent[:2])


def test_bad_prediction_input_is_refused(model: NoCameraBaseline) -> None:
    past, route, _, _ = _data(4, 6)
    with pytest.raises(ValueError, match=r"past must be \(N, 16, 6\)"):
        model.predict_trajectory(past[0], route[:1])
    with pytest.raises(ValueError, match=r"route must be \(4,\)"):
        model.predict_intent(past, route[:2])
    bad = past.copy()
    bad[1, 0, 0] = np.nan
    with pytest.raises(ValueError, match="past has non-finite values"):
        model.predict_trajectory(bad, route)


def test_bad_json_is_refused(model: NoCameraBaseline) -> None:
    with pytest.raises(ValueError, match="not JSON"):
        NoCameraBaseline.from_json("{")
    with pytest.raises(ValueError, match=r"not a silog\.no_camera_baseline/1 model"):
        NoCameraBaseline.from_json(json.dumps({"format": "other"}))
    data = json.loads(model.to_json())
    with pytest.raises(ValueError, match="different feature set"):
        NoCameraBaseline.from_json(json.dumps({**data, "features": data["features"][:-1]}))
    with pytest.raises(ValueError, match="trajectory_bias must be finite and shaped"):
        NoCameraBaseline.from_json(json.dumps({**data, "trajectory_bias": [0.0]}))
    missing = dict(data)
    del missing["intent_bias"]
    with pytest.raises(ValueError, match="malformed"):
        NoCameraBaseline.from_json(json.dumps(missing))
