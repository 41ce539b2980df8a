"""Tiny randomly initialised vision-language models of each family planner.hf_backbone loads,
built from a config in code and saved with a tokenizer and an image processor into a folder.

Nothing is downloaded: the tokenizer is a word-level one over a small vocabulary (the family's
special tokens first), and the image processor is built from its class with small sizes. Each
model has 2 text layers of hidden size 64 and a 2-layer vision tower of width 32.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import torch

HIDDEN = 64
VOCAB_WORDS = 60  # plain words w0..w59 after the special tokens

QWEN_SPECIALS = (
    "<unk>",
    "<pad>",
    "<|endoftext|>",
    "<|im_start|>",
    "<|im_end|>",
    "<|vision_start|>",
    "<|vision_end|>",
    "<|image_pad|>",
    "<|video_pad|>",
)
SMOLVLM_SPECIALS = (
    "<unk>",
    "<pad>",
    "<|endoftext|>",
    "<image>",
    "<fake_token_around_image>",
    "<global-img>",
    "<end_of_utterance>",
)
TEXT_VOCAB = 128  # the embedding table's rows: room beyond the words, as real models have


def _tokenizer(specials: tuple[str, ...]):  # -> PreTrainedTokenizerFast
    from tokenizers import Tokenizer, models, pre_tokenizers
    from transformers import PreTrainedTokenizerFast

    words = [*specials, *(f"w{i}" for i in range(VOCAB_WORDS))]
    backend = Tokenizer(models.WordLevel({w: i for i, w in enumerate(words)}, unk_token="<unk>"))
    backend.pre_tokenizer = pre_tokenizers.WhitespaceSplit()
    return PreTrainedTokenizerFast(
        tokenizer_object=backend,
        unk_token="<unk>",
        pad_token="<pad>",
        eos_token="<|endoftext|>",
        additional_special_tokens=list(specials[3:]),
    )


# Every family's language model: 2 layers of width HIDDEN.
TEXT_SIZES: dict[str, object] = {
    "vocab_size": TEXT_VOCAB,
    "hidden_size": HIDDEN,
    "intermediate_size": 128,
    "num_hidden_layers": 2,
    "num_attention_heads": 4,
    "num_key_value_heads": 2,
    "max_position_embeddings": 512,
}


def _qwen_text(**extra: object) -> dict[str, object]:
    return {
        **TEXT_SIZES,
        "rope_parameters": {
            "rope_type": "default",
            "rope_theta": 10000.0,
            "mrope_section": [2, 3, 3],
        },
        **extra,
    }


def _qwen_image_processor():  # -> Qwen2VLImageProcessorPil
    from transformers.models.qwen2_vl.image_processing_pil_qwen2_vl import (
        Qwen2VLImageProcessorPil,
    )

    # 8-pixel patches merged 2 x 2: a 32 x 32 image is 16 patches, 4 tokens.
    return Qwen2VLImageProcessorPil(
        patch_size=8,
        temporal_patch_size=2,
        merge_size=2,
        size={"shortest_edge": 16 * 16, "longest_edge": 64 * 64},
    )


def _qwen_ids(tokenizer) -> dict[str, int]:  # type: ignore[no-untyped-def]
    ids = tokenizer.convert_tokens_to_ids
    return {
        "image_token_id": ids("<|image_pad|>"),
        "video_token_id": ids("<|video_pad|>"),
        "vision_start_token_id": ids("<|vision_start|>"),
        "vision_end_token_id": ids("<|vision_end|>"),
    }


def _qwen_vision(**family: object) -> dict[str, object]:
    """The Qwen families' tiny vision tower (2 blocks, width 32, 8-pixel patches, 2x2 merge),
    with the family's own fields."""
    return {
        "depth": 2,
        "hidden_size": 32,
        "intermediate_size": 64,
        "num_heads": 2,
        "patch_size": 8,
        "spatial_merge_size": 2,
        "temporal_patch_size": 2,
        "out_hidden_size": HIDDEN,
        **family,
    }


