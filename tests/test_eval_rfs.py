"""Rater Feedback Score on hand-made rater sets whose scores are worked out in the comments.

Waypoint k (0-based) sits at t = (k + 1) / 4 s, so the 3 s and 5 s horizons are k = 11 and 19.
"""

import numpy as np
import pytest

from silog.eval.rfs import (
    RaterSetError,
    RfsConfig,
    RfsInputError,
    frame_rfs,
    is_rated_frame,
    leaderboard_aggregate,
    normalize_rater_sets,
    rater_directions,
    rater_feedback_score,
    speed_scale,
    thresholds,
    top_rated_ade,
    trust_region_rates,
)

K3, K5 = 11, 19
FAST = 20.0  # m/s: full-size region, lat 1.0 / 1.8 m, lng 4.0 / 7.2 m
STILL = 0.0  # m/s: half-size region, lat 0.5 / 0.9 m, lng 2.0 / 3.6 m


def _line(step: tuple[float, float], n: int = 20, offset: tuple[float, float] = (0.0, 0.0)):
    """n points (k + 1) * step + offset, k = 0 .. n-1."""
    k = np.arange(1, n + 1, dtype=np.float64)[:, None]
    return k * np.asarray(step) + np.asarray(offset)


def _score(pred, raters, labels, speed):
    """Full result for one frame and one candidate of weight 1."""
    return rater_feedback_score(
        np.asarray(pred)[None, None], np.ones((1, 1)), [raters], [labels], [speed]
    )


# --- speed scaling -------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("speed", "lat", "lng"),
    [
        (0.0, (0.5, 0.9), (2.0, 3.6)),
        (1.4, (0.5, 0.9), (2.0, 3.6)),
        (6.2, (0.75, 1.35), (3.0, 5.4)),
        (11.0, (1.0, 1.8), (4.0, 7.2)),
        (30.0, (1.0, 1.8), (4.0, 7.2)),
        # 3.8 m/s: s = 0.5 + 0.5 * 2.4 / 9.6 = 0.625 -> lat 0.625 / 1.125, lng 2.5 / 4.5
        (3.8, (0.625, 1.125), (2.5, 4.5)),
    ],
)
def test_thresholds_match_the_reference_table(speed, lat, lng):
    lat_thr, lng_thr = thresholds(np.array([speed]))
    assert lat_thr.shape == lng_thr.shape == (1, 2)
    np.testing.assert_allclose(lat_thr[0], lat, rtol=1e-12)
    np.testing.assert_allclose(lng_thr[0], lng, rtol=1e-12)


def test_speed_scale_is_linear_between_the_knees():
    v = np.linspace(1.4, 11.0, 9)
    s = speed_scale(v)
    np.testing.assert_allclose(np.diff(s), np.full(8, 0.5 / 8), rtol=1e-12)
    assert speed_scale(-3.0) == 0.5 and speed_scale(100.0) == 1.0


# --- trust region, floor, decay -------------------------------------------------------------


def test_any_prediction_inside_scores_exactly_the_label():
    rater = _line((1.0, 0.0))  # heading +x: error x is longitudinal, y lateral
    rng = np.random.default_rng(0)
    for _ in range(50):
        pred = rater.copy()
        # within 99% of the box lng 4.0 / 7.2, lat 1.0 / 1.8 at 3 s / 5 s
        pred[K3] += rng.uniform(-0.99, 0.99, 2) * (4.0, 1.0)
        pred[K5] += rng.uniform(-0.99, 0.99, 2) * (7.2, 1.8)
        pred[:K3] += rng.normal(0, 5, (K3, 2))  # off-horizon steps do not count
        score, inside = frame_rfs(pred, [rater], [6.5], FAST)
        assert inside and score == 6.5


def test_region_boundary_is_inclusive():
    rater = _line((1.0, 0.0))
    pred = rater.copy()
    pred[K3, 1] += 1.0  # D = 1.0 / 1.0 = 1
    pred[K5, 1] -= 1.8  # D = 1.8 / 1.8 = 1
    assert frame_rfs(pred, [rater], [7.0], FAST) == (7.0, True)


def test_far_away_is_floored_but_inside_a_low_rater_is_not():
    near, far = _line((1.0, 0.0)), _line((1.0, 0.0), offset=(0.0, 40.0))
    assert frame_rfs(np.full((20, 2), -100.0), [near, far], [2.0, 9.0], FAST) == (4.0, False)
    # On the label-2 rater: S = 2 at both horizons; the label-9 rater is 40 m (D = 40 and 22)
    # off, 9 * 0.1**21 and less; inside, so the floor does not apply.
    assert frame_rfs(near, [near, far], [2.0, 9.0], FAST) == (2.0, True)


