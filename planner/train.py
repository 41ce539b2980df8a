"""The training loop, separate from the model: streaming windows, AR + FM losses every step.

Each step takes ``batch_size`` windows of consecutive clips and runs them clip by clip, pushing
each clip's compressed memory into the bank the next clip reads (one hop of gradient). A step is
supervised either with the chain of thought or with VQA answers (mixed at the step level, as the
seed does); the flow-matching loss is on every step. Epoch boundaries are checkpoints: a killed
run resumes from the last finished epoch and, because every epoch's randomness is derived from
(seed, epoch), continues exactly as an uninterrupted run would.
"""

from __future__ import annotations

import contextlib
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
import torch.nn.functional as F

from silog.eval.no_camera import features, fit_residual_ridge
from silog.planner.batching import (
    COT_QUESTION,
    clip_inputs,
    inputs_to,
    previous_intents,
    text_ids,
    text_inputs,
    text_to,
)
from silog.planner.bridge import parse_intent
from silog.planner.checkpoint import (
    MANIFEST,
    CheckpointError,
    load_checkpoint,
    load_train_state,
    save_checkpoint,
    save_train_state,
)
from silog.planner.config import ModelConfig, SamplingConfig, TrainConfig, to_json
from silog.planner.dataset import ClipArrays, sequence_windows, split_by_log
from silog.planner.flow import interpolate, sample_time
from silog.planner.memory import MemoryBank
from silog.planner.model import ClipInputs, SIPlanner, TextInputs
from silog.planner.sampling import decode_text, sample_actions
from silog.planner.tokenizer import WordTokenizer
from silog.planner.vision_prestage import pretrain_vision

# Least spread of a whitened trajectory direction: keeps the near-deterministic ones (the
# first waypoints, zig-zags no trajectory has) from dominating the flow-matching loss.
SPREAD_FLOOR_M = 0.1


@dataclass
class StepReport:
    epoch: int
    step: int
    steps: int
    loss: float
    ar_loss: float
    fm_loss: float
    proto_loss: float
    scene_loss: float
    mode: str
    clips_per_s: float
    # Norm of each loss's own gradient over all parameters, as last measured (every
    # TrainConfig.grad_norm_every steps): shows whether one loss starves the others.
    grad_norms: dict[str, float] = field(default_factory=dict)


@dataclass
class EpochReport:
    epoch: int
    train: dict[str, float]
    val: dict[str, float]
    seconds: float


@dataclass
class TrainResult:
    checkpoint: Path
    sha256: str
    epochs: list[EpochReport] = field(default_factory=list)
    resumed_from_epoch: int = 0
    parameters: int = 0
    train_clips: int = 0
    val_clips: int = 0


@dataclass
class Distributed:
    rank: int = 0
    world: int = 1

    @property
    def main(self) -> bool:
        return self.rank == 0

    @classmethod
    def from_environment(cls) -> Distributed:
        """torchrun sets WORLD_SIZE/RANK; gloo on CPU, nccl on GPUs."""
        world = int(os.environ.get("WORLD_SIZE", "1"))
        if world <= 1:
            return cls()
        if not dist.is_initialized():
            backend = "nccl" if torch.cuda.is_available() else "gloo"
            dist.init_process_group(backend)
        return cls(dist.get_rank(), dist.get_world_size())

    def average_gradients(self, model: torch.nn.Module) -> None:
        if self.world == 1:
            return
        for parameter in model.parameters():
            if parameter.grad is not None:
                dist.all_reduce(parameter.grad)
                parameter.grad /= self.world

    def average(self, values: torch.Tensor) -> torch.Tensor:
        if self.world > 1:
            dist.all_reduce(values)
            values /= self.world
        return values


def mixed_precision(device: torch.device) -> contextlib.AbstractContextManager[object]:
    """bf16 autocast on GPUs; CPUs train in float32 (bf16 matmuls are slow there)."""
    if device.type == "cuda":
        return torch.autocast("cuda", dtype=torch.bfloat16)
    return contextlib.nullcontext()


