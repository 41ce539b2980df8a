"""A learned baseline that sees everything the planner sees except the cameras: the ego past
and the route command.

Why it exists: the kinematic baselines (baselines.py) know nothing about what drivers usually
do at a given speed on a given route, so beating them says little about whether a planner
uses its images. A model fitted on the same non-visual inputs is the honest floor: whatever
the planner does better than this must come from what it sees. On counterfactual pairs, where
the history and route are identical and only the cameras differ, it necessarily gives both
members the same plan and intent.

Two small closed-form-ish models on one feature vector (``features``):

- trajectory: ridge regression of the residual over constant velocity (so an untrained or
  heavily regularised model *is* constant velocity), its penalty chosen on a held-out fold of
  the training data;
- intent: multinomial logistic regression (softmax, L2) over the intents seen in training
  only (one never seen gets probability 0), fitted by preconditioned accelerated gradient
  descent (deterministic), its penalty also chosen on the held-out fold.

Plain numpy, float64 throughout; the fitted model round-trips through plain JSON.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from silog.eval.baselines import FUTURE_POINTS, constant_velocity, turn_rate
from silog.logformat.taxonomy import INTENTS
from silog.logformat.trajectory import PAST_STEPS

ROUTES: tuple[str, ...] = ("UNKNOWN", "GO_STRAIGHT", "GO_LEFT", "GO_RIGHT")  # RouteCommand.msg
PAST_COLUMNS = ("x", "y", "vx", "vy", "ax", "ay")
MIN_SAMPLES = 5  # the held-out fold needs at least one sample, the fit a few more
HOLDOUT_EVERY = 5  # every 5th sample (or group) is held out: a 20 % validation fold
# Penalties on standardised features, per sample (the loss is a mean): 1e-4 is nearly least
# squares, 1e4 constant velocity to within 1e-4 of the residual.
RIDGE_PENALTIES: tuple[float, ...] = tuple(float(10.0**e) for e in np.arange(-4.0, 4.5, 0.5))
INTENT_PENALTIES: tuple[float, ...] = (1e-3, 1e-2, 1e-1, 1.0, 10.0)  # 10: nearly the prior
DEFAULT_INTENT_PENALTY = 1e-2  # when the labelled samples are too few to choose
INTENT_STEPS = 400
INTENT_TOLERANCE = 1e-5  # on the gradient's largest entry: converged well past any use
SELECT_MAX_SAMPLES = 20_000  # the intent penalty is chosen on at most this many (a stride)
FORMAT = "silog.no_camera_baseline/1"

FEATURE_NAMES: tuple[str, ...] = (
    *(f"past_{c}_{i}" for i in range(PAST_STEPS) for c in PAST_COLUMNS),
    "speed",
    "speed_sq",
    "heading",
    "yaw_rate",
    "yaw_rate_x_speed",
    *(f"route_{r}" for r in ROUTES),
    *(f"route_{r}_x_speed" for r in ROUTES),
    *(f"route_{r}_x_speed_sq" for r in ROUTES),
)


def route_index(name: str) -> int:
    """The RouteCommand code of a route name (``GO_LEFT``, any case)."""
    try:
        return ROUTES.index(str(name).strip().upper())
    except ValueError:
        raise ValueError(f"unknown route command {name!r}; expected one of {ROUTES}") from None


def _check_past(past: Any) -> np.ndarray:
    array = np.asarray(past, dtype=np.float64)
    if array.ndim != 3 or array.shape[1:] != (PAST_STEPS, len(PAST_COLUMNS)):
        raise ValueError(
            f"past must be (N, {PAST_STEPS}, {len(PAST_COLUMNS)}) [x, y, vx, vy, ax, ay], "
            f"got {array.shape}"
        )
    return array


def _check_route(route: Any, n: int) -> np.ndarray:
    array = np.asarray(route)
    if array.shape != (n,):
        raise ValueError(f"route must be ({n},) route codes, got {array.shape}")
    integral = np.issubdtype(array.dtype, np.integer) or (
        np.issubdtype(array.dtype, np.floating) and bool(np.all(array == np.round(array)))
    )
    if not integral:
        raise ValueError(f"route must hold integer codes 0..3, got dtype {array.dtype}")
    array = array.astype(np.int64)
    bad = (array < 0) | (array >= len(ROUTES))
    if bad.any():
        raise ValueError(
            f"route codes must be 0..{len(ROUTES) - 1} {ROUTES}: {array[bad][0]} at "
            f"sample {int(np.flatnonzero(bad)[0])}"
        )
    return array


def _require_finite(name: str, array: np.ndarray) -> None:
    bad = ~np.isfinite(array.reshape(len(array), -1)).all(axis=1)
    if bad.any():
        raise ValueError(
            f"{name} has non-finite values in {int(bad.sum())} samples "
            f"(first: sample {int(np.flatnonzero(bad)[0])})"
        )


def features(past: Any, route: Any) -> np.ndarray:
    """(N, len(FEATURE_NAMES)) raw features of ``past`` (N, 16, 6) and ``route`` (N,) codes.

    The flattened past carries the whole motion history; speed and speed² let the residual
    grow with speed the way braking and turning distances do; the yaw rate and lateral
    acceleration (yaw rate times speed) continue a turn already under way; the route one-hot and
    its products with speed and speed² let a turn ahead bend the plan by an amount that
    depends on speed, which a purely linear model of the past cannot express.
    """
    past = _check_past(past)
    route = _check_route(route, len(past))
    _require_finite("past", past)
    n = len(past)
    vx, vy = past[:, -1, 2], past[:, -1, 3]
    speed = np.hypot(vx, vy)
    yaw_rate = turn_rate(past)
    onehot = np.eye(len(ROUTES))[route]
    columns = [
        past.reshape(n, -1),
        speed[:, None],
        speed[:, None] ** 2,
        np.arctan2(vy, vx)[:, None],
        yaw_rate[:, None],
        (yaw_rate * speed)[:, None],
        onehot,
        onehot * speed[:, None],
        onehot * speed[:, None] ** 2,
    ]
    return np.concatenate(columns, axis=1)


def _standardiser(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and scale per feature; a constant feature (the last past row is the origin) keeps
    scale 1 so it standardises to 0 instead of dividing by zero."""
    mean = x.mean(axis=0)
    scale = x.std(axis=0)
    return mean, np.where(scale > 1e-9, scale, 1.0)


