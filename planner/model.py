"""The SI planner: one shared transformer carrying the AR chain of thought and the FM action head.

Token layout of one clip (block order = attention order):

    memory   prev-intent token, FIFO bank tokens (+ SE(2) ego-motion encoding)   bidirectional
    vision   3 front cameras x CNN cells (observation window fused)             bidirectional
    past     16 past states at 4 Hz                                               bidirectional
    question route word + question words                                          bidirectional
    text     <bos> CoT ... <intent> name </intent> <eos>  (or a VQA answer)       causal
    action   time token + T waypoint tokens, intent bias e(k) on every one        bidirectional

The prefix never reads text or action tokens and text never reads action tokens, so training
runs the prefix, then the whole text (causal), then the action block, each against the keys and
values of the blocks before it: the passes inference makes, with the text at once instead of
token by token, so both compute the very same activations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from silog.eval.no_camera import FEATURE_NAMES, ResidualRidge
from silog.planner.backbone import Backbone, KeyValueCache
from silog.planner.config import ModelConfig
from silog.planner.flow import TIME_FLOOR
from silog.planner.intent_embedding import DistilledIntentEmbedder, IntentEmbedder
from silog.planner.memory import EgoMotionEncoding, MemoryBank, MemoryCompressor, relative_poses

PAST_SCALE = torch.tensor([10.0, 10.0, 10.0, 10.0, 3.0, 3.0])
WAYPOINT_DT_S = 0.25


@dataclass
class ClipInputs:
    """What the planner sees of a clip before it says anything."""

    images: torch.Tensor  # uint8 (B, frames, cameras, H, W, 3): this clip first, then earlier
    past: torch.Tensor  # (B, 16, 6): x, y, vx, vy, ax, ay in the ego frame
    # float (B, F): the no-camera features of past and route (silog.eval.no_camera.features),
    # what the trajectory prior reads
    prior_features: torch.Tensor
    question: torch.Tensor  # long (B, Q): route word then question words
    question_valid: torch.Tensor  # bool (B, Q)
    prev_intent: torch.Tensor  # long (B,): the previous clip's intent, K when unknown
    pose: torch.Tensor  # float64 (B, 3): x, y, yaw in the log's odom frame
    time_s: torch.Tensor  # float64 (B,)


@dataclass
class TextInputs:
    ids: torch.Tensor  # long (B, L): <bos> ... <eos> then padding
    valid: torch.Tensor  # bool (B, L)
    # bool (B, L): <intent> and every token after it (the name, </intent>, <eos>). The tokens after
    # the span read the name, so hiding the span alone would still leak it.
    from_intent: torch.Tensor
    # bool (B, L): the Plan step's tag and every token after it (the plan names the maneuver).
    from_plan: torch.Tensor


@dataclass
class JointOutputs:
    logits: torch.Tensor  # (B, L, vocab): next-token logits at each text position
    velocity: torch.Tensor  # (B, T, D)
    denoised: torch.Tensor  # (B, T, D): the clean normalised trajectory the velocity points at
    memory: torch.Tensor  # (B, M, d): this clip's compressed tokens for the bank
    scene_logits: torch.Tensor  # (B, K): the intent read off the perception vector (training aid)


@dataclass
class PrefixState:
    cache: KeyValueCache
    valid: torch.Tensor  # (B, S) keys that exist (prefix and decoded text)
    action_visible: torch.Tensor  # (B, S) keys the action block may read
    hidden: torch.Tensor  # (B, S, d) final hidden states, for the memory compressor
    scene: torch.Tensor  # (B, d) mean of the prefix's final hidden states + perception
    scene_logits: torch.Tensor  # (B, K) the scene-intent head on the perception vector

    def select(self, rows: torch.Tensor) -> PrefixState:
        """The state of scene ``rows[i]`` as row i (CFG and sweep rows share a scene's cache)."""
        return PrefixState(
            self.cache.select_rows(rows),
            self.valid[rows],
            self.action_visible[rows],
            self.hidden[rows],
            self.scene[rows],
            self.scene_logits[rows],
        )


def sinusoid(t: torch.Tensor, width: int) -> torch.Tensor:
    """Sinusoidal features of t with periods from 4e-3 to 4 (t lives in [0, 1])."""
    half = width // 2
    periods = 4e-3 * (4.0 / 4e-3) ** torch.linspace(0.0, 1.0, half, device=t.device)
    angles = 2 * math.pi * t[:, None].float() / periods
    return torch.cat([angles.sin(), angles.cos()], dim=-1)


class ResidualBlock(nn.Module):
    def __init__(self, channels: int) -> None:
        super().__init__()
        self.norm = nn.GroupNorm(_groups(channels), channels)
        self.conv = nn.Conv2d(channels, channels, 3, padding=1)
        nn.init.zeros_(self.conv.weight)  # starts as the identity
        nn.init.zeros_(self.conv.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.conv(F.gelu(self.norm(x)))


def _groups(channels: int) -> int:
    return next(g for g in (8, 4, 2, 1) if channels % g == 0)


class VisionEncoder(nn.Module):
    """A CNN per camera (shared weights) over the observation window stacked as channels; every
    cell of its last feature map is a token, so a cue a few pixels wide keeps a token of its own
    instead of being averaged away.

    Each stage is normalised (GroupNorm): without it the features grew to a scale at which a
    few image-independent channels dominated every token, and the transformer learned to
    ignore the cameras (text loss unchanged with the images shuffled).
    """

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        channels = 3 * config.observation_frames
        for width in config.vision_channels:
            layers += [
                nn.Conv2d(channels, width, 3, stride=2, padding=1),
                nn.GroupNorm(_groups(width), width),
                nn.GELU(),
                ResidualBlock(width),
            ]
            channels = width
        self.convs = nn.Sequential(*layers)
        for layer in self.convs:
            if isinstance(layer, nn.Conv2d):
                nn.init.kaiming_normal_(layer.weight, nonlinearity="relu")
                nn.init.zeros_(layer.bias)
        self.norm = nn.LayerNorm(channels)
        self.project = nn.Linear(channels, config.d_model)
        rows, columns = config.vision_grid
        self.camera = nn.Parameter(torch.randn(config.cameras, 1, config.d_model) * 0.02)
        self.cell = nn.Parameter(torch.randn(1, rows * columns, config.d_model) * 0.02)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """``images`` uint8 (B, frames, cameras, H, W, 3) -> (B, cameras * cells, d)."""
        batch, frames, cameras, height, width, _ = images.shape
        pixels = images.permute(0, 2, 1, 5, 3, 4).reshape(
            batch * cameras, frames * 3, height, width
        )
        # Roughly unit scale: 8-bit pixels have a spread of about 64 levels.
        features = self.convs((pixels.float() - 128.0) / 64.0).flatten(2).transpose(1, 2)
        tokens = self.project(self.norm(features)).view(
            batch, cameras, -1, self.project.out_features
        )
        return (tokens + self.camera + self.cell).flatten(1, 2)


class SIPlanner(nn.Module):
    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        config.validate()
        self.config = config
        d = config.d_model
        k = config.num_intents
        self.vision = VisionEncoder(config)
        self.past_in = nn.Linear(6, d)
        self.past_step = nn.Parameter(torch.randn(1, config.past_steps, d) * 0.02)
        self.tokens = nn.Embedding(config.vocab_size, d)
        # Untied from the input embedding: a tied head at the embedding's scale starts the
        # cross-entropy far above log(vocab) and fights the inputs for the same vectors.
        self.text_head = nn.Linear(d, config.vocab_size, bias=False)
        self.question_position = nn.Parameter(torch.randn(1, config.max_question_tokens, d) * 0.02)
        self.text_position = nn.Parameter(torch.randn(1, config.max_text_tokens, d) * 0.02)
        # Kept apart from the CFG embedder so their gradients do not interfere.
        self.prev_intent = nn.Embedding(k + 1, d)
        self.memory_type = nn.Parameter(torch.randn(1, 1, d) * 0.02)
        self.ego_motion = EgoMotionEncoding(d)
        self.compressor = MemoryCompressor(d, config.n_heads, config.memory_tokens)
        self.backbone = Backbone(d, config.n_layers, config.n_heads, config.ffn_mult)
        self.intent_embedder = IntentEmbedder(k, config.intent_hidden, d)
        self.distilled_embedder: DistilledIntentEmbedder | None = None
        self.time_mlp = nn.Sequential(nn.Linear(d, d), nn.SiLU(), nn.Linear(d, d))
        self.waypoint_in = nn.Linear(config.action_dim, d)
        self.waypoint_index = nn.Parameter(torch.randn(1, config.horizon, d) * 0.02)
        # The action block predicts the clean trajectory, x̂0 = P e + r (P e: the prototype
        # head's reading of the intent bias, r: the network's per-waypoint residual), and the
        # velocity follows from it, v = (x_t - x̂0) / t, the same field rectified flow samples
        # (see denoised_velocity). The plan of a named intent then starts at that intent's mean
        # trajectory instead of having to find it through the whole network: predicting the
        # velocity directly, plans barely moved with the intent (pair plan accuracy 0/16).
        self.velocity_out = nn.Linear(d, config.action_dim)
        self.prototype_head = nn.Linear(d, config.horizon * config.action_dim)
        # The intent read off the perception vector, before any text. Only training uses it:
        # in the chain of thought a handful of tokens ("red", "stalled") depend on the pixels,
        # too few for their gradient to teach a from-scratch CNN to see; this loss gives the
        # cameras a direct one.
        self.scene_intent_head = nn.Linear(d, k)
        # The scene summary added to every text token's input: a direct line from what the
        # prefix saw to each word, where attention alone let the text ignore the prefix.
        self.scene_to_text = nn.Linear(d, d) if config.scene_to_text else None
        # What the clip shows, apart from what was said before it: the camera tokens'
        # channel-wise maximum (a cue a few cells wide survives a maximum where a mean over the
        # prefix dilutes it) with the mean of the past-state tokens. The scene-intent head
        # reads only this, so it cannot copy the previous intent or the memory of the previous
        # clip's chain of thought; the vision pre-stage trains it (planner/vision_prestage.py).
        # It joins the scene summary that the text and the actions read.
        self.perception = nn.Linear(2 * d, d)
        # The scene summary added to every action token too: the plan's own line to the scene.
        self.scene_to_actions = nn.Linear(d, d)
        # Trajectories are learned as whitened residuals over a prior: the no-camera ridge
        # (ego past and route -> trajectory, fitted on the training clips, the very model
        # silog.eval.no_camera reports as the baseline), constant velocity while unfitted. What
        # the network adds is what the ego state and the route cannot say: what it sees and the
        # intent it names. ZCA whitening: the residuals' covariance is the identity, each
        # coordinate still belongs to its waypoint. Unit Gaussian noise then maps back to noise
        # with the covariance of real residuals, so what a few Euler steps leave undenoised is a
        # smooth deviation, not a zig-zag. The statistics and the per-intent prototypes come
        # from the training data and travel with the weights.
        flat = config.horizon * config.action_dim
        features = len(FEATURE_NAMES)
        self.register_buffer("prior_feature_mean", torch.zeros(features))
        self.register_buffer("prior_feature_scale", torch.ones(features))
        self.register_buffer("prior_weights", torch.zeros(features, flat))
        self.register_buffer("prior_bias", torch.zeros(flat))
        self.register_buffer("trajectory_mean", torch.zeros(config.horizon, config.action_dim))
        self.register_buffer("trajectory_whiten", torch.eye(flat))
        self.register_buffer("trajectory_color", torch.eye(flat))
        self.register_buffer("prototypes", torch.zeros(k, config.horizon, config.action_dim))
        self._initialize()

    def _initialize(self) -> None:
        """GPT-style: N(0, 0.02) linear and embedding weights, zero biases, residual output
        projections scaled by 1/sqrt(2 n_layers) so the stream's scale does not grow with depth;
        the velocity head starts at zero (the first flow step is the mean trajectory)."""
        residual_std = 0.02 / math.sqrt(2 * self.config.n_layers)
        for name, module in self.named_modules():
            if name.startswith("vision."):
                continue  # the camera tokens start at unit scale, so the image is heard at once
            if isinstance(module, nn.Linear):
                is_residual_out = name.endswith(("attention.out", "ffn.2"))
                nn.init.normal_(module.weight, std=residual_std if is_residual_out else 0.02)
                if module.bias is not None:
                    nn.init.zeros_(module.bias)
            elif isinstance(module, nn.Embedding) and name != "intent_embedder.table":
                # The intent table keeps N(0, 1): it feeds an MLP, and classes must start
                # apart for CFG (and its distillation) to have a direction at all.
                nn.init.normal_(module.weight, std=0.02)
        nn.init.zeros_(self.scene_to_actions.weight)  # the plan starts as without the line
        nn.init.zeros_(self.velocity_out.weight)
        nn.init.zeros_(self.velocity_out.bias)

    # ----------------------------------------------------------------------------------------
    # trajectory normalisation

    def constant_velocity(self, past: torch.Tensor) -> torch.Tensor:
        velocity = past[:, -1, 2:4]
        steps = torch.arange(1, self.config.horizon + 1, device=past.device) * WAYPOINT_DT_S
        return velocity[:, None, :] * steps[None, :, None]

    def prior_trajectory(self, past: torch.Tensor, prior_features: torch.Tensor) -> torch.Tensor:
        """(B, T, D): constant velocity plus the fitted ridge's residual (zero until fitted)."""
        standardised = (prior_features - self.prior_feature_mean) / self.prior_feature_scale
        residual = standardised @ self.prior_weights + self.prior_bias
        return self.constant_velocity(past) + residual.view(
            -1, self.config.horizon, self.config.action_dim
        )

    def set_prior(self, ridge: ResidualRidge) -> None:
        for name, value in (
            ("prior_feature_mean", ridge.feature_mean),
            ("prior_feature_scale", ridge.feature_scale),
            ("prior_weights", ridge.weights),
            ("prior_bias", ridge.bias),
        ):
            getattr(self, name).copy_(torch.from_numpy(value))

    def normalize_trajectory(self, trajectory: torch.Tensor, prior: torch.Tensor) -> torch.Tensor:
        """Whitened residual of ``trajectory`` over ``prior`` (prior_trajectory of the clips)."""
        residual = trajectory - prior - self.trajectory_mean
        return (residual.flatten(1) @ self.trajectory_whiten.T).view_as(residual)

    def denormalize_trajectory(self, x0: torch.Tensor, prior: torch.Tensor) -> torch.Tensor:
        residual = (x0.flatten(1) @ self.trajectory_color.T).view_as(x0)
        return residual + self.trajectory_mean + prior

    def set_trajectory_statistics(self, residuals: torch.Tensor, floor_m: float) -> None:
        """Mean and ZCA whitening of residuals (N, T, D); every principal direction keeps a
        spread of at least ``floor_m`` so near-deterministic ones are not blown up."""
        flat = residuals.flatten(1).double()
        mean = flat.mean(dim=0)
        centred = flat - mean
        covariance = centred.T @ centred / max(len(flat) - 1, 1)
        values, vectors = torch.linalg.eigh(covariance)
        spread = values.clamp_min(floor_m**2).sqrt()
        self.trajectory_mean.copy_(mean.view_as(self.trajectory_mean))
        self.trajectory_color.copy_(vectors @ torch.diag(spread) @ vectors.T)
        self.trajectory_whiten.copy_(vectors @ torch.diag(1.0 / spread) @ vectors.T)

    # ----------------------------------------------------------------------------------------
    # token blocks

    def prefix_tokens(
        self, inputs: ClipInputs, bank: MemoryBank | None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The prefix's tokens, their validity, and the clip's perception vector."""
        batch = inputs.past.shape[0]
        device = inputs.past.device
        blocks = [self.prev_intent(inputs.prev_intent)[:, None] + self.memory_type]
        valid = [torch.ones(batch, 1, dtype=torch.bool, device=device)]
        if bank is not None:
            relative = relative_poses(bank.poses, inputs.pose)
            age = inputs.time_s[:, None] - bank.times
            blocks.append(bank.tokens + self.memory_type + self.ego_motion(relative, age))
            valid.append(bank.valid)
        vision = self.vision(inputs.images)
        past = self.past_tokens(inputs.past)
        question = (
            self.tokens(inputs.question) + self.question_position[:, : inputs.question.shape[1]]
        )
        blocks += [vision, past, question]
        valid += [
            torch.ones(vision.shape[:2], dtype=torch.bool, device=device),
            torch.ones(past.shape[:2], dtype=torch.bool, device=device),
            inputs.question_valid,
        ]
        seen = self.perceive(vision, past)
        return torch.cat(blocks, dim=1), torch.cat(valid, dim=1), seen

    def past_tokens(self, past: torch.Tensor) -> torch.Tensor:
        return self.past_in(past / PAST_SCALE.to(past.device)) + self.past_step

    def perceive(self, vision: torch.Tensor, past: torch.Tensor) -> torch.Tensor:
        """(B, d) perception vector from camera tokens and past-state tokens."""
        return self.perception(torch.cat([vision.max(dim=1).values, past.mean(dim=1)], dim=-1))

    def text_tokens(self, ids: torch.Tensor, scene: torch.Tensor, start: int = 0) -> torch.Tensor:
        x = self.tokens(ids) + self.text_position[:, start : start + ids.shape[1]]
        if self.scene_to_text is not None:
            x = x + self.scene_to_text(scene)[:, None]
        return x

    def intent_bias(self, intent: torch.Tensor, distilled: bool = False) -> torch.Tensor:
        if not distilled:
            return self.intent_embedder(intent)
        if self.distilled_embedder is None:
            raise ValueError("this checkpoint has no distilled intent embedder; run silog distill")
        return self.distilled_embedder(intent)

    def action_tokens(
        self, x_t: torch.Tensor, t: torch.Tensor, bias: torch.Tensor, scene: torch.Tensor
    ) -> torch.Tensor:
        time = self.time_mlp(sinusoid(t, self.config.d_model))
        waypoints = self.waypoint_in(x_t) + self.waypoint_index + time[:, None]
        bias = bias + self.scene_to_actions(scene)
        return torch.cat([time[:, None], waypoints], dim=1) + bias[:, None]

    def action_visibility(
        self,
        prefix_valid: torch.Tensor,
        text_valid: torch.Tensor,
        from_intent: torch.Tensor,
        from_plan: torch.Tensor,
    ) -> torch.Tensor:
        mode = self.config.fm_cot_visibility
        if mode == "full":
            text_visible = text_valid
        elif mode == "no_intent_span":
            text_visible = text_valid & ~from_intent
        elif mode == "no_plan":
            text_visible = text_valid & ~from_intent & ~from_plan
        else:
            text_visible = torch.zeros_like(text_valid)
        return torch.cat([prefix_valid, text_visible], dim=1)

    def compress(self, hidden: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        return self.compressor(hidden, valid)

    # ----------------------------------------------------------------------------------------
    # training: one joint pass

    def forward_joint(
        self,
        inputs: ClipInputs,
        text: TextInputs,
        x_t: torch.Tensor,
        t: torch.Tensor,
        intent: torch.Tensor,
        bank: MemoryBank | None = None,
    ) -> JointOutputs:
        prefix, prefix_valid, seen = self.prefix_tokens(inputs, bank)
        p = prefix.shape[1]
        prefix_mask = prefix_valid[:, None, :].expand(-1, p, -1) | torch.eye(
            p, dtype=torch.bool, device=prefix.device
        )
        # The prefix never reads text or actions, so it runs alone first and its summary can
        # condition the text; the cached inference path does the same (encode_prefix).
        prefix_hidden, cache = self.backbone(prefix, prefix_mask)
        scene = scene_summary(prefix_hidden, prefix_valid) + seen
        texts = self.text_tokens(text.ids, scene)
        bias = self.intent_bias(intent)
        actions = self.action_tokens(x_t, t, bias, scene)
        n = texts.shape[1]
        eye = torch.eye(n, dtype=torch.bool, device=texts.device)
        own = eye.cumsum(dim=0).bool()[None] & text.valid[:, None, :] | eye  # causal
        text_mask = torch.cat([prefix_valid[:, None, :].expand(-1, n, -1), own], dim=2)
        text_hidden, added = self.backbone(texts, text_mask, cache)
        visible = self.action_visibility(prefix_valid, text.valid, text.from_intent, text.from_plan)
        a = actions.shape[1]
        action_mask = torch.cat(
            [
                visible[:, None, :].expand(-1, a, -1),
                torch.ones(actions.shape[0], a, a, dtype=torch.bool, device=actions.device),
            ],
            dim=2,
        )
        action_hidden, _ = self.backbone(actions, action_mask, cache.extend(added))
        logits = self.text_head(text_hidden)
        velocity, denoised = self.denoised_velocity(action_hidden, x_t, t, bias)
        context_valid = torch.cat([prefix_valid, text.valid], dim=1)
        memory = self.compress(torch.cat([prefix_hidden, text_hidden], dim=1), context_valid)
        return JointOutputs(logits, velocity, denoised, memory, self.scene_intent_head(seen))

    # ----------------------------------------------------------------------------------------
    # inference: prefix once, text token by token, action block against the cache

    def encode_prefix(self, inputs: ClipInputs, bank: MemoryBank | None = None) -> PrefixState:
        prefix, valid, seen = self.prefix_tokens(inputs, bank)
        length = prefix.shape[1]
        mask = valid[:, None, :].expand(-1, length, -1) | torch.eye(
            length, dtype=torch.bool, device=valid.device
        )
        hidden, cache = self.backbone(prefix, mask)
        scene = scene_summary(hidden, valid) + seen
        return PrefixState(cache, valid, valid.clone(), hidden, scene, self.scene_intent_head(seen))

    def append_text(
        self,
        state: PrefixState,
        ids: torch.Tensor,
        start: int,
        from_intent: torch.Tensor,
        from_plan: torch.Tensor,
        valid: torch.Tensor | None = None,
    ) -> tuple[PrefixState, torch.Tensor]:
        """Feed text tokens ``ids`` (B, n) at positions start.. and return next-token logits.

        ``valid`` marks real tokens when rows are padded; padding follows the real tokens of a
        row, so only the keys it leaves behind need hiding."""
        valid = torch.ones_like(from_intent) if valid is None else valid
        x = self.text_tokens(ids, state.scene, start)
        n = x.shape[1]
        causal = torch.ones(n, n, dtype=torch.bool, device=x.device).tril()
        mask = torch.cat(
            [state.valid[:, None, :].expand(-1, n, -1), causal[None].expand(x.shape[0], -1, -1)],
            dim=2,
        )
        hidden, added = self.backbone(x, mask, state.cache)
        visible = self.action_visibility(state.action_visible, valid, from_intent, from_plan)
        new_state = PrefixState(
            state.cache.extend(added),
            torch.cat([state.valid, valid], dim=1),
            visible,
            torch.cat([state.hidden, hidden], dim=1),
            state.scene,
            state.scene_logits,
        )
        return new_state, self.text_head(hidden)

    def cached_velocity(
        self,
        state: PrefixState,
        rows: torch.Tensor | None,
        x_t: torch.Tensor,
        t: torch.Tensor,
        bias: torch.Tensor,
    ) -> torch.Tensor:
        """Velocity for action rows whose scene is ``rows[i]`` of the cached batch; ``rows``
        None when ``state`` already has one row per action row (see PrefixState.select, which
        samplers call once rather than at every Euler step)."""
        if rows is not None:
            state = state.select(rows)
        actions = self.action_tokens(x_t, t, bias, state.scene)
        n = actions.shape[1]
        mask = torch.cat(
            [
                state.action_visible[:, None, :].expand(-1, n, -1),
                torch.ones(x_t.shape[0], n, n, dtype=torch.bool, device=x_t.device),
            ],
            dim=2,
        )
        hidden, _ = self.backbone(actions, mask, state.cache)
        return self.denoised_velocity(hidden, x_t, t, bias)[0]

    def denoised_velocity(
        self, action_hidden: torch.Tensor, x_t: torch.Tensor, t: torch.Tensor, bias: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(velocity, x̂0) from the action block's hidden states (time token first)."""
        shape = (-1, self.config.horizon, self.config.action_dim)
        denoised = self.prototype_head(bias).view(shape) + self.velocity_out(action_hidden[:, 1:])
        # t >= TIME_FLOOR in training; samplers step at t = 1, 1 - 1/N, ..., never 0.
        velocity = (x_t - denoised) / t.clamp_min(TIME_FLOOR).view(-1, 1, 1)
        return velocity, denoised

    # ----------------------------------------------------------------------------------------

    def prototype_loss(self, intent: torch.Tensor) -> torch.Tensor:
        """Regress P e(k) onto the mean normalised trajectory of class k, and the unconditional
        row's onto the overall mean (zero, after normalisation)."""
        conditioned = intent < self.config.num_intents
        target = torch.zeros(len(intent), *self.prototypes.shape[1:], device=intent.device)
        target[conditioned] = self.prototypes[intent[conditioned]]
        predicted = self.prototype_head(self.intent_embedder(intent))
        return F.mse_loss(predicted, target.flatten(1))

    def parameter_count(self) -> int:
        return sum(p.numel() for p in self.parameters())


def scene_summary(prefix_hidden: torch.Tensor, prefix_valid: torch.Tensor) -> torch.Tensor:
    """(B, d): the mean of the valid prefix tokens' final hidden states."""
    weights = prefix_valid.unsqueeze(-1).to(prefix_hidden.dtype)
    return (prefix_hidden * weights).sum(dim=1) / weights.sum(dim=1).clamp_min(1.0)