def train_tokenizer(clips: ClipArrays) -> WordTokenizer:
    corpus = [COT_QUESTION, *clips.cot_texts]
    corpus += [text for pairs in clips.vqa for pair in pairs for text in pair]
    return WordTokenizer.train(corpus)


def trajectory_statistics(model: SIPlanner, clips: ClipArrays) -> None:
    """Fit the trajectory prior, then set the residual mean and whitening and the per-intent
    prototypes, all from the training clips."""
    rows = np.flatnonzero(clips.has_future)
    with torch.no_grad():
        past = torch.from_numpy(clips.past[rows]).float()
        future = torch.from_numpy(clips.future[rows]).float()
        raw = features(clips.past[rows], clips.route[rows])
        over_cv = (future - model.constant_velocity(past)).flatten(1).double().numpy()
        groups = np.asarray([str(clips.log_paths[i]) for i in clips.log_index[rows]])
        model.set_prior(fit_residual_ridge(raw, over_cv, groups))
        prior = model.prior_trajectory(past, torch.from_numpy(raw).float())
        residual = future - prior
        model.set_trajectory_statistics(residual, SPREAD_FLOOR_M)
        normalized = model.normalize_trajectory(future, prior)
        intents = torch.from_numpy(clips.intent[clips.has_future])
        trusted = torch.from_numpy(~clips.pseudo_label[clips.has_future]) & (intents >= 0)
        for k in range(model.config.num_intents):
            rows = trusted & (intents == k)
            if bool(rows.any()):
                model.prototypes[k] = normalized[rows].mean(dim=0)


def parameter_groups(model: SIPlanner, weight_decay: float) -> list[dict[str, Any]]:
    """No weight decay on norms, biases, embeddings and learned tokens (common practice)."""
    decay, no_decay = [], []
    for name, parameter in model.named_parameters():
        if not parameter.requires_grad:
            continue
        flat = parameter.dim() < 2 or "norm" in name or name.startswith(("tokens.", "prev_intent."))
        embedding_like = (
            name.endswith(
                (
                    "_position",
                    "past_step",
                    "memory_type",
                    "waypoint_index",
                    "camera",
                    "cell",
                    "queries",
                )
            )
            or ".table." in name
        )
        (no_decay if flat or embedding_like else decay).append(parameter)
    return [
        {"params": decay, "weight_decay": weight_decay},
        {"params": no_decay, "weight_decay": 0.0},
    ]


def backward_by_loss(model: SIPlanner, losses: dict[str, torch.Tensor]) -> dict[str, float]:
    """Accumulate the gradient of the sum of ``losses`` one loss at a time, and return each
    loss's own gradient norm. Costs one extra backward pass per extra loss, so the training
    loop measures only every few steps."""
    parameters = [p for p in model.parameters() if p.requires_grad]
    norms: dict[str, float] = {}
    names = [name for name, loss in losses.items() if loss.requires_grad]
    for position, name in enumerate(names):
        grads = torch.autograd.grad(
            losses[name], parameters, retain_graph=position < len(names) - 1, allow_unused=True
        )
        squared = torch.zeros(())
        for parameter, grad in zip(parameters, grads, strict=True):
            if grad is None:
                continue
            squared = squared + grad.detach().float().pow(2).sum().cpu()
            parameter.grad = grad if parameter.grad is None else parameter.grad + grad
        norms[name] = float(squared.sqrt())
    return norms