def test_one_threshold_width_outside_decays_by_the_factor():
    rater = _line((1.0, 0.0))
    pred = rater.copy()
    pred[K3, 1] += 2.0  # D = 2.0 / 1.0 = 2
    pred[K5, 1] += 3.6  # D = 3.6 / 1.8 = 2
    result = _score(pred, [rater], [9.0], FAST)
    np.testing.assert_allclose(result.normalized_distance[0, :, 0], 2.0, rtol=1e-15)
    # 9 * 0.1**(2 - 1) = 0.9 at each horizon; mean 0.9 < 4 and outside, so floored
    np.testing.assert_allclose(result.best_per_horizon[0, 0], [0.9, 0.9], rtol=1e-12)
    assert result.per_candidate[0, 0] == 4.0 and not result.inside[0, 0]


def test_hand_computed_oblique_rater():
    # Rater heading (0.6, 0.8) every step; the lateral unit is (-0.8, 0.6). The prediction is
    # the rater shifted by e = (1, 0): lng = |0.6| = 0.6, lat = |-0.8| = 0.8.
    # v = 6.2 m/s -> s = 0.75: lat 0.75 / 1.35, lng 3.0 / 5.4.
    # D3 = max(0.6 / 3.0, 0.8 / 0.75) = 16 / 15;  D5 = max(0.6 / 5.4, 0.8 / 1.35) = 16 / 27.
    # Outside (D3 > 1). S3 = 8 * 0.1**(1/15) = 6.8615672, S5 = 8.
    # Score = (6.8615672 + 8) / 2 = 7.4307836 > 4, so the floor leaves it.
    rater = _line((0.6, 0.8))
    result = _score(rater + np.array([1.0, 0.0]), [rater], [8.0], 6.2)
    np.testing.assert_allclose(result.normalized_distance[0, 0, 0], [16 / 15, 16 / 27], rtol=1e-12)
    assert not result.inside[0, 0]
    np.testing.assert_allclose(result.best_per_horizon[0, 0], [6.8615672, 8.0], rtol=1e-7)
    np.testing.assert_allclose(result.score, [7.4307836], rtol=1e-7)


def test_best_rater_is_chosen_per_horizon():
    # A (label 9) along y = 0, B (label 7) along y = 5. The prediction is on A at 3 s and on B
    # at 5 s. At 3 s: A scores 9, B 7 * 0.1**(5 / 1.0 - 1) = 7e-4. At 5 s: A scores
    # 9 * 0.1**(5 / 1.8 - 1) = 0.150, B scores 7. Per horizon best: (9, 7), mean 8.
    # One best rater for both horizons would give max(9 + 0.150, 7 + 7e-4) / 2 = 4.575.
    a, b = _line((2.0, 0.0)), _line((2.0, 0.0), offset=(0.0, 5.0))
    pred = a.copy()
    pred[K5] = b[K5]
    result = _score(pred, [a, b], [9.0, 7.0], FAST)
    np.testing.assert_allclose(result.best_per_horizon[0, 0], [9.0, 7.0], rtol=1e-15)  # exact hits
    assert not result.inside[0, 0]  # no single rater holds both horizons
    assert result.per_candidate[0, 0] == 8.0


def test_candidate_weights_are_summed_without_normalising():
    rater = _line((1.0, 0.0))
    preds = np.stack([rater, np.full((20, 2), 99.0)])[None]  # inside (9), far (floor 4)
    result = rater_feedback_score(preds, [[0.3, 0.5]], [[rater]], [[9.0]], [FAST])
    np.testing.assert_allclose(result.per_candidate, [[9.0, 4.0]])
    # 0.3 * 9 + 0.5 * 4 = 4.7 (weights sum to 0.8 and stay so)
    np.testing.assert_allclose(result.score, [4.7], rtol=1e-15)
    np.testing.assert_array_equal(result.inside, [[True, False]])


def test_batch_rows_are_independent():
    r0, r1 = _line((1.0, 0.0)), _line((0.0, 1.0))
    preds = np.stack([r0, r1 + np.array([5.0, 0.0])])[:, None]
    result = rater_feedback_score(
        preds, np.ones((2, 1)), [[r0], [r1, r0]], [[6.0], [8.0, 3.0]], [FAST, STILL]
    )
    assert result.score[0] == 6.0
    assert result.score[1] == frame_rfs(r1 + np.array([5.0, 0.0]), [r1, r0], [8.0, 3.0], STILL)[0]


# --- rater-set normalisation ------------------------------------------------------------------