def _holdout(n: int, groups: np.ndarray | None) -> np.ndarray:
    """Boolean (n,) validation mask: every HOLDOUT_EVERY-th group in sorted order (the last
    one when there are fewer), or every HOLDOUT_EVERY-th sample without groups. Groups keep
    overlapping clips of one sequence on one side, so the fold measures generalisation."""
    if groups is not None:
        names = sorted(set(groups.tolist()))
        if len(names) >= 2:
            held = set(names[HOLDOUT_EVERY - 1 :: HOLDOUT_EVERY]) or {names[-1]}
            return np.array([g in held for g in groups.tolist()])
    return np.arange(n) % HOLDOUT_EVERY == HOLDOUT_EVERY - 1


def _ridge_path(
    x: np.ndarray, y: np.ndarray, penalties: Sequence[float]
) -> list[tuple[np.ndarray, np.ndarray]]:
    """(weights, bias) per penalty for min (1/n)|Y - XW - b|² + λ(|W|² + |b|²) on centred X.

    The bias (the mean residual) is penalised too, so a strong penalty shrinks the whole model
    to constant velocity: a training set too small or too unlike the held-out fold to say
    more than that falls back to the kinematic baseline instead of a biased guess. With the
    features centred the bias decouples: b = mean(Y) / (1 + λ). One eigendecomposition of the
    Gram matrix serves every penalty."""
    mean_x, mean_y = x.mean(axis=0), y.mean(axis=0)
    xc, yc = x - mean_x, y - mean_y
    values, vectors = np.linalg.eigh(xc.T @ xc / len(x))
    values = np.clip(values, 0.0, None)
    projected = vectors.T @ (xc.T @ yc / len(x))
    path = []
    for penalty in penalties:
        weights = vectors @ (projected / (values + penalty)[:, None])
        path.append((weights, mean_y / (1.0 + penalty) - mean_x @ weights))
    return path


