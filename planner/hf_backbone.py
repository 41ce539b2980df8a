"""Pretrained vision-language backbones from Hugging Face ``transformers``, loaded from a folder.

``load_vlm(path)`` reads ``path/config.json``, picks the family from its ``model_type`` and loads
the model, its tokenizer and its image processor from the folder alone: nothing is ever
downloaded (``local_files_only`` and ``HF_HUB_OFFLINE`` for the call). What it returns exposes
what the SI heads need: the hidden size, the text embedding table, the language model run over
``inputs_embeds`` under a 4-D attention mask, the image features of a batch of camera images in
the language model's hidden size, and the SHA-256 of the folder's weight files (for the
checkpoint manifest). ``add_si_tokens`` adds the intent names and the ``<INTENT>`` tags to the
tokenizer as single tokens and resizes the embeddings.

``transformers`` is an optional dependency (``pip install silog[hf]``): it is imported only
when a model is loaded.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from silog.logformat.taxonomy import INTENTS
from silog.planner.config import ConfigError

INTENT_OPEN = "<INTENT>"
INTENT_CLOSE = "</INTENT>"
SI_TOKENS: tuple[str, ...] = (*INTENTS, INTENT_OPEN, INTENT_CLOSE)


@dataclass(frozen=True)
class Family:
    """How one family's parts are reached inside its ``...ForConditionalGeneration``."""

    model_type: str
    description: str
    vision: str  # "qwen": flattened patches + grid_thw; "idefics": (B, N, C, H, W) + pixel mask


FAMILIES: dict[str, Family] = {
    family.model_type: family
    for family in (
        Family("qwen3_vl", "Qwen3-VL (the seed's backbone)", "qwen"),
        Family("qwen2_5_vl", "Qwen2.5-VL", "qwen"),
        Family("smolvlm", "SmolVLM", "idefics"),
        Family("idefics3", "Idefics3", "idefics"),
    )
}


class HfBackboneError(ConfigError):
    """A folder that cannot be loaded as a supported vision-language backbone."""


def supported_families() -> str:
    return ", ".join(f"{name} ({family.description})" for name, family in FAMILIES.items())


@contextmanager
def _offline() -> Iterator[None]:
    """HF_HUB_OFFLINE=1 for the duration of a load, whatever the caller's environment says."""
    saved = {name: os.environ.get(name) for name in ("HF_HUB_OFFLINE", "TRANSFORMERS_OFFLINE")}
    os.environ["HF_HUB_OFFLINE"] = "1"
    os.environ["TRANSFORMERS_OFFLINE"] = "1"
    try:
        yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def weights_sha256(path: Path) -> str:
    """SHA-256 over the folder's ``*.safetensors`` files in name order (name and bytes of each),
    so renaming, editing, adding or removing a shard changes it."""
    files = sorted(path.glob("*.safetensors"))
    if not files:
        raise HfBackboneError(f"{path}: no *.safetensors weight files")
    digest = hashlib.sha256()
    for file in files:
        digest.update(file.name.encode() + b"\0")
        with file.open("rb") as stream:
            while chunk := stream.read(1 << 20):
                digest.update(chunk)
        digest.update(b"\0")
    return digest.hexdigest()


def read_family(path: Path) -> Family:
    """The family of the model in ``path`` from its ``config.json``; typed errors otherwise."""
    if not path.is_dir():
        raise HfBackboneError(
            f"{path}: no such model folder (a local folder with config.json and *.safetensors "
            f"is needed; nothing is downloaded). Supported families: {supported_families()}"
        )
    config_path = path / "config.json"
    try:
        config = json.loads(config_path.read_text())
    except FileNotFoundError:
        raise HfBackboneError(f"{config_path}: missing (not a Hugging Face model folder)") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise HfBackboneError(f"{config_path}: unreadable: {error}") from None
    model_type = config.get("model_type") if isinstance(config, dict) else None
    if not isinstance(model_type, str):
        raise HfBackboneError(f"{config_path}: model_type: missing")
    family = FAMILIES.get(model_type)
    if family is None:
        raise HfBackboneError(
            f"{config_path}: model_type: {model_type!r} is not supported; "
            f"supported families: {supported_families()}"
        )
    return family


@dataclass
class VisionFeatures:
    """Image features in the language model's hidden size: ``embeds`` (B, tokens, hidden).
    ``deepstack`` (Qwen3-VL only, else empty): per early LM layer, features (B, tokens, hidden)
    that the family adds to the hidden states at the image positions after that layer."""

    embeds: torch.Tensor
    deepstack: list[torch.Tensor] = field(default_factory=list)


