"""Inference on a batch of clips: greedy CoT decoding against the KV cache, then the action head
with classifier-free guidance (conditional and unconditional rows batched in one pass), the
distilled single pass, or an intent sweep (K conditional rows and one shared unconditional row)."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from silog.planner.flow import euler_sample, guided_velocity
from silog.planner.model import PrefixState, SIPlanner
from silog.planner.tokenizer import WordTokenizer


@dataclass
class DecodedText:
    state: PrefixState  # the prefix cache extended by the decoded tokens
    ids: list[list[int]]  # per row, <bos> ... up to and including <eos> when reached
    text_valid: torch.Tensor  # (B, L)
    # (B,) the intent constraint overrode the model's own choice somewhere in the row (the span
    # opened for it, a name or a close forced): how often the model has not learned the form.
    constrained: torch.Tensor


@torch.no_grad()
def decode_text(
    model: SIPlanner,
    state: PrefixState,
    tokenizer: WordTokenizer,
    *,
    constrain_intent: bool = True,
    scene_intent_prior: float = 0.0,
) -> DecodedText:
    """Greedy decoding until every row has emitted <eos> or the text budget is spent.

    With ``constrain_intent`` the token after <intent> is restricted to the 20 intent names, the
    one after the name to </intent> and the one after that to <eos>, and a row that has not
    opened its span when only the span's four tokens still fit is made to open it, and <eos>
    waits for the span: every decoded chain of thought then ends in a well-formed span, as every
    training text does, and ``DecodedText.constrained`` says where that took overriding.
    Without it a row that never opens a span fails to parse, which the bridge reports.

    With ``scene_intent_prior`` w > 0 the intent name is chosen by the text's distribution over
    the 20 names times the scene-intent head's to the power w (a product of experts, in log
    space): the head reads only the cameras and the past states, so it carries what the clip
    shows where the text, conditioned on its own previous words and the previous intent, may
    carry on from the clip before.
    """
    batch = state.valid.shape[0]
    device = state.valid.device
    limit = model.config.max_text_tokens
    rows: list[list[int]] = [[tokenizer.bos_id] for _ in range(batch)]
    finished = torch.zeros(batch, dtype=torch.bool, device=device)
    current = torch.full((batch, 1), tokenizer.bos_id, dtype=torch.long, device=device)
    from_intent = torch.zeros(batch, 1, dtype=torch.bool, device=device)
    from_plan = torch.zeros(batch, 1, dtype=torch.bool, device=device)
    names = torch.tensor(tokenizer.intent_token_ids, device=device)
    open_id = torch.tensor([tokenizer.intent_open_id], device=device)
    close_id = torch.tensor([tokenizer.intent_close_id], device=device)
    eos_id = torch.tensor([tokenizer.eos_id], device=device)
    text_valid = [torch.ones(batch, dtype=torch.bool, device=device)]
    constrained = torch.zeros(batch, dtype=torch.bool, device=device)
    for position in range(limit - 1):
        state, logits = model.append_text(state, current, position, from_intent, from_plan)
        logits = logits[:, -1]
        if scene_intent_prior > 0:
            naming = current[:, 0] == open_id
            if bool(naming.any()):
                prior = scene_intent_prior * torch.log_softmax(state.scene_logits, dim=-1)
                logits[:, names] += torch.where(naming[:, None], prior, torch.zeros_like(prior))
        free_choice = logits.argmax(dim=-1)
        if constrain_intent:
            after_open = current[:, 0] == open_id
            after_name = torch.isin(current[:, 0], names) & from_intent[:, 0]
            after_name &= ~_closed(rows, tokenizer.intent_close_id, device)
            after_close = current[:, 0] == close_id
            # This token is at index position + 1; the span and <eos> need four slots.
            out_of_room = ~from_intent[:, 0] & (position + 1 >= limit - 4)
            logits = _restrict(logits, after_open, names)
            logits = _restrict(logits, after_name, close_id)
            logits = _restrict(logits, after_close, eos_id)
            logits = _restrict(logits, out_of_room, open_id)
            closed = _closed(rows, tokenizer.intent_close_id, device)
            logits[~closed, tokenizer.eos_id] = float("-inf")
        next_ids = logits.argmax(dim=-1)
        constrained |= (next_ids != free_choice) & ~finished
        next_ids = torch.where(finished, torch.full_like(next_ids, tokenizer.pad_id), next_ids)
        for row in range(batch):
            if not finished[row]:
                rows[row].append(int(next_ids[row]))
        text_valid.append(~finished)
        from_intent = from_intent | (next_ids == tokenizer.intent_open_id)[:, None]
        from_plan = from_plan | (next_ids == tokenizer.plan_tag_id)[:, None]
        finished = finished | (next_ids == tokenizer.eos_id)
        current = next_ids[:, None]
        if bool(finished.all()):
            break
    # The last token was decoded but never fed back; feed it so the cache and the compressor
    # see the whole text, exactly as the joint training pass does.
    state, _ = model.append_text(state, current, len(text_valid) - 1, from_intent, from_plan)
    valid = torch.stack(text_valid, dim=1)
    # Rows that finished early fed padding afterwards: hide those keys from everything.
    prefix_length = state.valid.shape[1] - valid.shape[1]
    state = PrefixState(
        state.cache,
        torch.cat([state.valid[:, :prefix_length], valid], dim=1),
        torch.cat(
            [
                state.action_visible[:, :prefix_length],
                state.action_visible[:, prefix_length:] & valid,
            ],
            dim=1,
        ),
        state.hidden,
        state.scene,
        state.scene_logits,
    )
    return DecodedText(state, rows, valid, constrained)


def _closed(rows: list[list[int]], close_id: int, device: torch.device) -> torch.Tensor:
    return torch.tensor([close_id in row for row in rows], dtype=torch.bool, device=device)


def _restrict(logits: torch.Tensor, rows: torch.Tensor, allowed: torch.Tensor) -> torch.Tensor:
    if not bool(rows.any()):
        return logits
    banned = torch.full_like(logits, float("-inf"))
    banned[:, allowed] = 0.0
    return torch.where(rows[:, None], logits + banned, logits)


@torch.no_grad()
def sample_actions(
    model: SIPlanner,
    state: PrefixState,
    intent: torch.Tensor,
    noise: torch.Tensor,
    *,
    guidance_scale: float,
    steps: int,
    distilled: bool = False,
) -> torch.Tensor:
    """Normalised trajectories x0 (B, T, D) for intents ``intent`` (B,) from ``noise``."""
    scenes = torch.arange(intent.shape[0], device=intent.device)
    if distilled:
        bias = model.intent_bias(intent, distilled=True)

        def velocity(x: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
            return model.cached_velocity(state, None, x, t, bias)

        return euler_sample(velocity, noise, steps)

    uncond = torch.full_like(intent, model.config.uncond_index)
    both_rows = state.select(torch.cat([scenes, scenes]))
    bias = model.intent_bias(torch.cat([intent, uncond]))

    def guided(x: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        both = model.cached_velocity(both_rows, None, torch.cat([x, x]), torch.cat([t, t]), bias)
        cond, unc = both.chunk(2)
        return guided_velocity(cond, unc, guidance_scale)

    return euler_sample(guided, noise, steps)


@torch.no_grad()
def sample_sweep(
    model: SIPlanner,
    state: PrefixState,
    noise: torch.Tensor,
    *,
    guidance_scale: float,
    steps: int,
    distilled: bool = False,
) -> torch.Tensor:
    """One trajectory per intent and scene, (B, K, T, D), all from the scene's same noise.

    At the first step every intent starts from the same noise, so the unconditional velocity is
    computed once per scene (K + 1 rows); after it the paths diverge and each needs its own.
    """
    batch = noise.shape[0]
    k = model.config.num_intents
    device = noise.device
    intents = torch.arange(k, device=device).repeat(batch)
    scenes = torch.arange(batch, device=device).repeat_interleave(k)
    x = noise.repeat_interleave(k, dim=0)
    per_intent = state.select(scenes)
    if distilled:
        bias = model.intent_bias(intents, distilled=True)

        def velocity(xs: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
            return model.cached_velocity(per_intent, None, xs, t, bias)

        return euler_sample(velocity, x, steps).view(batch, k, *noise.shape[1:])

    uncond = torch.full_like(intents, model.config.uncond_index)
    cond_bias = model.intent_bias(intents)
    uncond_bias = model.intent_bias(uncond)
    dt = -1.0 / steps
    first = state.select(torch.cat([scenes, torch.arange(batch, device=device)]))
    later = state.select(torch.cat([scenes, scenes]))
    for step in range(steps):
        t = torch.full((x.shape[0],), 1.0 - step / steps, device=device)
        if step == 0:
            both = model.cached_velocity(
                first,
                None,
                torch.cat([x, noise]),
                torch.cat([t, t[:batch]]),
                torch.cat([cond_bias, uncond_bias[:batch]]),
            )
            cond, unc = both[: batch * k], both[batch * k :].repeat_interleave(k, dim=0)
        else:
            both = model.cached_velocity(
                later,
                None,
                torch.cat([x, x]),
                torch.cat([t, t]),
                torch.cat([cond_bias, uncond_bias]),
            )
            cond, unc = both.chunk(2)
        x = x + dt * guided_velocity(cond, unc, guidance_scale)
    return x.view(batch, k, *noise.shape[1:])