@dataclass(frozen=True, eq=False)
class ResidualRidge:
    """A ridge regression from raw features to a residual, with its standardiser."""

    feature_mean: np.ndarray  # (F,)
    feature_scale: np.ndarray  # (F,)
    weights: np.ndarray  # (F, R): standardised features -> residual
    bias: np.ndarray  # (R,)
    penalty: float
    holdout: dict[str, float]  # validation ADE of constant velocity and of the ridge

    def predict(self, raw: np.ndarray) -> np.ndarray:
        return ((raw - self.feature_mean) / self.feature_scale) @ self.weights + self.bias


def fit_residual_ridge(
    raw: np.ndarray, residual: np.ndarray, groups: np.ndarray | None = None
) -> ResidualRidge:
    """Ridge from ``raw`` features (N, F) to ``residual`` (N, 40) over constant velocity, the
    penalty chosen by ADE on a held-out fold of whole ``groups`` (sequences), then refitted on
    all samples. Also the planner's prior (planner/model.py), so both start from one fit."""
    held = _holdout(len(raw), groups)
    train, val = ~held, held
    mean, scale = _standardiser(raw[train])
    path = _ridge_path((raw[train] - mean) / scale, residual[train], RIDGE_PENALTIES)
    x_val = (raw[val] - mean) / scale
    best, best_ade = len(RIDGE_PENALTIES) - 1, np.inf
    for i in reversed(range(len(RIDGE_PENALTIES))):  # ties go to the stronger penalty
        weights, bias = path[i]
        score = _mean_ade(x_val @ weights + bias, residual[val])
        if score < best_ade:
            best, best_ade = i, score
    cv_ade = _mean_ade(np.zeros_like(residual[val]), residual[val])
    mean, scale = _standardiser(raw)
    [(weights, bias)] = _ridge_path((raw - mean) / scale, residual, [RIDGE_PENALTIES[best]])
    return ResidualRidge(
        mean,
        scale,
        weights,
        bias,
        RIDGE_PENALTIES[best],
        {"cv_ade5": cv_ade, "ridge_ade5": best_ade},
    )


def _mean_ade(residual_pred: np.ndarray, residual_true: np.ndarray) -> float:
    """ADE over the 20 waypoints; constant velocity cancels in the difference of residuals."""
    diff = (residual_pred - residual_true).reshape(len(residual_pred), FUTURE_POINTS, 2)
    return float(np.linalg.norm(diff, axis=-1).mean())


def _softmax(logits: np.ndarray) -> np.ndarray:
    shifted = logits - logits.max(axis=1, keepdims=True)
    e = np.exp(shifted)
    return e / e.sum(axis=1, keepdims=True)


def _softmax_fit(
    x: np.ndarray, labels: np.ndarray, classes: int, penalty: float
) -> tuple[np.ndarray, np.ndarray]:
    """Weights (D, K) and bias (K,) minimising mean cross-entropy + (penalty/2)|W|².

    Böhning's bound: the softmax loss's Hessian is at most 1/2 times the feature second
    moment G (per class), so stepping by M⁻¹·gradient with M = G/2 + penalty never overshoots.
    That is gradient descent in the metric M, which is what makes it fast on the strongly
    correlated past features where plain steps of 1/L crawl; Nesterov acceleration on top,
    from zero, until the largest gradient entry is below INTENT_TOLERANCE or INTENT_STEPS
    steps: no line search, no randomness, so the same data always gives the same model.
    """
    n, d = x.shape
    if classes == 1:
        return np.zeros((d, 1)), np.zeros(1)
    xb = np.hstack([x, np.ones((n, 1))])
    target = np.eye(classes)[labels]
    ridge = np.full(d + 1, penalty)
    ridge[-1] = 0.0  # the bias is not penalised
    metric = 0.5 * (xb.T @ xb / n) + np.diag(ridge)
    # symmetric positive definite: the bias entry is 1/2 and every other diagonal entry has
    # the penalty; one inverse serves every step
    preconditioner = np.linalg.inv(metric)
    w = np.zeros((d + 1, classes))
    ahead = w.copy()
    t = 1.0
    for _ in range(INTENT_STEPS):
        grad = xb.T @ (_softmax(xb @ ahead) - target) / n + ridge[:, None] * ahead
        if float(np.abs(grad).max()) < INTENT_TOLERANCE:
            w = ahead
            break
        w_next = ahead - preconditioner @ grad
        t_next = (1.0 + np.sqrt(1.0 + 4.0 * t * t)) / 2.0
        ahead = w_next + ((t - 1.0) / t_next) * (w_next - w)
        w, t = w_next, t_next
    return w[:-1], w[-1]


