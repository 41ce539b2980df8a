"""CFG distillation: a single-pass intent embedder that reproduces the teacher's guided field.

Everything of the teacher is frozen. The student embedder is warm-started at the linear CFG
target and trained by velocity-level MSE against the teacher's guided velocity, at every Euler
step, on the teacher's own x_t path (so student and teacher stay aligned step by step). The
prefix (scene, memory, labelled CoT) is computed once per clip without gradient.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from silog.planner.checkpoint import Checkpoint, save_checkpoint
from silog.planner.config import TrainConfig, from_json
from silog.planner.dataset import ClipArrays, sequence_windows
from silog.planner.flow import guided_velocity
from silog.planner.intent_embedding import DistilledIntentEmbedder
from silog.planner.memory import MemoryBank
from silog.planner.model import PrefixState, SIPlanner
from silog.planner.sampling import sample_actions
from silog.planner.train import StepBuilder

LABELLED_INTENT_SHARE = 0.5  # the rest of the rows ask for a random intent, as sweeps do


@dataclass(frozen=True)
class DistillConfig:
    epochs: int = 3
    batch_size: int = 16  # windows per step
    window_clips: int = 3
    lr: float = 1e-3
    weight_decay: float = 0.0
    seed: int = 0


@dataclass
class DistillReport:
    epoch: int
    loss: float
    seconds: float


@dataclass
class DistillResult:
    checkpoint: Path
    sha256: str
    initial_loss: float
    epochs: list[DistillReport] = field(default_factory=list)
    student_vs_teacher_m: float = 0.0  # mean waypoint distance on held-out clips
    trainable_parameters: int = 0


def attach_student(model: SIPlanner, guidance_scale: float) -> DistilledIntentEmbedder:
    config = model.config
    student = DistilledIntentEmbedder(config.num_intents, config.intent_hidden, config.d_model)
    student.to(next(model.parameters()).device)
    student.warm_start(model.intent_embedder, guidance_scale)
    model.distilled_embedder = student
    return student


def teacher_path_loss(
    model: SIPlanner,
    state: PrefixState,
    intent: torch.Tensor,
    noise: torch.Tensor,
    guidance_scale: float,
    steps: int,
) -> torch.Tensor:
    """Mean over steps of ‖v_student - v_cfg‖² along the teacher's own Euler path."""
    batch = intent.shape[0]
    scenes = torch.arange(batch, device=intent.device)
    both_rows = state.select(torch.cat([scenes, scenes]))
    uncond = torch.full_like(intent, model.config.uncond_index)
    with torch.no_grad():
        teacher_bias = model.intent_bias(torch.cat([intent, uncond]))
    student_bias = model.intent_bias(intent, distilled=True)
    x = noise
    dt = -1.0 / steps
    loss = torch.zeros((), device=noise.device)
    for step in range(steps):
        t = torch.full((batch,), 1.0 - step / steps, device=noise.device)
        with torch.no_grad():
            both = model.cached_velocity(
                both_rows, None, torch.cat([x, x]), torch.cat([t, t]), teacher_bias
            )
            cond, unc = both.chunk(2)
            target = guided_velocity(cond, unc, guidance_scale)
        predicted = model.cached_velocity(state, None, x, t, student_bias)
        loss = loss + F.mse_loss(predicted, target)
        x = x + dt * target
    return loss / steps


def _prefix_states(
    model: SIPlanner,
    builder: StepBuilder,
    window: list[np.ndarray],
    device: torch.device,
) -> list[tuple[PrefixState, np.ndarray]]:
    """Per clip position, the frozen teacher's prefix (scene, bank, labelled text)."""
    config = model.config
    bank = MemoryBank.empty(len(window), config.bank_capacity, config.d_model, device)
    states = []
    length = max(len(w) for w in window)
    with torch.no_grad():
        for c in range(length):
            indices = np.array([w[min(c, len(w) - 1)] for w in window])
            active = torch.tensor([len(w) > c for w in window], device=device)
            inputs, text, _ = builder.labelled(indices, device)
            state = model.encode_prefix(inputs, bank)
            state, _ = model.append_text(
                state, text.ids, 0, text.from_intent, text.from_plan, text.valid
            )
            states.append((state, indices))
            bank = bank.push(
                model.compress(state.hidden, state.valid), inputs.pose, inputs.time_s, active
            )
    return states


