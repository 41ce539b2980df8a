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


def tiny_checkpoint(directory: Path) -> Path:
    torch.manual_seed(0)
    tokenizer = WordTokenizer.train(["slow down for the pedestrian", "keep the lane"], min_freq=1)
    config = dataclasses.replace(PRESETS["tiny"].model, vocab_size=tokenizer.vocab_size)
    save_checkpoint(
        directory,
        SIPlanner(config),
        tokenizer,
        SamplingConfig(),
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