class StepBuilder:
    """Draws the per-step randomness (mode, VQA pair, dropouts) and builds the tensors."""

    def __init__(
        self,
        clips: ClipArrays,
        tokenizer: WordTokenizer,
        config: ModelConfig,
        train: TrainConfig,
    ) -> None:
        self.clips = clips
        self.tokenizer = tokenizer
        self.config = config
        self.train = train
        self.prev = previous_intents(clips, config.uncond_index)
        self.has_vqa = any(len(pairs) > 0 for pairs in clips.vqa)

    def mode(self, rng: np.random.Generator) -> str:
        if self.has_vqa and rng.random() < self.train.vqa_fraction:
            return "vqa"
        return "cot"

    def texts(
        self, indices: np.ndarray, mode: str, rng: np.random.Generator
    ) -> tuple[list[str], list[str]]:
        questions, answers = [], []
        for i in indices:
            pairs = self.clips.vqa[i]
            if mode == "vqa" and pairs:
                question, answer = pairs[int(rng.integers(len(pairs)))]
                questions.append(question)
                answers.append(answer)
            else:
                questions.append(COT_QUESTION)
                answers.append(self.clips.cot_texts[i])
        return questions, answers

    def conditioning(
        self, indices: np.ndarray, rng: np.random.Generator, *, dropout: bool = True
    ) -> tuple[np.ndarray, np.ndarray]:
        """(CFG intent, previous intent): K for pseudo labels, and with dropout to K."""
        k = self.config.uncond_index
        intent = self.clips.intent[indices].copy()
        untrusted = intent < 0
        if not self.train.condition_on_pseudo_labels:
            untrusted |= self.clips.pseudo_label[indices]
        intent[untrusted] = k
        prev = self.prev[indices].copy()
        if dropout:
            intent[rng.random(len(indices)) < self.train.cfg_dropout] = k
            prev[rng.random(len(indices)) < self.train.prev_intent_dropout] = k
        return intent, prev

    def trusted_intents(self, indices: np.ndarray) -> np.ndarray:
        """Labelled intents of clips, -1 where there is none or only a pseudo label."""
        intent = self.clips.intent[indices].copy()
        intent[self.clips.pseudo_label[indices]] = -1
        return intent

    def labelled(
        self, indices: np.ndarray, device: torch.device
    ) -> tuple[ClipInputs, TextInputs, np.ndarray]:
        """Inputs, the labelled chain of thought and the CFG intent of clips, no dropout."""
        intent, prev = self.conditioning(indices, np.random.default_rng(0), dropout=False)
        inputs = clip_inputs(self.clips, indices, self.tokenizer, self.config, prev)
        limit = self.config.max_text_tokens
        text = text_inputs(
            self.tokenizer,
            [text_ids(self.tokenizer, self.clips.cot_texts[i], limit) for i in indices],
        )
        return inputs_to(inputs, device), text_to(text, device), intent


def scene_intent_loss(
    logits: torch.Tensor, labels: np.ndarray, active: torch.Tensor
) -> torch.Tensor:
    """Cross-entropy of the scene-intent head over active rows with a trusted label."""
    target = torch.from_numpy(labels).to(logits.device)
    rows = active & (target >= 0)
    if not bool(rows.any()):
        return logits.sum() * 0.0
    return F.cross_entropy(logits[rows], target[rows])


def drop_text_tokens(
    text: TextInputs, rate: float, tokenizer: WordTokenizer, rng: np.random.Generator
) -> TextInputs:
    """The text as the model is fed it in training: each token after <bos> replaced by <unk>
    with probability ``rate`` (word dropout). The targets stay the true tokens, so a model that
    only continues its own text cannot predict what follows a dropped word and has to read the
    scene and the past states instead; the visibility masks keep the original structure."""
    drop = torch.from_numpy(rng.random(tuple(text.ids.shape)) < rate).to(text.ids.device)
    drop[:, 0] = False
    ids = torch.where(drop & text.valid, torch.full_like(text.ids, tokenizer.unk_id), text.ids)
    return TextInputs(ids, text.valid, text.from_intent, text.from_plan)


def window_batches(
    windows: Sequence[np.ndarray], batch_size: int, rng: np.random.Generator, ddp: Distributed
) -> list[list[np.ndarray]]:
    """This rank's batches of one epoch; every rank gets the same number of steps."""
    order = rng.permutation(len(windows))
    per_step = batch_size * ddp.world
    steps = max(1, math.ceil(len(windows) / per_step))
    padded = np.resize(order, steps * per_step)  # wraps around so the last step is full
    return [
        [windows[j] for j in padded[s * per_step + ddp.rank : (s + 1) * per_step : ddp.world]]
        for s in range(steps)
    ]