@dataclass
class LoadedVlm:
    path: Path
    family: Family
    model: nn.Module  # the family's ...ForConditionalGeneration
    tokenizer: Any  # a transformers PreTrainedTokenizerBase
    image_processor: Any  # a transformers image processor
    weights_sha256: str

    @property
    def hidden_size(self) -> int:
        return int(self.model.config.get_text_config().hidden_size)

    @property
    def language_model(self) -> nn.Module:
        """The decoder stack (no LM head): takes ``inputs_embeds``, returns hidden states."""
        inner = self.model.model
        return inner.text_model if self.family.vision == "idefics" else inner.language_model

    @property
    def lm_head(self) -> nn.Module:
        return self.model.lm_head

    def input_embeddings(self) -> nn.Embedding:
        return self.model.get_input_embeddings()

    def run_language_model(
        self,
        inputs_embeds: torch.Tensor,
        attention_mask: torch.Tensor,
        position_ids: torch.Tensor | None = None,
        deepstack: tuple[torch.Tensor, list[torch.Tensor]] | None = None,
    ) -> torch.Tensor:
        """Last hidden states (B, L, hidden) of the language model over ``inputs_embeds``
        (B, L, hidden) under ``attention_mask``: boolean (True: the query may read the key) or
        additive float, of shape (B, L, L) or (B, 1 or heads, L, L), used exactly as given (no
        causal mask is added). Every query must be allowed at least one key. ``position_ids``
        (B, L) default to 0..L-1. ``deepstack`` (Qwen3-VL): the image positions (B, L) and the
        per-layer features of those positions from ``image_features``."""
        mask = attention_mask[:, None] if attention_mask.dim() == 3 else attention_mask
        if mask.dim() != 4:
            raise ValueError(f"attention_mask must be 3-D or 4-D, got shape {tuple(mask.shape)}")
        if mask.dtype == torch.bool and self.model.config._attn_implementation != "sdpa":
            # The eager path adds the mask to the scores; SDPA takes booleans directly.
            additive = torch.zeros(mask.shape, dtype=inputs_embeds.dtype, device=mask.device)
            mask = additive.masked_fill(~mask, torch.finfo(inputs_embeds.dtype).min)
        kwargs: dict[str, Any] = {}
        if deepstack is not None:
            if self.family.model_type != "qwen3_vl":
                raise ValueError(f"{self.family.model_type} has no deepstack features")
            positions, layers = deepstack
            kwargs["visual_pos_masks"] = positions
            kwargs["deepstack_visual_embeds"] = [layer.flatten(0, 1) for layer in layers]
        output = self.language_model(
            inputs_embeds=inputs_embeds,
            attention_mask=mask,
            position_ids=position_ids,
            use_cache=False,
            **kwargs,
        )
        return output.last_hidden_state

    def image_features(self, images: np.ndarray | torch.Tensor) -> VisionFeatures:
        """Features of camera images (B, H, W, 3) uint8 RGB, all of one size, through the
        family's own image processor, vision tower and projector."""
        array = images.cpu().numpy() if isinstance(images, torch.Tensor) else np.asarray(images)
        if array.ndim != 4 or array.shape[-1] != 3 or array.dtype != np.uint8:
            raise ValueError(f"images must be (B, H, W, 3) uint8, got {array.shape} {array.dtype}")
        batch = array.shape[0]
        device = self.input_embeddings().weight.device
        inner = self.model.model
        if self.family.vision == "qwen":
            processed = self.image_processor(images=list(array), return_tensors="pt")
            output = inner.get_image_features(
                pixel_values=processed["pixel_values"].to(device),
                image_grid_thw=processed["image_grid_thw"].to(device),
            )
            embeds = torch.stack(list(output.pooler_output))
            deepstack = [
                torch.stack(list(layer)) for layer in getattr(output, "deepstack_features", [])
            ]
            return VisionFeatures(embeds, deepstack)
        # One image per sample, never split into tiles: the cameras are the planner's tiles.
        processed = self.image_processor(
            images=[[image] for image in array], do_image_splitting=False, return_tensors="pt"
        )
        mask = processed.get("pixel_attention_mask")
        output = inner.get_image_features(
            pixel_values=processed["pixel_values"].to(device),
            pixel_attention_mask=None if mask is None else mask.to(device),
        )
        pooled = output.pooler_output if hasattr(output, "pooler_output") else output
        embeds = torch.stack(list(pooled)) if isinstance(pooled, list | tuple) else pooled
        return VisionFeatures(embeds.reshape(batch, -1, embeds.shape[-1]))


def load_vlm(path: Path, dtype: torch.dtype | None = None) -> LoadedVlm:
    """The model, tokenizer and image processor in ``path``, never downloading anything."""
    path = Path(path)
    family = read_family(path)
    digest = weights_sha256(path)
    try:
        import transformers
    except ImportError:
        raise HfBackboneError(
            "a Hugging Face backbone needs transformers: pip install 'silog[hf]'"
        ) from None
    with _offline():
        try:
            model = transformers.AutoModelForImageTextToText.from_pretrained(
                path, local_files_only=True, dtype=dtype
            )
            tokenizer = transformers.AutoTokenizer.from_pretrained(path, local_files_only=True)
            image_processor = transformers.AutoImageProcessor.from_pretrained(
                path, local_files_only=True
            )
        except (OSError, ValueError) as error:
            raise HfBackboneError(f"{path}: cannot load {family.model_type}: {error}") from None
    return LoadedVlm(path, family, model, tokenizer, image_processor, digest)


def add_si_tokens(tokenizer: Any, model: nn.Module) -> int:
    """Add the 20 intent names, ``<INTENT>`` and ``</INTENT>`` as tokens of their own (those
    already present are kept) and grow the model's embeddings to cover them; returns how many
    were new."""
    from tokenizers import AddedToken

    # A name matches only as a whole word ("starting" never inside "restarting"); the tags'
    # angle brackets are not word characters, so "<INTENT>cruising</INTENT>" is three tokens.
    names = [AddedToken(name, single_word=True, normalized=False) for name in INTENTS]
    tags = [AddedToken(tag, normalized=False) for tag in (INTENT_OPEN, INTENT_CLOSE)]
    added = int(tokenizer.add_tokens([*names, *tags]))
    # Grow only: pretrained tables often have spare rows past the tokenizer (Qwen's 151,936
    # for ~151,665 tokens), and shrinking to len(tokenizer) would drop trained output rows.
    if len(tokenizer) > model.get_input_embeddings().weight.shape[0]:
        model.resize_token_embeddings(len(tokenizer))
    return added