def _log_loss(x: np.ndarray, labels: np.ndarray, weights: np.ndarray, bias: np.ndarray) -> float:
    probs = _softmax(x @ weights + bias)
    return float(-np.log(np.clip(probs[np.arange(len(labels)), labels], 1e-12, None)).mean())


def _as_mask(sample_mask: Any, n: int) -> np.ndarray:
    if sample_mask is None:
        return np.ones(n, dtype=bool)
    mask = np.asarray(sample_mask)
    if mask.shape != (n,) or mask.dtype != np.bool_:
        raise ValueError(f"sample_mask must be ({n},) booleans, got {mask.shape} {mask.dtype}")
    return mask


def _as_intent(intent: Any, n: int) -> np.ndarray:
    array = np.asarray(intent)
    if array.shape != (n,) or not np.issubdtype(array.dtype, np.integer):
        raise ValueError(
            f"intent must be ({n},) integer taxonomy indices, got {array.shape} {array.dtype}"
        )
    array = array.astype(np.int64)
    bad = (array < -1) | (array >= len(INTENTS))
    if bad.any():
        raise ValueError(
            f"intent indices must be 0..{len(INTENTS) - 1} (-1: no label): {array[bad][0]} at "
            f"sample {int(np.flatnonzero(bad)[0])}"
        )
    return array


def _array(values: Any, name: str, shape: tuple[int, ...]) -> np.ndarray:
    array = np.asarray(values, dtype=np.float64)
    if array.shape != shape or not np.isfinite(array).all():
        raise ValueError(f"{name} must be finite and shaped {shape}, got {array.shape}")
    return array