def build_qwen3_vl(folder: Path, seed: int = 0) -> Path:
    from transformers import Qwen3VLConfig, Qwen3VLForConditionalGeneration

    tokenizer = _tokenizer(QWEN_SPECIALS)
    text = _qwen_text(head_dim=16)
    text["rope_parameters"]["mrope_interleaved"] = True  # type: ignore[index]
    config = Qwen3VLConfig(
        text_config=text,
        vision_config=_qwen_vision(num_position_embeddings=64, deepstack_visual_indexes=[1]),
        **_qwen_ids(tokenizer),
    )
    torch.manual_seed(seed)
    model = Qwen3VLForConditionalGeneration(config)
    return _save(folder, model, tokenizer, _qwen_image_processor())


def build_qwen2_5_vl(folder: Path, seed: int = 0) -> Path:
    from transformers import Qwen2_5_VLConfig, Qwen2_5_VLForConditionalGeneration

    tokenizer = _tokenizer(QWEN_SPECIALS)
    config = Qwen2_5_VLConfig(
        # Qwen2.5-VL's defaults name token ids past this vocabulary.
        text_config=_qwen_text(
            bos_token_id=None, eos_token_id=QWEN_SPECIALS.index("<|endoftext|>")
        ),
        vision_config=_qwen_vision(window_size=32, fullatt_block_indexes=[1]),
        **_qwen_ids(tokenizer),
    )
    torch.manual_seed(seed)
    model = Qwen2_5_VLForConditionalGeneration(config)
    return _save(folder, model, tokenizer, _qwen_image_processor())


def build_smolvlm(folder: Path, seed: int = 0) -> Path:
    return _build_idefics_like(folder, seed, "smolvlm")


def build_idefics3(folder: Path, seed: int = 0) -> Path:
    return _build_idefics_like(folder, seed, "idefics3")


def _build_idefics_like(folder: Path, seed: int, family: str) -> Path:
    """SmolVLM and Idefics3: one architecture (SigLIP tower, pixel shuffle, a Llama)."""
    if family == "smolvlm":
        from transformers import SmolVLMConfig as Config
        from transformers import SmolVLMForConditionalGeneration as Model
        from transformers.models.smolvlm.image_processing_pil_smolvlm import (
            SmolVLMImageProcessorPil as Processor,
        )
    else:
        from transformers import Idefics3Config as Config
        from transformers import Idefics3ForConditionalGeneration as Model
        from transformers.models.idefics3.image_processing_pil_idefics3 import (
            Idefics3ImageProcessorPil as Processor,
        )

    tokenizer = _tokenizer(SMOLVLM_SPECIALS)
    config = Config(
        vision_config={
            "hidden_size": 32,
            "intermediate_size": 64,
            "num_hidden_layers": 2,
            "num_attention_heads": 2,
            "image_size": 32,
            "patch_size": 8,
        },
        text_config={"model_type": "llama", **TEXT_SIZES},
        scale_factor=2,
        image_token_id=tokenizer.convert_tokens_to_ids("<image>"),
    )
    torch.manual_seed(seed)
    model = Model(config)
    # One 32 x 32 image, not split into tiles: 16 patches, pixel-shuffled 2 x 2 into 4 tokens.
    processor = Processor(
        do_image_splitting=False,
        size={"longest_edge": 32},
        max_image_size={"longest_edge": 32},
    )
    return _save(folder, model, tokenizer, processor)


BUILDERS: dict[str, Callable[[Path, int], Path]] = {
    "qwen3_vl": build_qwen3_vl,
    "qwen2_5_vl": build_qwen2_5_vl,
    "smolvlm": build_smolvlm,
    "idefics3": build_idefics3,
}


def _save(folder: Path, model, tokenizer, image_processor) -> Path:  # type: ignore[no-untyped-def]
    folder.mkdir(parents=True, exist_ok=True)
    model.save_pretrained(folder)
    tokenizer.save_pretrained(folder)
    image_processor.save_pretrained(folder)
    return folder