def test_fewer_raters_repeat_the_last_one():
    a, b = _line((1.0, 0.0)), _line((0.0, 1.0))
    traj, labels = normalize_rater_sets([[a, b]], [[7.0, 5.0]])
    assert traj.shape == (1, 3, 20, 2) and traj.dtype == np.float64
    np.testing.assert_array_equal(labels, [[7.0, 5.0, 5.0]])
    np.testing.assert_array_equal(traj[0, 2], b)
    np.testing.assert_array_equal(traj[0, 0], a)


def test_more_raters_keep_the_first_three():
    raters = [_line((float(i), 0.0)) for i in range(1, 6)]
    traj, labels = normalize_rater_sets([raters], [[1.0, 2.0, 3.0, 4.0, 5.0]])
    np.testing.assert_array_equal(labels, [[1.0, 2.0, 3.0]])
    np.testing.assert_array_equal(traj[0, 2], raters[2])


def test_trajectory_length_is_truncated_or_padded_by_the_last_point():
    long = _line((1.0, 0.0), n=21)
    short = _line((0.0, 1.0), n=7)
    traj, _ = normalize_rater_sets([[long, short]], [[9.0, 8.0]])
    np.testing.assert_array_equal(traj[0, 0], long[:20])
    np.testing.assert_array_equal(traj[0, 1, :7], short)
    np.testing.assert_array_equal(traj[0, 1, 7:], np.tile(short[-1], (13, 1)))
    # the 21st point never reaches the score
    wild = long.copy()
    wild[20] = (1e6, -1e6)
    assert frame_rfs(long[:20], [wild], [9.0], FAST) == (9.0, True)


@pytest.mark.parametrize(
    ("trajectories", "labels"),
    [
        ([[_line((1.0, 0.0))]], [[9.0], [8.0]]),  # frame counts differ
        ([[_line((1.0, 0.0)), _line((1.0, 0.0))]], [[9.0]]),  # rater counts differ
        ([[]], [[]]),  # nothing rated
        ([[np.zeros((0, 2))]], [[9.0]]),  # empty trajectory
        ([[np.zeros((20, 3))]], [[9.0]]),  # not (T, 2)
        ([[_line((1.0, 0.0))]], [[[9.0]]]),  # labels not 1-D
    ],
)
def test_malformed_rater_sets_raise(trajectories, labels):
    with pytest.raises(RaterSetError):
        normalize_rater_sets(trajectories, labels)


def test_malformed_predictions_raise():
    rater = _line((1.0, 0.0))
    with pytest.raises(RfsInputError):
        frame_rfs(rater[:19], [rater], [9.0], FAST)  # T must be 20
    with pytest.raises(RfsInputError):
        rater_feedback_score(rater[None, None], np.ones((1, 2)), [[rater]], [[9.0]], [FAST])
    with pytest.raises(RaterSetError):
        rater_feedback_score(rater[None, None], np.ones((1, 1)), [], [], [FAST])


# --- zero-displacement directions ---------------------------------------------------------------


def test_standing_rater_heads_along_x():
    still = np.zeros((20, 2))
    np.testing.assert_array_equal(rater_directions(still), np.tile([1.0, 0.0], (20, 1)))
    # e = (1.0, 0.2) everywhere; with heading (1, 0): lng 1.0, lat 0.2.
    # v = 0: D3 = max(1.0 / 2.0, 0.2 / 0.5) = 0.5, D5 = max(1.0 / 3.6, 0.2 / 0.9) = 0.2778.
    # (Heading (0, 1) would give D3 = 1.0 / 0.5 = 2.)
    result = _score(np.tile([1.0, 0.2], (20, 1)), [still], [6.0], STILL)
    np.testing.assert_allclose(result.normalized_distance[0, 0, 0], [0.5, 1.0 / 3.6], rtol=1e-12)
    assert result.score[0] == 6.0


def test_a_stopped_rater_keeps_its_last_heading():
    # Four steps along +y, then padding repeats (0, 4): zero steps inherit heading (0, 1),
    # lateral unit (-1, 0). e = (0.8, 1.5) at both horizons: lng = 1.5, lat = 0.8.
    # v = 0: D3 = max(1.5 / 2.0, 0.8 / 0.5) = 1.6, D5 = max(1.5 / 3.6, 0.8 / 0.9) = 8 / 9.
    # (Heading (1, 0) would swap them: D3 = max(0.8 / 2.0, 1.5 / 0.5) = 3.)
    moving = _line((0.0, 1.0), n=4)
    directions = rater_directions(normalize_rater_sets([[moving]], [[5.0]])[0][0, 0])
    np.testing.assert_array_equal(directions, np.tile([0.0, 1.0], (20, 1)))
    pred = np.tile([0.8, 4.0 + 1.5], (20, 1))
    result = _score(pred, [moving], [5.0], STILL)
    np.testing.assert_allclose(result.normalized_distance[0, 0, 0], [1.6, 8 / 9], rtol=1e-12)
    # outside; 5 * 0.1**0.6 = 1.256 and 5 -> mean 3.128, floored to 4
    np.testing.assert_allclose(result.best_per_horizon[0, 0], [5 * 0.1**0.6, 5.0], rtol=1e-12)
    assert result.score[0] == 4.0