@dataclass(frozen=True, eq=False)
class NoCameraBaseline:
    """A fitted no-camera baseline; build it with ``fit`` or ``from_json``."""

    feature_mean: np.ndarray  # (D,) over the training samples
    feature_scale: np.ndarray  # (D,)
    trajectory_weights: np.ndarray  # (D, 40): standardised features -> residual over CV
    trajectory_bias: np.ndarray  # (40,)
    ridge_penalty: float
    intent_classes: tuple[int, ...]  # taxonomy indices seen in training, ascending
    intent_weights: np.ndarray  # (D, K)
    intent_bias: np.ndarray  # (K,)
    intent_penalty: float
    samples: int  # trajectory training samples
    intent_samples: int
    holdout: dict[str, float] = field(default_factory=dict)  # validation ADE: cv, ridge

    def __post_init__(self) -> None:
        d, k = len(FEATURE_NAMES), len(self.intent_classes)
        out = FUTURE_POINTS * 2
        for name, shape in (
            ("feature_mean", (d,)),
            ("feature_scale", (d,)),
            ("trajectory_weights", (d, out)),
            ("trajectory_bias", (out,)),
            ("intent_weights", (d, k)),
            ("intent_bias", (k,)),
        ):
            object.__setattr__(self, name, _array(getattr(self, name), name, shape))
        if (self.feature_scale <= 0).any():
            raise ValueError("feature_scale must be positive")
        classes = [int(c) for c in self.intent_classes]
        if (
            not classes
            or classes != sorted(set(classes))
            or not 0 <= classes[0] <= classes[-1] < len(INTENTS)
        ):
            raise ValueError(f"intent_classes must be ascending distinct 0..19, got {classes}")
        object.__setattr__(self, "intent_classes", tuple(classes))

    @classmethod
    def fit(
        cls,
        past: Any,
        route: Any,
        future: Any,
        intent: Any,
        *,
        sample_mask: Any = None,
        groups: Sequence[str] | None = None,
    ) -> NoCameraBaseline:
        """Fit on ``past`` (N, 16, 6), ``route`` (N,) codes 0..3, ``future`` (N, 20, 2) and
        ``intent`` (N,) taxonomy indices (-1: no label; such samples train the trajectory only).

        ``sample_mask`` (N,) selects the samples to use; the others may hold anything (NaN
        futures, unknown intents). ``groups`` (N,) names each sample's sequence or log, so the
        held-out fold that picks the penalties holds out whole groups.
        """
        past = _check_past(past)
        n = len(past)
        mask = _as_mask(sample_mask, n)
        routes = np.asarray(route)
        if routes.shape != (n,):
            raise ValueError(f"route must be ({n},) route codes, got {routes.shape}")
        fut = np.asarray(future, dtype=np.float64)
        if fut.shape != (n, FUTURE_POINTS, 2):
            raise ValueError(f"future must be ({n}, {FUTURE_POINTS}, 2), got {fut.shape}")
        intents = np.asarray(intent)
        if intents.shape != (n,):
            raise ValueError(f"intent must be ({n},) taxonomy indices, got {intents.shape}")
        group_array = None
        if groups is not None:
            group_array = np.asarray([str(g) for g in groups], dtype=object)
            if group_array.shape != (n,):
                raise ValueError(f"groups must name each of the {n} samples, got {len(groups)}")
            group_array = group_array[mask]
        past, fut = past[mask], fut[mask]
        route = _check_route(routes[mask], len(past))
        labels = _as_intent(intents[mask], len(past))
        if len(past) < MIN_SAMPLES:
            raise ValueError(
                f"the no-camera baseline needs at least {MIN_SAMPLES} training samples, "
                f"got {len(past)}"
            )
        _require_finite("past", past)
        _require_finite("future", fut)
        raw = features(past, route)
        residual = (fut - constant_velocity(past)).reshape(len(past), -1)
        ridge = fit_residual_ridge(raw, residual, group_array)
        held = _holdout(len(raw), group_array)
        x = (raw - ridge.feature_mean) / ridge.feature_scale

        labelled = labels >= 0
        if not labelled.any():
            raise ValueError("no training sample has an intent label (all are -1)")
        classes = np.unique(labels[labelled])
        code = np.searchsorted(classes, labels[labelled])
        alpha = _choose_intent_penalty(raw[labelled], code, len(classes), held[labelled])
        w_intent, b_intent = _softmax_fit(x[labelled], code, len(classes), alpha)
        return cls(
            feature_mean=ridge.feature_mean,
            feature_scale=ridge.feature_scale,
            trajectory_weights=ridge.weights,
            trajectory_bias=ridge.bias,
            ridge_penalty=ridge.penalty,
            intent_classes=tuple(int(c) for c in classes),
            intent_weights=w_intent,
            intent_bias=b_intent,
            intent_penalty=alpha,
            samples=len(raw),
            intent_samples=int(labelled.sum()),
            holdout=ridge.holdout,
        )

    def _standardised(self, past: Any, route: Any) -> np.ndarray:
        return (features(past, route) - self.feature_mean) / self.feature_scale

    def predict_trajectory(self, past: Any, route: Any) -> np.ndarray:
        """(N, 20, 2) waypoints at t = 0.25 ... 5 s: constant velocity plus the residual."""
        x = self._standardised(past, route)
        residual = (x @ self.trajectory_weights + self.trajectory_bias).reshape(
            -1, FUTURE_POINTS, 2
        )
        return constant_velocity(_check_past(past)) + residual

    def predict_intent_proba(self, past: Any, route: Any) -> np.ndarray:
        """(N, 20) probabilities in taxonomy order; intents never seen in training get 0."""
        x = self._standardised(past, route)
        probs = np.zeros((len(x), len(INTENTS)))
        probs[:, list(self.intent_classes)] = _softmax(x @ self.intent_weights + self.intent_bias)
        return probs

    def predict_intent(self, past: Any, route: Any) -> np.ndarray:
        """(N,) the most probable intent's taxonomy index (the lower index on a tie)."""
        return np.argmax(self.predict_intent_proba(past, route), axis=1)

    def to_json(self) -> str:
        """Plain JSON: lists of floats, the feature names, and the format tag."""
        return json.dumps(
            {
                "format": FORMAT,
                "features": list(FEATURE_NAMES),
                "feature_mean": self.feature_mean.tolist(),
                "feature_scale": self.feature_scale.tolist(),
                "trajectory_weights": self.trajectory_weights.tolist(),
                "trajectory_bias": self.trajectory_bias.tolist(),
                "ridge_penalty": float(self.ridge_penalty),
                "intent_classes": list(self.intent_classes),
                "intent_weights": self.intent_weights.tolist(),
                "intent_bias": self.intent_bias.tolist(),
                "intent_penalty": float(self.intent_penalty),
                "samples": int(self.samples),
                "intent_samples": int(self.intent_samples),
                "holdout": {k: float(v) for k, v in self.holdout.items()},
            }
        )

    @classmethod
    def from_json(cls, text: str | bytes) -> NoCameraBaseline:
        """The model ``to_json`` wrote; ValueError for anything else."""
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ValueError(f"not JSON: {exc}") from exc
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            raise ValueError(f"not a {FORMAT} model")
        if data.get("features") != list(FEATURE_NAMES):
            raise ValueError("the model was fitted on a different feature set")
        try:
            return cls(
                feature_mean=np.asarray(data["feature_mean"], np.float64),
                feature_scale=np.asarray(data["feature_scale"], np.float64),
                trajectory_weights=np.asarray(data["trajectory_weights"], np.float64),
                trajectory_bias=np.asarray(data["trajectory_bias"], np.float64),
                ridge_penalty=float(data["ridge_penalty"]),
                intent_classes=tuple(int(c) for c in data["intent_classes"]),
                intent_weights=np.asarray(data["intent_weights"], np.float64).reshape(
                    len(FEATURE_NAMES), len(data["intent_classes"])
                ),
                intent_bias=np.asarray(data["intent_bias"], np.float64),
                intent_penalty=float(data["intent_penalty"]),
                samples=int(data["samples"]),
                intent_samples=int(data["intent_samples"]),
                holdout={str(k): float(v) for k, v in data.get("holdout", {}).items()},
            )
        except (KeyError, TypeError) as exc:
            raise ValueError(f"malformed {FORMAT} model: {exc!r}") from exc


