"""Small real artefacts for the hostile-input tests: a tiny planner checkpoint saved by the
real writer (no training: the tests are about reading it back), and a saved training state."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import torch

from silog.planner.checkpoint import save_checkpoint, save_train_state
from silog.planner.config import PRESETS, SamplingConfig, TrainConfig, to_json
from silog.planner.model import SIPlanner
from silog.planner.tokenizer import WordTokenizer


def tiny_checkpoint(
    directory: Path, *, max_text_tokens: int | None = None, denoise_steps: int | None = None
) -> Path:
    """An untrained tiny planner; ``max_text_tokens`` / ``denoise_steps`` shorten its planning
    (untrained, it never decodes <eos>) where a test only reads logs through it."""
    torch.manual_seed(0)
    tokenizer = WordTokenizer.train(["slow down for the pedestrian", "keep the lane"], min_freq=1)
    model = PRESETS["tiny"].model
    config = dataclasses.replace(
        model,
        vocab_size=tokenizer.vocab_size,
        max_text_tokens=max_text_tokens or model.max_text_tokens,
    )
    sampling = SamplingConfig()
    if denoise_steps is not None:
        sampling = dataclasses.replace(sampling, denoise_steps=denoise_steps)
    save_checkpoint(
        directory,
        SIPlanner(config),
        tokenizer,
        sampling,
        kind="teacher",
        stats={"epochs": 0},
        data_hash="0" * 64,
        train_config=to_json(TrainConfig()),
        preset="tiny",
    )
    return directory


def train_state(
    directory: Path,
) -> tuple[torch.optim.Optimizer, torch.optim.lr_scheduler.LRScheduler]:
    """An optimizer that took one step, its schedule, and their saved state in ``directory``."""
    model = torch.nn.Linear(3, 2)
    optimizer = torch.optim.AdamW(model.parameters(), lr=1e-3)
    scheduler = torch.optim.lr_scheduler.OneCycleLR(optimizer, max_lr=1e-3, total_steps=10)
    model(torch.ones(1, 3)).sum().backward()
    optimizer.step()
    scheduler.step()
    progress = {"epochs_done": 1, "history": [{"epoch": 0, "train": {}, "val": {}, "seconds": 1}]}
    save_train_state(directory, optimizer, scheduler, progress, {"numpy": None})
    return optimizer, scheduler