def test_a_late_start_uses_x_then_the_real_heading_and_stops_inherit():
    # r: (0,0), (0,0), (0,2), (0,2), (3,2): steps 0 and 1 zero -> (1,0); step 2 (0,1);
    # step 3 zero -> (0,1); step 4 (1,0).
    r = np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 2.0], [0.0, 2.0], [3.0, 2.0]])
    expected = np.array([[1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, 1.0], [1.0, 0.0]])
    np.testing.assert_array_equal(rater_directions(r), expected)


# --- rates, tie-breaker ADE, aggregation, rated frames --------------------------------------------


def test_trust_region_rates():
    top, low = _line((1.0, 0.0)), _line((1.0, 0.0), offset=(0.0, 10.0))  # labels 9, 5
    split = top.copy()
    split[K5, 1] += 5.0  # inside top at 3 s only; 5 s: D = 5 / 1.8 -> 9 * 0.1**1.78 = 0.15
    preds = np.stack([top, low, split, np.full((20, 2), -50.0)])[:, None]
    raters = [[top, low]] * 4
    result = rater_feedback_score(preds, np.ones((4, 1)), raters, [[9.0, 5.0]] * 4, [FAST] * 4)
    np.testing.assert_allclose(
        result.score, [9.0, 5.0, (9.0 + 9.0 * 0.1 ** (5 / 1.8 - 1)) / 2, 4.0]
    )
    rates = trust_region_rates(result)
    assert rates.frames == 4
    assert rates.inside_any == 0.5  # frames 0, 1
    assert rates.inside_any_per_horizon == (0.75, 0.5)  # 3 s: 0, 1, 2; 5 s: 0, 1
    assert rates.inside_top == 0.25  # frame 0
    assert rates.inside_top_per_horizon == (0.5, 0.25)  # 3 s: 0, 2; 5 s: 0
    assert rates.at_floor == 0.25  # frame 3 (frame 2 is outside but scores 4.575)
    assert rates.as_dict()["inside_top_3s"] == 0.5


def test_top_rated_ade_picks_the_first_highest_rater():
    gt = _line((1.0, 0.0), n=21)  # 21 points: the 21st is dropped like in the RFS
    other = _line((0.0, 1.0))
    raters, labels = [other, gt, other], [5.0, 9.0, 9.0]
    zero = np.zeros((20, 2))
    # distances 1, 2, ..., 20: ADE@3s = mean(1..12) = 6.5, ADE@5s = mean(1..20) = 10.5
    assert top_rated_ade(zero, raters, labels, 3.0) == 6.5
    assert top_rated_ade(zero, raters, labels, 5) == 10.5
    with pytest.raises(RfsInputError):
        top_rated_ade(zero, raters, labels, 3.1)


def test_leaderboard_aggregate_weights_clusters_equally():
    scores = [10.0, 8.0, 9.0, 4.0]
    clusters = ["Cyclist", "Cyclist", "Cyclist", "Construction"]
    board = leaderboard_aggregate(scores, clusters)
    assert board["per_cluster"] == {"Cyclist": 9.0, "Construction": 4.0}
    assert board["cluster_frames"] == {"Cyclist": 3, "Construction": 1}
    assert board["average_score"] == 6.5  # (9 + 4) / 2
    assert board["frame_mean"] == 7.75  # 31 / 4
    assert board["frames"] == 4
    with pytest.raises(RfsInputError):
        leaderboard_aggregate([1.0], ["a", "b"])
    with pytest.raises(RfsInputError):
        leaderboard_aggregate([], [])


def test_is_rated_frame():
    assert is_rated_frame([8.0, 5.0, 2.0])
    assert not is_rated_frame([-1.0, -1.0, -1.0])
    assert not is_rated_frame([])


def test_config_rejects_horizons_off_the_grid():
    with pytest.raises(ValueError):
        RfsConfig(horizons_s=(3, 6))
    with pytest.raises(ValueError):
        RfsConfig(horizons_s=(3,), base_thresholds=(1.0, 1.8))
    assert RfsConfig().step_indices == (11, 19)
    assert RfsConfig(frequency_hz=1).step_indices == (2, 4)
