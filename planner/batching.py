"""Turning clips into model inputs: question and text token tensors, image and state tensors."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from planner.config import ModelConfig
from planner.dataset import ROUTES, ClipArrays
from planner.model import ClipInputs, TextInputs
from planner.tokenizer import WordTokenizer

# The question that asks for the 4-step chain of thought; VQA steps ask their own question.
COT_QUESTION = "Perceive the scene, predict the other road users, judge, then plan the drive."


def question_ids(tokenizer: WordTokenizer, route: str, question: str, limit: int) -> list[int]:
    return [tokenizer.route_token_id(route), *tokenizer.encode(question)][:limit]


def text_ids(tokenizer: WordTokenizer, text: str, limit: int) -> list[int]:
    """``<bos> text <eos>``, cut to ``limit`` tokens (a cut text keeps no <eos>)."""
    return ([tokenizer.bos_id, *tokenizer.encode(text), tokenizer.eos_id])[:limit]


def from_intent_mask(tokenizer: WordTokenizer, ids: torch.Tensor) -> torch.Tensor:
    """True from each row's first <intent> token to its end."""
    return torch.cumsum((ids == tokenizer.intent_open_id).long(), dim=1) > 0


def pad_rows(rows: Sequence[Sequence[int]], pad: int) -> tuple[torch.Tensor, torch.Tensor]:
    width = max(1, max((len(r) for r in rows), default=1))
    ids = torch.full((len(rows), width), pad, dtype=torch.long)
    valid = torch.zeros((len(rows), width), dtype=torch.bool)
    for i, row in enumerate(rows):
        ids[i, : len(row)] = torch.tensor(row, dtype=torch.long)
        valid[i, : len(row)] = True
    return ids, valid


def text_inputs(tokenizer: WordTokenizer, rows: Sequence[Sequence[int]]) -> TextInputs:
    ids, valid = pad_rows(rows, tokenizer.pad_id)
    return TextInputs(ids, valid, from_intent_mask(tokenizer, ids) & valid)


def clip_inputs(
    clips: ClipArrays,
    indices: np.ndarray,
    tokenizer: WordTokenizer,
    config: ModelConfig,
    prev_intent: np.ndarray,
    questions: Sequence[str] | None = None,
) -> ClipInputs:
    """Inputs of clips ``indices``; ``questions`` default to the chain-of-thought question."""
    routes = [ROUTES[int(r)] for r in clips.route[indices]]
    asked = questions if questions is not None else [COT_QUESTION] * len(indices)
    q_ids, q_valid = pad_rows(
        [
            question_ids(tokenizer, route, question, config.max_question_tokens)
            for route, question in zip(routes, asked, strict=True)
        ],
        tokenizer.pad_id,
    )
    return ClipInputs(
        images=torch.from_numpy(np.ascontiguousarray(clips.images[indices])),
        past=torch.from_numpy(np.ascontiguousarray(clips.past[indices], dtype=np.float32)),
        question=q_ids,
        question_valid=q_valid,
        prev_intent=torch.from_numpy(np.asarray(prev_intent, dtype=np.int64)),
        pose=torch.from_numpy(np.ascontiguousarray(clips.pose[indices], dtype=np.float64)),
        time_s=torch.from_numpy(clips.time_ns[indices].astype(np.float64) * 1e-9),
    )


def inputs_to(inputs: ClipInputs, device: torch.device | str) -> ClipInputs:
    return ClipInputs(**{k: v.to(device) for k, v in vars(inputs).items()})


def text_to(text: TextInputs, device: torch.device | str) -> TextInputs:
    return TextInputs(**{k: v.to(device) for k, v in vars(text).items()})


def previous_intents(clips: ClipArrays, uncond: int) -> np.ndarray:
    """The trusted intent of each clip's predecessor in its log, ``uncond`` when there is none."""
    prev = np.full(len(clips), uncond, dtype=np.int64)
    for i in range(1, len(clips)):
        same_log = clips.log_index[i] == clips.log_index[i - 1]
        consecutive = clips.clip_index[i] == clips.clip_index[i - 1] + 1
        if same_log and consecutive and clips.intent[i - 1] >= 0 and not clips.pseudo_label[i - 1]:
            prev[i] = clips.intent[i - 1]
    return prev
