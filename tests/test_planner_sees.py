"""The planner's plan follows what its cameras show.

Counterfactual pairs (silog synth wod) share ego history and route at their decision clips, so
only the images can tell their futures apart. A small planner trained on them, with the chain
of thought hidden from its action tokens and no intent given, must still plan each member
towards its own future, and showing it the partner's images must move the plan to the
partner's future. A planner whose action head does not read its cameras fails both.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from silog.planner.batching import clip_inputs, observation_window
from silog.planner.checkpoint import load_checkpoint
from silog.planner.config import ModelConfig, TrainConfig
from silog.planner.dataset import ClipArrays, load_clips
from silog.planner.sampling import sample_actions
from silog.planner.train import train

SILOG = str(Path(sys.executable).with_name("silog"))
MODEL = ModelConfig(
    d_model=64,
    n_layers=2,
    n_heads=4,
    vision_channels=(8, 16, 32, 32),
    intent_hidden=32,
    memory_tokens=2,
    memory_clips=2,
    max_text_tokens=16,
    fm_cot_visibility="none",  # the text cannot carry the cue to the action tokens
)
TRAIN = TrainConfig(
    epochs=200,
    batch_size=8,
    window_clips=1,
    lr=1e-3,
    vqa_fraction=1.0,
    cfg_dropout=1.0,  # every row unconditional: the intent cannot carry the cue either
    val_fraction=0.0,
    val_decode_windows=0,
    grad_norm_every=0,
    scene_intent_weight=0.0,  # nor the scene-intent head: only vision -> actions is left
)


def _silog(*args: str) -> None:
    subprocess.run([SILOG, *args], check=True, capture_output=True, timeout=300)


@pytest.fixture(scope="module")
def decision_clips(tmp_path_factory: pytest.TempPathFactory) -> ClipArrays:
    root = tmp_path_factory.mktemp("sees")
    wod = root / "wod"
    _silog(
        "synth", "wod", "--out", str(wod), "--split", "training", "--sequences", "4",
        "--frames", "40", "--seed", "11", "--counterfactual-share", "1",
    )  # fmt: skip
    _silog(
        "convert", "wod", str(wod), "--out", str(root / "logs"), "--annotator", "import",
        "--labels", str(wod / "training_silog_ground_truth.jsonl"),
    )  # fmt: skip
    clips = load_clips(sorted((root / "logs").glob("*.mcap")), root / "cache", MODEL.image_size)
    return clips.subset(clips.counterfactual_decision)


def _partners(clips: ClipArrays) -> np.ndarray:
    """For each decision clip, its partner: same group and moment, the other variant."""
    group = np.array(clips.counterfactual_group)
    variant = np.array(clips.counterfactual_variant)
    return np.array(
        [
            np.flatnonzero(
                (group == group[i])
                & (clips.clip_index == clips.clip_index[i])
                & (variant != variant[i])
            )[0]
            for i in range(len(clips))
        ]
    )


def _ade(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.linalg.norm(a - b, axis=-1).mean(axis=-1)


def test_the_plan_follows_the_counterfactual_cue(
    decision_clips: ClipArrays, tmp_path: Path
) -> None:
    clips = decision_clips
    assert len(clips) >= 8 and len(set(clips.counterfactual_group)) >= 2
    partner = _partners(clips)
    np.testing.assert_array_equal(clips.past, clips.past[partner])  # only the images differ

    torch.manual_seed(0)
    train(clips, tmp_path / "ckpt", MODEL, TRAIN, preset="custom")
    checkpoint = load_checkpoint(tmp_path / "ckpt")
    model = checkpoint.model.eval()
    uncond = model.config.uncond_index
    rows = np.arange(len(clips))
    own_images = observation_window(clips, rows, model.config.observation_frames)

    def plans(images: np.ndarray) -> np.ndarray:
        inputs = clip_inputs(
            clips, rows, checkpoint.tokenizer, model.config, np.full(len(rows), uncond),
            images=images,
        )  # fmt: skip
        with torch.no_grad():
            state = model.encode_prefix(inputs)
            x0 = sample_actions(
                model,
                state,
                torch.full((len(rows),), uncond),
                torch.zeros(len(rows), model.config.horizon, model.config.action_dim),
                guidance_scale=1.0,
                steps=2,
            )
            prior = model.prior_trajectory(inputs.past, inputs.prior_features)
            return model.denormalize_trajectory(x0, prior).numpy()

    future = clips.future
    own = plans(own_images)
    swapped = plans(own_images[partner])
    closer_to_own = _ade(own, future) < _ade(own, future[partner])
    follows_the_swap = _ade(swapped, future[partner]) < _ade(swapped, future)
    assert closer_to_own.mean() >= 0.75, closer_to_own
    assert follows_the_swap.mean() >= 0.75, follows_the_swap
    # The cue moves the plan by a good part of the distance between the two futures.
    assert _ade(own, own[partner]).mean() >= 0.3 * _ade(future, future[partner]).mean()