def distill(
    teacher: Checkpoint,
    clips: ClipArrays,
    val_clips: ClipArrays,
    out: Path,
    config: DistillConfig,
    *,
    device: str | torch.device = "cpu",
    on_step: Callable[[int, int, int, float], None] | None = None,
) -> DistillResult:
    device = torch.device(device)
    model = teacher.model.to(device)
    for parameter in model.parameters():
        parameter.requires_grad_(False)
    w = teacher.sampling.guidance_scale
    steps = teacher.sampling.denoise_steps
    student = attach_student(model, w)
    model.eval()
    builder = StepBuilder(clips, teacher.tokenizer, model.config, _train_config(teacher))
    windows = sequence_windows(clips, config.window_clips)
    optimizer = torch.optim.AdamW(
        student.parameters(), lr=config.lr, weight_decay=config.weight_decay
    )
    steps_per_epoch = max(1, math.ceil(len(windows) / config.batch_size))
    scheduler = torch.optim.lr_scheduler.OneCycleLR(
        optimizer,
        max_lr=config.lr,
        total_steps=steps_per_epoch * config.epochs,
        pct_start=0.05,
        anneal_strategy="cos",
        cycle_momentum=False,
    )
    generator = torch.Generator().manual_seed(config.seed)
    reports: list[DistillReport] = []
    initial_loss = float("nan")
    for epoch in range(config.epochs):
        started = time.perf_counter()
        rng = np.random.default_rng([config.seed, epoch])
        order = rng.permutation(len(windows))
        total = 0.0
        for step in range(steps_per_epoch):
            batch = [
                windows[j] for j in order[step * config.batch_size : (step + 1) * config.batch_size]
            ]
            if not batch:
                continue
            loss = torch.zeros((), device=device)
            for state, indices in _prefix_states(model, builder, batch, device):
                intent = _distill_intents(clips, indices, rng, model.config.num_intents)
                noise = torch.randn(
                    (len(indices), model.config.horizon, model.config.action_dim),
                    generator=generator,
                ).to(device)
                loss = loss + teacher_path_loss(model, state, intent.to(device), noise, w, steps)
            loss = loss / max(len(w_) for w_ in batch)
            if math.isnan(initial_loss):
                initial_loss = float(loss.detach())
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            scheduler.step()
            value = float(loss.detach())
            total += value
            if on_step is not None:
                on_step(epoch + 1, step + 1, steps_per_epoch, value)
        reports.append(
            DistillReport(epoch + 1, total / steps_per_epoch, time.perf_counter() - started)
        )
    gap = student_teacher_gap(model, val_clips, teacher, device, config.seed)
    sha = save_checkpoint(
        out,
        model,
        teacher.tokenizer,
        teacher.sampling,
        kind="distilled",
        stats={
            **teacher.stats,
            "distillation": {
                "teacher_sha256": teacher.sha256,
                "initial_loss": initial_loss,
                "epochs": [vars(r) for r in reports],
                "student_vs_teacher_m": gap,
            },
        },
        data_hash=teacher.data_hash,
        train_config=teacher.train_config,
        preset=teacher.preset,
    )
    return DistillResult(
        out, sha, initial_loss, reports, gap, sum(p.numel() for p in student.parameters())
    )


def _train_config(teacher: Checkpoint) -> TrainConfig:
    return from_json(TrainConfig, teacher.train_config) if teacher.train_config else TrainConfig()


def _distill_intents(
    clips: ClipArrays, indices: np.ndarray, rng: np.random.Generator, k: int
) -> torch.Tensor:
    labelled = clips.intent[indices].copy()
    random = rng.integers(0, k, len(indices))
    use_random = (rng.random(len(indices)) >= LABELLED_INTENT_SHARE) | (labelled < 0)
    return torch.from_numpy(np.where(use_random, random, labelled).astype(np.int64))


@torch.no_grad()
def student_teacher_gap(
    model: SIPlanner,
    clips: ClipArrays,
    teacher: Checkpoint,
    device: torch.device,
    seed: int,
) -> float:
    """Mean waypoint distance (m) between student and CFG teacher plans from the same noise,
    for every intent, on ``clips`` (teacher-forced labelled CoT)."""
    if len(clips) == 0:
        return float("nan")
    builder = StepBuilder(clips, teacher.tokenizer, model.config, _train_config(teacher))
    generator = torch.Generator().manual_seed(seed)
    distances = []
    k = model.config.num_intents
    for state, indices in _prefix_states(
        model, builder, sequence_windows(clips, 3, require_future=False), device
    ):
        batch = len(indices)
        intents = torch.arange(k, device=device).repeat(batch)
        rows = torch.arange(batch, device=device).repeat_interleave(k)
        expanded = state.select(rows)
        noise = torch.randn(
            (batch * k, model.config.horizon, model.config.action_dim), generator=generator
        ).to(device)
        common = {
            "guidance_scale": teacher.sampling.guidance_scale,
            "steps": teacher.sampling.denoise_steps,
        }
        x_teacher = sample_actions(model, expanded, intents, noise, **common)
        x_student = sample_actions(model, expanded, intents, noise, distilled=True, **common)
        # Both plans share the clip's prior, which cancels in their difference.
        zero = torch.zeros_like(x_teacher)
        gap = model.denormalize_trajectory(x_teacher, zero) - model.denormalize_trajectory(
            x_student, zero
        )
        distances.append(gap.norm(dim=-1).mean().item())
    return float(np.mean(distances))