def run_windows(
    model: SIPlanner,
    builder: StepBuilder,
    batch: list[np.ndarray],
    mode: str,
    rng: np.random.Generator,
    device: torch.device,
    *,
    dropout: bool,
    generator: torch.Generator | None = None,
) -> dict[str, torch.Tensor]:
    """Losses of a batch of windows run clip by clip with the memory bank carried along."""
    config = model.config
    length = max(len(w) for w in batch)
    bank = MemoryBank.empty(len(batch), config.bank_capacity, config.d_model, device)
    totals = {
        "ar": torch.zeros((), device=device),
        "fm": torch.zeros((), device=device),
        "proto": torch.zeros((), device=device),
        "scene": torch.zeros((), device=device),
    }
    for c in range(length):
        active_rows = np.array([len(w) > c for w in batch])
        indices = np.array([w[min(c, len(w) - 1)] for w in batch])
        questions, answers = builder.texts(indices, mode, rng)
        intent, prev = builder.conditioning(indices, rng, dropout=dropout)
        inputs = inputs_to(
            clip_inputs(builder.clips, indices, builder.tokenizer, config, prev, questions), device
        )
        text = text_to(
            text_inputs(
                builder.tokenizer,
                [text_ids(builder.tokenizer, a, config.max_text_tokens) for a in answers],
            ),
            device,
        )
        fed = text
        if dropout and builder.train.text_token_dropout > 0:
            fed = drop_text_tokens(text, builder.train.text_token_dropout, builder.tokenizer, rng)
        future = torch.from_numpy(builder.clips.future[indices]).float().to(device)
        prior = model.prior_trajectory(inputs.past, inputs.prior_features)
        x0 = model.normalize_trajectory(future, prior)
        noise = torch.randn(x0.shape, generator=generator).to(device)
        t = sample_time(len(batch), generator).to(device)
        intent_t = torch.from_numpy(intent).to(device)
        outputs = model.forward_joint(inputs, fed, interpolate(x0, noise, t), t, intent_t, bank)
        active = torch.from_numpy(active_rows).to(device)
        target_valid = text.valid[:, 1:] & active[:, None]
        ce = F.cross_entropy(
            outputs.logits[:, :-1].flatten(0, 1), text.ids[:, 1:].flatten(), reduction="none"
        ).view(target_valid.shape)
        totals["ar"] = totals["ar"] + (ce * target_valid).sum() / target_valid.sum().clamp_min(1)
        # Regressing x̂0 is the velocity loss weighted by t² (v - v* = (x0 - x̂0) / t): it keeps
        # nearly clean inputs, where the velocity is least determined, from dominating.
        fm = (outputs.denoised - x0).pow(2).mean(dim=(1, 2))
        totals["fm"] = totals["fm"] + (fm * active).sum() / active.sum().clamp_min(1)
        totals["proto"] = totals["proto"] + model.prototype_loss(intent_t[active])
        totals["scene"] = totals["scene"] + scene_intent_loss(
            outputs.scene_logits, builder.trusted_intents(indices), active
        )
        bank = bank.push(outputs.memory, inputs.pose, inputs.time_s, active)
    return {k: v / length for k, v in totals.items()}


