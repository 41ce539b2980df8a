"""The vision pre-stage: the camera CNN learns to see before the joint training starts.

Trained jointly from scratch, the CNN's gradient is dominated by the text loss's (large and
noisy, through attention), and the few words that depend on a small cue ("red", "stalled")
never teach it to see the cue: the planner's chain of thought did not change when a
counterfactual partner's images were swapped in. Alone, the same CNN learns those cues in a
few hundred steps. So before the joint training, the CNN, the past-state embedding, the
perception vector and the scene-intent head learn the clips' labelled intents from the
cameras and the past states only, with an optimiser of their own; the joint training then
starts from an encoder whose features already tell the scenes apart.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
import torch
import torch.nn.functional as F

from silog.planner.batching import observation_window
from silog.planner.config import TrainConfig
from silog.planner.dataset import ClipArrays
from silog.planner.model import SIPlanner

PRESTAGE_LR = 1e-3
PRESTAGE_BATCH = 32


def pretrain_vision(
    model: SIPlanner,
    clips: ClipArrays,
    train: TrainConfig,
    device: torch.device,
    on_step: Callable[[int, int, float, float], None] | None = None,
) -> float:
    """Run ``train.vision_prestage_steps`` steps on the trusted intent labels of ``clips``;
    returns the last step's loss (nan when there was nothing to learn from). ``on_step`` gets
    (step, steps, loss, clips per second)."""
    steps = train.vision_prestage_steps
    labelled = np.flatnonzero((clips.intent >= 0) & ~clips.pseudo_label)
    if steps <= 0 or len(labelled) == 0:
        return float("nan")
    parameters = [
        *model.vision.parameters(),
        *model.past_in.parameters(),
        model.past_step,
        *model.perception.parameters(),
        *model.scene_intent_head.parameters(),
    ]
    optimizer = torch.optim.AdamW(parameters, lr=PRESTAGE_LR, weight_decay=0.0)
    rng = np.random.default_rng([train.seed, 0x5EE])
    frames = model.config.observation_frames
    loss = torch.zeros(())
    start = time.perf_counter()
    for step in range(steps):
        batch = rng.choice(labelled, PRESTAGE_BATCH)
        images = torch.from_numpy(observation_window(clips, batch, frames)).to(device)
        past = torch.from_numpy(clips.past[batch]).float().to(device)
        seen = model.perceive(model.vision(images), model.past_tokens(past))
        target = torch.from_numpy(clips.intent[batch]).to(device)
        loss = F.cross_entropy(model.scene_intent_head(seen), target)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        if on_step is not None:
            rate = (step + 1) * PRESTAGE_BATCH / max(time.perf_counter() - start, 1e-9)
            on_step(step + 1, steps, float(loss.detach()), rate)
    for parameter in parameters:
        parameter.grad = None
    return float(loss.detach())
