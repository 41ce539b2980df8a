"""Configuration of the SI planner: one dataclass for the model, one for training, and presets.

``tiny`` is for tests and CI (milliseconds per step), ``small`` the default that trains from
synthetic logs in minutes on a 2-core CPU, ``medium`` for the reported runs on a bigger machine.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from silog.logformat.taxonomy import INTENTS

# What the action block may read of the chain of thought: everything; all but the intent span;
# all but the Plan step (which spells the maneuver out, so the span alone is not the only leak);
# nothing.
COT_VISIBILITY = ("full", "no_intent_span", "no_plan", "none")


class ConfigError(ValueError):
    """A configuration that cannot describe a planner (unknown preset, bad field, mismatch)."""


@dataclass(frozen=True)
class ModelConfig:
    d_model: int = 128
    n_layers: int = 4
    n_heads: int = 4
    ffn_mult: int = 4
    # (height, width) of each front camera: WOD-E2E's 972 x 1079 portrait aspect, kept.
    image_size: tuple[int, int] = (88, 80)
    # Output widths of the strided stages of the camera CNN (each halves the resolution and
    # adds one residual 3x3 block); every cell of the last feature map is one token.
    vision_channels: tuple[int, ...] = (24, 48, 96, 128)
    cameras: int = 3  # front_left, front, front_right
    # The seed's past observation window: this clip's frames and those of the clips 0.5 s,
    # 1 s ... earlier, stacked as input channels of the CNN (early fusion keeps one frame's
    # token count while letting the features see motion: a pedestrian stepping out, a lead
    # closing in).
    observation_frames: int = 3
    past_steps: int = 16
    horizon: int = 20  # T: 4 Hz waypoints, 5 s
    action_dim: int = 2  # D: x, y
    num_intents: int = len(INTENTS)  # K; row K of the embedders is the unconditional slot
    intent_hidden: int = 128  # width of the intent embedder's table and MLP
    memory_tokens: int = 2  # M: tokens the compressor writes per clip
    memory_clips: int = 4  # FIFO bank capacity, in clips
    max_question_tokens: int = 24
    max_text_tokens: int = 192  # CoT or VQA answer, <bos> ... <eos> (synth CoTs reach ~170)
    vocab_size: int = 0  # set from the tokenizer
    # What the action block may read of the text: "no_intent_span" hides <INTENT>name</INTENT>
    # so the CFG embedder is the only intent channel (dropped rows are truly unconditional).
    fm_cot_visibility: str = "no_plan"
    # Add the prefix's summary to every text token's input (SIPlanner.scene_to_text).
    scene_to_text: bool = True

    @property
    def vision_grid(self) -> tuple[int, int]:
        """Tokens per camera: the feature map after len(vision_channels) stride-2 stages."""
        height, width = self.image_size
        for _ in self.vision_channels:
            height, width = (height + 1) // 2, (width + 1) // 2
        return height, width

    @property
    def uncond_index(self) -> int:
        return self.num_intents

    @property
    def bank_capacity(self) -> int:
        return self.memory_tokens * self.memory_clips

    def validate(self) -> None:
        if self.d_model % self.n_heads:
            raise ConfigError(f"d_model {self.d_model} is not a multiple of n_heads {self.n_heads}")
        if self.fm_cot_visibility not in COT_VISIBILITY:
            raise ConfigError(
                f"fm_cot_visibility must be one of {COT_VISIBILITY}, not {self.fm_cot_visibility!r}"
            )
        if self.vocab_size <= 0:
            raise ConfigError("vocab_size is unset; build the config from a tokenizer")
        if self.observation_frames < 1:
            raise ConfigError(f"observation_frames must be >= 1, not {self.observation_frames}")
        if not self.vision_channels or min(self.image_size) < 2 ** len(self.vision_channels):
            raise ConfigError(
                f"image_size {self.image_size} is too small for {len(self.vision_channels)} "
                "stride-2 vision stages"
            )


@dataclass(frozen=True)
class SamplingConfig:
    guidance_scale: float = 1.5  # w of classifier-free guidance
    denoise_steps: int = 2  # N Euler steps from t=1 to t=0
    # Scale of the starting noise. 0 starts every plan at the noise distribution's centre and
    # gives the field's most likely plan for the clip (held-out ADE@5s 1.69 m against 2.10 m
    # from unit noise, small preset); 1 samples the learned distribution (diverse plans).
    temperature: float = 0.0
    constrain_intent: bool = True  # after <intent>, only the 20 names may be decoded
    # Weight w of the scene-intent head in choosing the intent name: the text's distribution
    # over the names times the head's to the power w (planner/sampling.py decode_text); 0: the
    # text alone.
    scene_intent_prior: float = 1.0


@dataclass(frozen=True)
class TrainConfig:
    epochs: int = 10
    batch_size: int = 16  # streaming windows per step
    window_clips: int = 3  # consecutive clips per window; memory flows through them in order
    lr: float = 1e-4  # the seed's peak learning rate (OneCycle max)
    weight_decay: float = 0.1
    betas: tuple[float, float] = (0.9, 0.999)
    warmup_fraction: float = 0.05
    grad_clip: float = 1.0
    cfg_dropout: float = 0.15
    # Word dropout on the teacher-forced text: without it a small model learns the chain of
    # thought as a language model of itself and ignores the cameras and the past states.
    text_token_dropout: float = 0.3
    prev_intent_dropout: float = 0.15
    vqa_fraction: float = 2 / 3  # share of steps supervised with VQA (when the data has VQA)
    fm_weight: float = 1.0
    grad_norm_every: int = 10  # steps between per-loss gradient-norm measurements (0: never)
    proto_weight: float = 0.1
    # Weight of the auxiliary intent-from-the-scene loss (SIPlanner.scene_intent_head).
    scene_intent_weight: float = 1.0
    # Steps of the vision pre-stage before the joint training (planner/vision_prestage.py).
    vision_prestage_steps: int = 0
    val_fraction: float = 0.1
    val_decode_windows: int = 4  # held-out windows decoded after each epoch (CoT, intent, plan)
    seed: int = 0
    # The seed trains pseudo-labelled clips (here: rule labels the rules could not decide)
    # unconditionally; a data set labelled only by rules then has no intent to learn from.
    condition_on_pseudo_labels: bool = False


@dataclass(frozen=True)
class Preset:
    model: ModelConfig
    train: TrainConfig = field(default_factory=TrainConfig)


# From-scratch models this small learn too slowly at the seed's 1e-4 (it fine-tunes a pretrained
# 2B backbone); the presets raise the peak rate, --lr restores any value.
PRESETS: dict[str, Preset] = {
    "tiny": Preset(
        ModelConfig(
            d_model=64,
            n_layers=2,
            n_heads=4,
            image_size=(32, 28),
            vision_channels=(8, 16, 32),
            observation_frames=2,
            intent_hidden=64,
            memory_tokens=2,
            memory_clips=2,
        ),
        TrainConfig(epochs=2, batch_size=4, window_clips=2, lr=2e-3),
    ),
    # Sized to train on `silog synth wod --split training --sequences 160` in under 20 minutes
    # on 2 CPU cores; the CoT steps are three quarters so the decoded intent is learned first.
    "small": Preset(
        ModelConfig(),
        TrainConfig(epochs=12, batch_size=8, lr=2e-3, vqa_fraction=0.25, vision_prestage_steps=240),
    ),
    "medium": Preset(
        ModelConfig(
            d_model=192,
            n_layers=6,
            n_heads=6,
            image_size=(176, 160),
            vision_channels=(32, 64, 128, 192),
            intent_hidden=256,
            memory_tokens=4,
            memory_clips=4,
        ),
        TrainConfig(epochs=20, batch_size=16, lr=5e-4),
    ),
}


def preset(name: str) -> Preset:
    try:
        return PRESETS[name]
    except KeyError:
        raise ConfigError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)}") from None


def to_json(config: Any) -> dict[str, Any]:
    return dataclasses.asdict(config)


def from_json(cls: type, data: dict[str, Any]) -> Any:
    """Rebuild a config dataclass; unknown or missing fields are a clear error, not a default."""
    if not isinstance(data, dict):
        raise ConfigError(f"{cls.__name__}: expected an object, got {type(data).__name__}")
    names = {f.name: f for f in dataclasses.fields(cls)}
    unknown = set(data) - set(names)
    if unknown:
        raise ConfigError(f"{cls.__name__}: unknown fields {sorted(unknown)}")
    missing = set(names) - set(data)
    if missing:
        raise ConfigError(f"{cls.__name__}: missing fields {sorted(missing)}")
    values = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
    return cls(**values)


def default_device() -> str:
    import torch

    return "cuda" if torch.cuda.is_available() else "cpu"
