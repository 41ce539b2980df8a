"""The SI planner's tensor contracts: shapes, masks, cache, CFG, distillation, memory."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
import torch

from silog.eval.no_camera import FEATURE_NAMES
from silog.planner.config import PRESETS
from silog.planner.distill import attach_student, teacher_path_loss
from silog.planner.flow import euler_sample, guided_velocity, interpolate, sample_time
from silog.planner.memory import EgoMotionEncoding, MemoryBank, relative_poses
from silog.planner.model import ClipInputs, SIPlanner, TextInputs
from silog.planner.sampling import sample_actions, sample_sweep

VOCAB = 50
OPEN, NAME, CLOSE, EOS, PLAN = 7, 8, 9, 3, 6
B = 3


@pytest.fixture(scope="module", params=[False, True], ids=["attention_only", "scene_to_text"])
def model(request: pytest.FixtureRequest) -> SIPlanner:
    torch.manual_seed(0)
    config = replace(PRESETS["tiny"].model, vocab_size=VOCAB, scene_to_text=request.param)
    net = SIPlanner(config).eval()
    # A trained head is not zero; make the velocity depend on everything it reads.
    torch.nn.init.normal_(net.velocity_out.weight, std=0.5)
    return net


def make_inputs(config, batch: int = B, seed: int = 0) -> ClipInputs:
    g = torch.Generator().manual_seed(seed)
    h, w = config.image_size
    return ClipInputs(
        images=torch.randint(
            0,
            256,
            (batch, config.observation_frames, config.cameras, h, w, 3),
            generator=g,
            dtype=torch.uint8,
        ),
        past=torch.randn(batch, config.past_steps, 6, generator=g),
        prior_features=torch.randn(batch, len(FEATURE_NAMES), generator=g),
        question=torch.randint(10, VOCAB, (batch, 5), generator=g),
        question_valid=torch.tensor([[True] * 5, [True] * 3 + [False] * 2, [True] * 4 + [False]])[
            :batch
        ],
        prev_intent=torch.tensor([config.num_intents, 3, 5])[:batch],
        pose=torch.tensor(
            [[1.0, 2.0, 0.3], [0.0, 0.0, 0.0], [-5.0, 4.0, -2.0]], dtype=torch.float64
        )[:batch],
        time_s=torch.tensor([10.0, 20.0, 30.0], dtype=torch.float64)[:batch],
    )


def make_text(batch: int = B) -> TextInputs:
    rows = [
        [2, 11, 12, PLAN, 13, OPEN, NAME, CLOSE, EOS],
        [2, 14, PLAN, 15, OPEN, NAME, CLOSE, EOS, 0],
        [2, 16, PLAN, OPEN, NAME, CLOSE, EOS, 0, 0],
    ][:batch]
    ids = torch.tensor(rows)
    valid = torch.tensor([[t != 0 or i == 0 for i, t in enumerate(r)] for r in rows])
    span = torch.cumsum((ids == OPEN).long(), dim=1) > 0
    plan = torch.cumsum((ids == PLAN).long(), dim=1) > 0
    return TextInputs(ids, valid, span & valid, plan & valid)


def full_bank(model: SIPlanner, batch: int = B) -> MemoryBank:
    config = model.config
    bank = MemoryBank.empty(batch, config.bank_capacity, config.d_model, torch.device("cpu"))
    g = torch.Generator().manual_seed(5)
    for step in range(config.memory_clips):
        tokens = torch.randn(batch, config.memory_tokens, config.d_model, generator=g)
        pose = torch.tensor([[step * 2.0, 0.1 * step, 0.05 * step]] * batch, dtype=torch.float64)
        bank = bank.push(tokens, pose, torch.full((batch,), 9.0 + 0.5 * step, dtype=torch.float64))
    return bank


def cached_state(model: SIPlanner, inputs: ClipInputs, text: TextInputs, bank=None):
    state = model.encode_prefix(inputs, bank)
    state, logits = model.append_text(
        state, text.ids, 0, text.from_intent, text.from_plan, text.valid
    )
    return state, logits


def test_joint_pass_shapes(model: SIPlanner) -> None:
    config = model.config
    x_t = torch.randn(B, config.horizon, config.action_dim)
    out = model.forward_joint(
        make_inputs(config),
        make_text(),
        x_t,
        torch.rand(B),
        torch.tensor([0, 5, 20]),
        full_bank(model),
    )
    assert out.logits.shape == (B, 9, VOCAB)
    assert out.velocity.shape == (B, config.horizon, config.action_dim)
    assert out.denoised.shape == (B, config.horizon, config.action_dim)
    assert out.memory.shape == (B, config.memory_tokens, config.d_model)
    assert out.scene_logits.shape == (B, config.num_intents)


@torch.no_grad()
def test_cached_path_equals_joint_pass(model: SIPlanner) -> None:
    config = model.config
    inputs, text, bank = make_inputs(config), make_text(), full_bank(model)
    x_t = torch.randn(B, config.horizon, config.action_dim)
    t = torch.tensor([0.9, 0.5, 0.1])
    intent = torch.tensor([1, 7, config.uncond_index])
    joint = model.forward_joint(inputs, text, x_t, t, intent, bank)
    state, logits = cached_state(model, inputs, text, bank)
    velocity = model.cached_velocity(state, torch.arange(B), x_t, t, model.intent_bias(intent))
    torch.testing.assert_close(velocity, joint.velocity, atol=1e-5, rtol=1e-4)
    torch.testing.assert_close(logits[text.valid], joint.logits[text.valid], atol=1e-4, rtol=1e-4)
    memory = model.compress(state.hidden, state.valid)
    torch.testing.assert_close(memory, joint.memory, atol=1e-5, rtol=1e-4)


@torch.no_grad()
def test_token_by_token_decoding_equals_teacher_forcing(model: SIPlanner) -> None:
    config = model.config
    inputs, text = make_inputs(config, batch=1), make_text(batch=1)
    _, forced = cached_state(model, inputs, text)
    state = model.encode_prefix(inputs)
    for position in range(text.ids.shape[1]):
        state, logits = model.append_text(
            state,
            text.ids[:, position : position + 1],
            position,
            text.from_intent[:, position : position + 1],
            text.from_plan[:, position : position + 1],
        )
        torch.testing.assert_close(logits[:, 0], forced[:, position], atol=1e-4, rtol=1e-4)


@torch.no_grad()
def test_action_inputs_never_change_text_or_memory(model: SIPlanner) -> None:
    config = model.config
    inputs, text = make_inputs(config), make_text()
    intent = torch.tensor([0, 1, 2])
    a = model.forward_joint(inputs, text, torch.randn(B, 20, 2), torch.rand(B), intent)
    b = model.forward_joint(inputs, text, torch.randn(B, 20, 2), torch.rand(B), intent + 3)
    torch.testing.assert_close(a.logits, b.logits)
    torch.testing.assert_close(a.memory, b.memory)


@torch.no_grad()
@pytest.mark.parametrize(
    ("visibility", "hidden_tokens", "seen_tokens"),
    [
        ("no_plan", (NAME, 13, 15), (11, 14, 16)),
        ("no_intent_span", (NAME,), (13, 15)),
        ("none", (NAME, 11, 13, 14, 15, 16), ()),
        ("full", (), (NAME, 13)),
    ],
)
def test_cot_visibility_hides_exactly_its_part_from_the_action_head(
    model: SIPlanner, visibility: str, hidden_tokens: tuple[int, ...], seen_tokens: tuple[int, ...]
) -> None:
    """Tokens the setting hides never move the velocity; tokens it shows do (the text logits
    always read everything)."""
    net = SIPlanner(replace(model.config, fm_cot_visibility=visibility))
    net.load_state_dict(model.state_dict())
    net.eval()
    inputs, text = make_inputs(net.config), make_text()
    x_t, t, intent = torch.randn(B, 20, 2), torch.rand(B), torch.tensor([0, 1, 2])
    base = net.forward_joint(inputs, text, x_t, t, intent)

    def changed(token: int) -> TextInputs:
        return TextInputs(
            torch.where(text.ids == token, 40, text.ids),
            text.valid,
            text.from_intent,
            text.from_plan,
        )

    for token in hidden_tokens:
        other = net.forward_joint(inputs, changed(token), x_t, t, intent)
        torch.testing.assert_close(other.velocity, base.velocity)
        assert not torch.allclose(other.logits, base.logits)
    for token in seen_tokens:
        other = net.forward_joint(inputs, changed(token), x_t, t, intent)
        assert not torch.allclose(other.velocity, base.velocity)


@torch.no_grad()
def test_empty_bank_equals_no_memory(model: SIPlanner) -> None:
    config = model.config
    inputs, text = make_inputs(config), make_text()
    x_t, t, intent = torch.randn(B, 20, 2), torch.rand(B), torch.tensor([0, 1, 2])
    empty = MemoryBank.empty(B, config.bank_capacity, config.d_model, torch.device("cpu"))
    a = model.forward_joint(inputs, text, x_t, t, intent, empty)
    b = model.forward_joint(inputs, text, x_t, t, intent, None)
    torch.testing.assert_close(a.velocity, b.velocity, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(a.logits, b.logits, atol=1e-5, rtol=1e-5)
    c = model.forward_joint(inputs, text, x_t, t, intent, full_bank(model))
    assert not torch.allclose(a.velocity, c.velocity)


def test_fifo_bank_order_and_eviction() -> None:
    bank = MemoryBank.empty(2, 4, 1, torch.device("cpu"))
    for value in (1.0, 2.0, 3.0):
        active = torch.tensor([True, value != 2.0])
        bank = bank.push(
            torch.full((2, 2, 1), value),
            torch.zeros(2, 3, dtype=torch.float64),
            torch.full((2,), value, dtype=torch.float64),
            active,
        )
    assert bank.tokens[0, :, 0].tolist() == [2.0, 2.0, 3.0, 3.0]  # oldest evicted first
    assert bank.tokens[1, :, 0].tolist() == [1.0, 1.0, 3.0, 3.0]  # an inactive row keeps its bank
    assert bank.valid.all()


def test_ego_motion_encoding_is_zero_here_and_now_and_se2_invariant() -> None:
    torch.manual_seed(0)
    encoding = EgoMotionEncoding(16)
    here = torch.tensor([[3.0, -2.0, 0.7]], dtype=torch.float64)
    zero = encoding(relative_poses(here[:, None], here), torch.zeros(1, 1))
    assert torch.count_nonzero(zero) == 0
    entries = torch.tensor(
        [[[0.0, 0.0, 0.0], [4.0, 1.0, 0.2], [8.0, 3.0, 0.5]]], dtype=torch.float64
    )
    current = torch.tensor([[10.0, 4.0, 0.6]], dtype=torch.float64)
    angle, shift = 1.1, torch.tensor([100.0, -50.0], dtype=torch.float64)
    rotation = torch.tensor(
        [[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]],
        dtype=torch.float64,
    )

    def moved(poses: torch.Tensor) -> torch.Tensor:
        xy = poses[..., :2] @ rotation.T + shift
        return torch.cat([xy, poses[..., 2:] + angle], dim=-1)

    torch.testing.assert_close(
        relative_poses(entries, current),
        relative_poses(moved(entries), moved(current)),
        atol=1e-9,
        rtol=0,
    )


@torch.no_grad()
def test_cfg_scale_one_is_the_conditional_pass(model: SIPlanner) -> None:
    config = model.config
    state, _ = cached_state(model, make_inputs(config), make_text())
    intent = torch.tensor([2, 9, 14])
    noise = torch.randn(B, 20, 2)
    guided = sample_actions(model, state, intent, noise, guidance_scale=1.0, steps=2)
    bias = model.intent_bias(intent)
    conditional = euler_sample(
        lambda x, t: model.cached_velocity(state, torch.arange(B), x, t, bias), noise, 2
    )
    torch.testing.assert_close(guided, conditional, atol=1e-5, rtol=1e-5)


@torch.no_grad()
def test_batched_cond_uncond_equals_two_passes(model: SIPlanner) -> None:
    config = model.config
    state, _ = cached_state(model, make_inputs(config), make_text())
    intent = torch.tensor([2, 9, 14])
    uncond = torch.full_like(intent, config.uncond_index)
    rows = torch.arange(B)
    x, t = torch.randn(B, 20, 2), torch.full((B,), 0.7)
    both = model.cached_velocity(
        state,
        torch.cat([rows, rows]),
        torch.cat([x, x]),
        torch.cat([t, t]),
        model.intent_bias(torch.cat([intent, uncond])),
    )
    cond = model.cached_velocity(state, rows, x, t, model.intent_bias(intent))
    unc = model.cached_velocity(state, rows, x, t, model.intent_bias(uncond))
    torch.testing.assert_close(both, torch.cat([cond, unc]), atol=1e-5, rtol=1e-5)
    assert not torch.allclose(cond, unc)  # the intent bias is the only difference, and it acts


@torch.no_grad()
def test_sweep_equals_per_intent_cfg(model: SIPlanner) -> None:
    config = model.config
    state, _ = cached_state(model, make_inputs(config, batch=1), make_text(batch=1))
    noise = torch.randn(1, 20, 2)
    sweep = sample_sweep(model, state, noise, guidance_scale=1.5, steps=2)
    assert sweep.shape == (1, config.num_intents, 20, 2)
    for k in (0, 7, 19):
        single = sample_actions(model, state, torch.tensor([k]), noise, guidance_scale=1.5, steps=2)
        torch.testing.assert_close(sweep[0, k], single[0], atol=1e-5, rtol=1e-5)


@torch.no_grad()
def test_distilled_student_starts_at_the_warm_start_target(model: SIPlanner) -> None:
    config = model.config
    w = 1.5
    student = attach_student(model, w)
    rows = model.intent_embedder.all_rows()
    expected = w * rows[:-1] - (w - 1) * rows[-1:]
    torch.testing.assert_close(student(torch.arange(config.num_intents)), expected)
    # With w = 1 the warm start is e(k) itself: the student is the conditional teacher, loss 0.
    attach_student(model, 1.0)
    state, _ = cached_state(model, make_inputs(config), make_text())
    loss = teacher_path_loss(model, state, torch.tensor([1, 4, 6]), torch.randn(B, 20, 2), 1.0, 2)
    assert float(loss) < 1e-10
    model.distilled_embedder = None


def test_flow_primitives() -> None:
    g = torch.Generator().manual_seed(0)
    t = sample_time(8192, g)
    assert abs(float(t.mean()) - 0.6) < 0.02
    assert float(t.min()) >= 1e-3 and float(t.max()) <= 1.0
    x0, noise = torch.randn(4, 20, 2), torch.randn(4, 20, 2)
    # One Euler step along the ideal rectified-flow velocity lands on the data exactly.
    recovered = euler_sample(lambda x, _t: noise - x0, interpolate(x0, noise, torch.ones(4)), 1)
    torch.testing.assert_close(recovered, x0)
    constant = euler_sample(lambda x, _t: torch.full_like(x, 2.0), noise, 4)
    torch.testing.assert_close(constant, noise - 2.0)
    c, u = torch.randn(3), torch.randn(3)
    torch.testing.assert_close(guided_velocity(c, u, 0.0), u)
    torch.testing.assert_close(guided_velocity(c, u, 1.0), c)


def test_trajectory_normalisation_round_trips(model: SIPlanner) -> None:
    prior = torch.randn(B, 20, 2) * 10
    future = torch.randn(B, 20, 2) * 10
    back = model.denormalize_trajectory(model.normalize_trajectory(future, prior), prior)
    torch.testing.assert_close(back, future, atol=1e-5, rtol=1e-5)


def test_whitened_residuals_have_unit_covariance_and_noise_maps_to_smooth_plans() -> None:
    config = replace(PRESETS["tiny"].model, vocab_size=40)
    model = SIPlanner(config)
    # Smooth residuals: random accelerations held over the whole horizon, integrated twice.
    generator = torch.Generator().manual_seed(0)
    times = torch.arange(1, 21) * 0.25
    accel = torch.randn(4000, 1, 2, generator=generator) * torch.tensor([1.0, 0.3])
    jerk = torch.randn(4000, 1, 2, generator=generator) * 0.2
    residuals = 0.5 * accel * times[None, :, None] ** 2 + jerk * times[None, :, None] ** 3 / 6
    residuals = residuals + 0.02 * torch.randn(residuals.shape, generator=generator)  # sensor
    model.set_trajectory_statistics(residuals, floor_m=0.01)
    prior = torch.zeros_like(residuals)
    whitened = model.normalize_trajectory(residuals, prior).flatten(1)
    covariance = torch.cov(whitened.T)
    torch.testing.assert_close(covariance, torch.eye(40), atol=0.15, rtol=0.0)
    # What unit noise becomes in metres: as smooth as the data (second differences of the same
    # order), not independent jitter per waypoint.
    plans = model.denormalize_trajectory(torch.randn(500, 20, 2, generator=generator), prior[:500])

    def roughness(paths: torch.Tensor) -> float:
        return float((paths[:, 2:] - 2 * paths[:, 1:-1] + paths[:, :-2]).norm(dim=-1).mean())

    assert roughness(plans) < 2.0 * roughness(residuals)


@torch.no_grad()
def test_the_velocity_points_at_the_denoised_trajectory_and_starts_at_the_prototype() -> None:
    config = replace(PRESETS["tiny"].model, vocab_size=VOCAB)
    torch.manual_seed(1)
    model = SIPlanner(config).eval()
    inputs, text = make_inputs(config), make_text()
    x_t = torch.randn(B, config.horizon, config.action_dim)
    t = torch.tensor([0.9, 0.5, 0.1])
    intent = torch.tensor([1, 7, config.uncond_index])
    out = model.forward_joint(inputs, text, x_t, t, intent)
    torch.testing.assert_close(out.velocity, (x_t - out.denoised) / t.view(-1, 1, 1))
    # A fresh model's residual head is zero: from zero noise, two Euler steps land exactly on
    # the prototype head's reading of the intent (CFG at w = 1 is the conditional field).
    state, _ = cached_state(model, inputs, text, None)
    plan = sample_actions(model, state, intent, torch.zeros_like(x_t), guidance_scale=1.0, steps=2)
    expected = model.prototype_head(model.intent_bias(intent)).view_as(plan)
    torch.testing.assert_close(plan, expected, atol=1e-5, rtol=1e-5)