@torch.no_grad()
def validate(
    model: SIPlanner,
    builder: StepBuilder,
    windows: Sequence[np.ndarray],
    sampling: SamplingConfig,
    device: torch.device,
    seed: int,
    batch_size: int,
    decode_windows: int,
) -> dict[str, float]:
    """Held-out figures after an epoch.

    ``decoded_*``: what the planner does on its own on the first ``decode_windows`` windows
    (greedy CoT, the intent parsed from it, CFG plan), streaming as inference does.
    ``oracle_*``: the plan given the *labelled* CoT and intent, an upper bound that no
    deployed planner reaches, reported apart and named so. Losses are teacher-forced.
    """
    if not windows:
        return {}
    model.eval()
    rng = np.random.default_rng(seed)
    generator = torch.Generator().manual_seed(seed)
    sums: dict[str, float] = {"ar": 0.0, "fm": 0.0}
    batches = 0
    for start in range(0, len(windows), batch_size):
        batch = list(windows[start : start + batch_size])
        losses = run_windows(
            model, builder, batch, "cot", rng, device, dropout=False, generator=generator
        )
        sums["ar"] += float(losses["ar"])
        sums["fm"] += float(losses["fm"])
        batches += 1
    decoded = {"ade5": 0.0, "intent_correct": 0.0, "labelled": 0.0, "clips": 0.0}
    oracle_ade5 = 0.0
    for window in windows[:decode_windows]:
        figures = _window_figures(model, builder, window, sampling, device, generator)
        for key in decoded:
            decoded[key] += figures[key]
        oracle_ade5 += figures["oracle_ade5"]
    model.train()
    clips = max(decoded["clips"], 1.0)
    report = {"ar_loss": sums["ar"] / batches, "fm_loss": sums["fm"] / batches}
    if decode_windows:
        report.update(
            {
                "decoded_ade5": decoded["ade5"] / clips,
                "decoded_intent_accuracy": decoded["intent_correct"]
                / max(decoded["labelled"], 1.0),
                "oracle_ade5_given_labels": oracle_ade5 / clips,
            }
        )
    return report


def _window_figures(
    model: SIPlanner,
    builder: StepBuilder,
    window: np.ndarray,
    sampling: SamplingConfig,
    device: torch.device,
    generator: torch.Generator,
) -> dict[str, float]:
    """Summed over one window, streaming on the decoded text: ADE@5s of the decoded plan,
    decoded-intent hits; and ADE@5s given the labelled text and intent (the oracle)."""
    config = model.config
    bank = MemoryBank.empty(1, config.bank_capacity, config.d_model, device)
    sums = {"ade5": 0.0, "intent_correct": 0.0, "labelled": 0.0, "clips": 0.0, "oracle_ade5": 0.0}
    prev = np.array([config.uncond_index])
    for index in window:
        indices = np.array([index])
        inputs = inputs_to(
            clip_inputs(builder.clips, indices, builder.tokenizer, config, prev), device
        )
        state = model.encode_prefix(inputs, bank)
        noise = torch.randn((1, config.horizon, config.action_dim), generator=generator)
        noise = (sampling.temperature * noise).to(device)
        truth = torch.from_numpy(builder.clips.future[index]).float()

        decoded = decode_text(
            model, state, builder.tokenizer, scene_intent_prior=sampling.scene_intent_prior
        )
        parse = parse_intent(builder.tokenizer.decode(decoded.ids[0]))
        x0 = sample_actions(
            model,
            decoded.state,
            torch.tensor([parse.index], device=device),
            noise,
            guidance_scale=sampling.guidance_scale,
            steps=sampling.denoise_steps,
        )
        prior = model.prior_trajectory(inputs.past, inputs.prior_features)
        plan = model.denormalize_trajectory(x0, prior)[0].cpu()
        sums["ade5"] += float((plan - truth).norm(dim=-1).mean())
        label = int(builder.clips.intent[index])
        if label >= 0 and not builder.clips.pseudo_label[index]:
            sums["labelled"] += 1
            sums["intent_correct"] += float(parse.ok and parse.index == label)
        sums["clips"] += 1

        _, text, intent = builder.labelled(indices, device)
        # The same prefix, extended by the labelled text instead of the decoded one.
        labelled, _ = model.append_text(
            state, text.ids, 0, text.from_intent, text.from_plan, text.valid
        )
        x0 = sample_actions(
            model,
            labelled,
            torch.from_numpy(intent).to(device),
            noise,
            guidance_scale=sampling.guidance_scale,
            steps=sampling.denoise_steps,
        )
        oracle = model.denormalize_trajectory(x0, prior)[0].cpu()
        sums["oracle_ade5"] += float((oracle - truth).norm(dim=-1).mean())

        bank = bank.push(
            model.compress(decoded.state.hidden, decoded.state.valid), inputs.pose, inputs.time_s
        )
        prev = np.array([parse.index if parse.ok else config.uncond_index])
    return sums


