"""Turning clips into model inputs: question and text token tensors, image and state tensors."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from silog.eval.no_camera import features
from silog.planner.config import ModelConfig
from silog.planner.dataset import ROUTES, ClipArrays
from silog.planner.model import ClipInputs, TextInputs
from silog.planner.tokenizer import WordTokenizer

# The question that asks for the 4-step chain of thought; VQA steps ask their own question.
COT_QUESTION = "Perceive the scene, predict the other road users, judge, then plan the drive."


def question_ids(tokenizer: WordTokenizer, route: str, question: str, limit: int) -> list[int]:
    return [tokenizer.route_token_id(route), *tokenizer.encode(question)][:limit]


def text_ids(tokenizer: WordTokenizer, text: str, limit: int) -> list[int]:
    """``<bos> text <eos>``, cut to ``limit`` tokens (a cut text keeps no <eos>)."""
    return ([tokenizer.bos_id, *tokenizer.encode(text), tokenizer.eos_id])[:limit]


def from_token_mask(ids: torch.Tensor, token_id: int) -> torch.Tensor:
    """True from each row's first ``token_id`` to its end."""
    return torch.cumsum((ids == token_id).long(), dim=1) > 0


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
    return TextInputs(
        ids,
        valid,
        from_token_mask(ids, tokenizer.intent_open_id) & valid,
        from_token_mask(ids, tokenizer.plan_tag_id) & valid,
    )


def observation_window(clips: ClipArrays, indices: np.ndarray, frames: int) -> np.ndarray:
    """uint8 (B, frames, cameras, H, W, 3): each clip's images, then its predecessors' (0.5 s,
    1 s ... earlier in the same log). Where the log has no earlier clip the oldest one found
    repeats, as it does for a streaming planner that has just started."""
    predecessor = clips.predecessors
    window = np.empty((len(indices), frames), dtype=np.int64)
    window[:, 0] = indices
    for f in range(1, frames):
        before = predecessor[window[:, f - 1]]
        window[:, f] = np.where(before >= 0, before, window[:, f - 1])
    return np.asarray(clips.images[window.reshape(-1)]).reshape(
        len(indices), frames, *clips.images.shape[1:]
    )


def clip_inputs(
    clips: ClipArrays,
    indices: np.ndarray,
    tokenizer: WordTokenizer,
    config: ModelConfig,
    prev_intent: np.ndarray,
    questions: Sequence[str] | None = None,
    images: np.ndarray | None = None,
) -> ClipInputs:
    """Inputs of clips ``indices``; ``questions`` default to the chain-of-thought question;
    ``images`` (B, frames, ...) default to each clip's observation window within ``clips``."""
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
        images=torch.from_numpy(
            np.ascontiguousarray(
                observation_window(clips, indices, config.observation_frames)
                if images is None
                else images
            )
        ),
        past=torch.from_numpy(np.ascontiguousarray(clips.past[indices], dtype=np.float32)),
        prior_features=torch.from_numpy(
            features(clips.past[indices], clips.route[indices]).astype(np.float32)
        ),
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
    before = clips.predecessors
    has = before >= 0
    trusted = np.zeros(len(clips), dtype=bool)
    trusted[has] = (clips.intent[before[has]] >= 0) & ~clips.pseudo_label[before[has]]
    prev[trusted] = clips.intent[before[trusted]]
    return prev