def _choose_intent_penalty(
    raw: np.ndarray, labels: np.ndarray, classes: int, held: np.ndarray
) -> float:
    """The INTENT_PENALTIES value with the lowest held-out log loss (ties: the stronger one);
    DEFAULT_INTENT_PENALTY when either side of the fold is empty or has one class only."""
    train, val = ~held, held
    if classes == 1 or not val.any() or len(np.unique(labels[train])) < 2:
        return DEFAULT_INTENT_PENALTY
    rows = np.flatnonzero(train)
    rows = rows[:: -(-len(rows) // SELECT_MAX_SAMPLES)]  # every k-th, at most the cap
    mean, scale = _standardiser(raw[rows])
    seen = np.unique(labels[rows])
    code = np.searchsorted(seen, labels[rows])
    x_train, x_val = (raw[rows] - mean) / scale, (raw[val] - mean) / scale
    # a validation intent unseen in the training fold would cost every penalty the same
    # (its probability is 0 whatever the penalty): those samples are left out of the loss
    val_code = np.where(np.isin(labels[val], seen), np.searchsorted(seen, labels[val]), -1)
    best, best_loss = DEFAULT_INTENT_PENALTY, np.inf
    for penalty in sorted(INTENT_PENALTIES, reverse=True):
        weights, bias = _softmax_fit(x_train, code, len(seen), penalty)
        known = val_code >= 0
        loss = _log_loss(x_val[known], val_code[known], weights, bias) if known.any() else 0.0
        if loss < best_loss:
            best, best_loss = penalty, loss
    return best