def build_model(
    model_config: ModelConfig, tokenizer: WordTokenizer, clips: ClipArrays, seed: int
) -> SIPlanner:
    torch.manual_seed(seed)
    model = SIPlanner(replace(model_config, vocab_size=tokenizer.vocab_size))
    trajectory_statistics(model, clips)
    return model


def train(
    clips: ClipArrays,
    out: Path,
    model_config: ModelConfig,
    train_config: TrainConfig,
    *,
    preset: str,
    sampling: SamplingConfig | None = None,
    device: str | torch.device = "cpu",
    on_step: Callable[[StepReport], None] | None = None,
    on_epoch: Callable[[EpochReport], None] | None = None,
    on_prestage: Callable[[int, int, float, float], None] | None = None,
    ddp: Distributed | None = None,
) -> TrainResult:
    ddp = ddp or Distributed()
    sampling = sampling or SamplingConfig()
    device = torch.device(device)
    out.mkdir(parents=True, exist_ok=True)
    train_idx, val_idx = split_by_log(clips, train_config.val_fraction, train_config.seed)
    train_clips, val_clips = clips.subset(train_idx), clips.subset(val_idx)
    if not bool(train_clips.has_future.any()):
        raise ValueError("no training clip has a logged future (test-split logs cannot train)")

    resumed = _resume_point(out, clips.data_hash)
    if resumed is not None:
        tokenizer = resumed.tokenizer
        model = resumed.model
        if to_json(model.config) != to_json(replace(model_config, vocab_size=tokenizer.vocab_size)):
            raise CheckpointError(
                f"{out}: holds a run with another model config; use a new --out or the same preset"
            )
    else:
        tokenizer = train_tokenizer(train_clips)
        model = build_model(model_config, tokenizer, train_clips, train_config.seed)
    model.to(device).train()
    if resumed is None:
        pretrain_vision(model, train_clips, train_config, device, on_prestage)

    builder = StepBuilder(train_clips, tokenizer, model.config, train_config)
    val_builder = StepBuilder(val_clips, tokenizer, model.config, train_config)
    windows = sequence_windows(train_clips, train_config.window_clips)
    val_windows = sequence_windows(val_clips, train_config.window_clips)
    steps_per_epoch = max(1, math.ceil(len(windows) / (train_config.batch_size * ddp.world)))
    total_steps = steps_per_epoch * train_config.epochs
    optimizer = torch.optim.AdamW(
        parameter_groups(model, train_config.weight_decay),
        lr=train_config.lr,
        betas=train_config.betas,
    )
    scheduler = torch.optim.lr_scheduler.OneCycleLR(
        optimizer,
        max_lr=train_config.lr,
        total_steps=total_steps,
        pct_start=train_config.warmup_fraction,
        anneal_strategy="cos",
        cycle_momentum=False,  # keep the configured betas throughout
    )
    start_epoch = 0
    history: list[EpochReport] = []
    if resumed is not None:
        restored = load_train_state(out, optimizer, scheduler)
        if restored is not None:
            progress, _ = restored
            start_epoch = int(progress["epochs_done"])
            history = [EpochReport(**e) for e in progress["history"]]
    sha = ""
    for epoch in range(start_epoch, train_config.epochs):
        started = time.perf_counter()
        rng = np.random.default_rng([train_config.seed, epoch])
        generator = torch.Generator().manual_seed(train_config.seed * 100_003 + epoch)
        sums = {"loss": 0.0, "ar": 0.0, "fm": 0.0, "proto": 0.0, "scene": 0.0}
        batches = window_batches(windows, train_config.batch_size, rng, ddp)
        grad_norms: dict[str, float] = {}
        for step, batch in enumerate(batches):
            step_started = time.perf_counter()
            mode = builder.mode(rng)
            with mixed_precision(device):
                losses = run_windows(
                    model, builder, batch, mode, rng, device, dropout=True, generator=generator
                )
            weights = {
                "ar": 1.0,
                "fm": train_config.fm_weight,
                "proto": train_config.proto_weight,
                "scene": train_config.scene_intent_weight,
            }
            weighted = {name: w * losses[name] for name, w in weights.items() if w}
            loss = torch.stack(list(weighted.values())).sum()
            optimizer.zero_grad(set_to_none=True)
            every = train_config.grad_norm_every
            if every and (epoch * len(batches) + step) % every == 0:
                grad_norms = backward_by_loss(model, weighted)
            else:
                loss.backward()
            ddp.average_gradients(model)
            torch.nn.utils.clip_grad_norm_(model.parameters(), train_config.grad_clip)
            optimizer.step()
            scheduler.step()
            logged = ddp.average(
                torch.stack(
                    [
                        loss.detach(),
                        losses["ar"].detach(),
                        losses["fm"].detach(),
                        losses["proto"].detach(),
                        losses["scene"].detach(),
                    ]
                ).cpu()
            )
            for key, value in zip(sums, logged.tolist(), strict=True):
                sums[key] += value
            if on_step is not None and ddp.main:
                clips_done = sum(len(w) for w in batch) * ddp.world
                on_step(
                    StepReport(
                        epoch + 1,
                        step + 1,
                        len(batches),
                        *logged.tolist(),
                        mode,
                        clips_done / max(time.perf_counter() - step_started, 1e-9),
                        grad_norms,
                    )
                )
        train_stats = {k: v / len(batches) for k, v in sums.items()}
        val_stats = (
            validate(
                model,
                val_builder,
                val_windows,
                sampling,
                device,
                train_config.seed,
                train_config.batch_size,
                train_config.val_decode_windows,
            )
            if ddp.main
            else {}
        )
        report = EpochReport(epoch + 1, train_stats, val_stats, time.perf_counter() - started)
        history.append(report)
        if ddp.main:
            sha = save_checkpoint(
                out,
                model,
                tokenizer,
                sampling,
                kind="teacher",
                stats={
                    "world_size": ddp.world,
                    "epochs": [vars(e) for e in history],
                    "train_clips": len(train_clips),
                    "val_clips": len(val_clips),
                    "train_logs": sorted(
                        {str(train_clips.log_paths[i]) for i in set(train_clips.log_index.tolist())}
                    ),
                    "val_logs": sorted(
                        {str(val_clips.log_paths[i]) for i in set(val_clips.log_index.tolist())}
                    ),
                },
                data_hash=clips.data_hash,
                train_config=to_json(train_config),
                preset=preset,
            )
            save_train_state(
                out,
                optimizer,
                scheduler,
                {"epochs_done": epoch + 1, "history": [vars(e) for e in history]},
                {},
            )
            if on_epoch is not None:
                on_epoch(report)
        if ddp.world > 1:
            dist.barrier()
    if not sha:
        sha = load_checkpoint(out).sha256 if (out / MANIFEST).is_file() else ""
    return TrainResult(
        out, sha, history, start_epoch, model.parameter_count(), len(train_clips), len(val_clips)
    )


def _resume_point(out: Path, data_hash: str) -> Any:
    if not (out / MANIFEST).is_file():
        return None
    checkpoint = load_checkpoint(out)
    if checkpoint.data_hash != data_hash:
        raise CheckpointError(
            f"{out}: holds a run trained on other data (data hash {checkpoint.data_hash[:12]}); "
            "use a new --out"
        )
    return checkpoint
