"""Running a checkpoint over a log's clips in order, carrying the streaming memory.

For each clip: the prefix (scene, memory bank, previous intent) is encoded once, the chain of
thought is decoded greedily against the cache, the intent bridge parses its span, and the action
head samples the trajectory (CFG teacher: conditional and unconditional rows in one batched pass
per step; distilled: one row). The clip's compressed memory then enters the bank and its intent
becomes the next clip's previous intent.
"""

from __future__ import annotations

import hashlib
import time
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import torch

from silog.logformat.taxonomy import INTENT_INDEX, INTENTS
from silog.planner.batching import clip_inputs, inputs_to
from silog.planner.bridge import IntentParse, ParseStats, parse_intent
from silog.planner.checkpoint import Checkpoint
from silog.planner.dataset import ClipArrays
from silog.planner.memory import MemoryBank
from silog.planner.results import ClipPlan
from silog.planner.sampling import decode_text, sample_actions, sample_sweep


@dataclass(frozen=True)
class PlanSettings:
    guidance_scale: float
    denoise_steps: int
    temperature: float
    scene_intent_prior: float
    distilled: bool = False
    forced_intent: str | None = None
    sweep: bool = False
    seed: int = 0
    constrain_intent: bool = True

    @classmethod
    def from_checkpoint(cls, checkpoint: Checkpoint, **overrides: object) -> PlanSettings:
        values: dict[str, object] = {
            "guidance_scale": checkpoint.sampling.guidance_scale,
            "denoise_steps": checkpoint.sampling.denoise_steps,
            "temperature": checkpoint.sampling.temperature,
            "scene_intent_prior": checkpoint.sampling.scene_intent_prior,
            "constrain_intent": checkpoint.sampling.constrain_intent,
        }
        values.update({k: v for k, v in overrides.items() if v is not None})
        return cls(**values)  # type: ignore[arg-type]

    def check(self, checkpoint: Checkpoint) -> None:
        """ValueError when ``checkpoint`` cannot plan with these settings."""
        if self.distilled and not checkpoint.distilled:
            raise ValueError(f"{checkpoint.path}: not a distilled checkpoint (run silog distill)")
        if self.forced_intent is not None and self.forced_intent not in INTENT_INDEX:
            raise ValueError(f"unknown intent {self.forced_intent!r}")


def clip_noise(frame_name: str, seed: int, shape: tuple[int, ...]) -> torch.Tensor:
    """The clip's own noise: the same clip gets the same plan on every run and in any order."""
    digest = hashlib.sha256(f"{seed}:{frame_name}".encode()).digest()
    generator = torch.Generator().manual_seed(int.from_bytes(digest[:8], "little"))
    return torch.randn(shape, generator=generator)


class StreamingPlanner:
    """Plans one log's clips in order; ``reset`` before the next log."""

    def __init__(
        self, checkpoint: Checkpoint, settings: PlanSettings, device: str | torch.device = "cpu"
    ) -> None:
        settings.check(checkpoint)
        self.checkpoint = checkpoint
        self.settings = settings
        self.device = torch.device(device)
        self.model = checkpoint.model.to(self.device).eval()
        self.tokenizer = checkpoint.tokenizer
        self.parse_stats = ParseStats()
        self.reset()

    def reset(self) -> None:
        config = self.model.config
        self.bank = MemoryBank.empty(1, config.bank_capacity, config.d_model, self.device)
        self.prev_intent = config.uncond_index
        # (clip index, images) of the clips planned last: the next clips' observation window.
        self.history: deque[tuple[int, np.ndarray]] = deque(maxlen=config.observation_frames - 1)

    def observation_window(self, clips: ClipArrays, index: int) -> np.ndarray:
        """(1, frames, cameras, H, W, 3): clip ``index`` and the clips planned just before it,
        as long as their clip indices run consecutively (batching.observation_window's rule,
        so a log planned in order sees what training showed)."""
        clip_index = int(clips.clip_index[index])
        frames = [np.asarray(clips.images[index])]
        for earlier_index, images in reversed(self.history):
            if earlier_index != clip_index - len(frames):
                break
            frames.append(images)
        self.history.append((clip_index, frames[0]))
        frames += [frames[-1]] * (self.model.config.observation_frames - len(frames))
        return np.stack(frames)[None]

    @torch.no_grad()
    def plan_clip(self, clips: ClipArrays, index: int) -> ClipPlan:
        config = self.model.config
        indices = np.array([index])
        inputs = inputs_to(
            clip_inputs(
                clips,
                indices,
                self.tokenizer,
                config,
                np.array([self.prev_intent]),
                images=self.observation_window(clips, index),
            ),
            self.device,
        )
        started = time.perf_counter()
        state = self.model.encode_prefix(inputs, self.bank)
        decoded = decode_text(
            self.model,
            state,
            self.tokenizer,
            constrain_intent=self.settings.constrain_intent,
            scene_intent_prior=self.settings.scene_intent_prior,
        )
        text = self.tokenizer.decode(decoded.ids[0])
        parse: IntentParse = parse_intent(text)
        self.parse_stats.add(parse)
        cot_done = time.perf_counter()
        intent_index = (
            INTENT_INDEX[self.settings.forced_intent]
            if self.settings.forced_intent is not None
            else parse.index
        )
        frame_name = clips.frame_names[index]
        shape = (1, config.horizon, config.action_dim)
        noise = self.settings.temperature * clip_noise(frame_name, self.settings.seed, shape)
        x0 = sample_actions(
            self.model,
            decoded.state,
            torch.tensor([intent_index], device=self.device),
            noise.to(self.device),
            guidance_scale=self.settings.guidance_scale,
            steps=self.settings.denoise_steps,
            distilled=self.settings.distilled,
        )
        prior = self.model.prior_trajectory(inputs.past, inputs.prior_features)
        trajectory = self.model.denormalize_trajectory(x0, prior)[0]
        action_done = time.perf_counter()
        sweep = None
        if self.settings.sweep:
            sweep_x0 = sample_sweep(
                self.model,
                decoded.state,
                noise.to(self.device),
                guidance_scale=self.settings.guidance_scale,
                steps=self.settings.denoise_steps,
                distilled=self.settings.distilled,
            )[0]
            sweep = self.model.denormalize_trajectory(sweep_x0, prior).cpu().numpy()
        memory = self.model.compress(decoded.state.hidden, decoded.state.valid)
        self.bank = self.bank.push(memory, inputs.pose, inputs.time_s)
        # The next clip is conditioned on this clip's intent. After a parse failure that intent is
        # not known, so the unconditional row goes forward rather than the fallback class, which
        # the model never said.
        self.prev_intent = parse.index if parse.ok else config.uncond_index
        return ClipPlan(
            log_time_ns=int(clips.time_ns[index]),
            frame_name=frame_name,
            trajectory=trajectory.cpu().numpy().astype(np.float32),
            intent_index=intent_index,
            intent_name=INTENTS[intent_index],
            forced_intent=self.settings.forced_intent is not None,
            decoded_intent_index=parse.index,
            parse_ok=parse.ok,
            cot_text=text,
            cot_latency_ms=(cot_done - started) * 1e3,
            action_latency_ms=(action_done - cot_done) * 1e3,
            sweep=None if sweep is None else sweep.astype(np.float32),
            constrained=bool(decoded.constrained[0]),
        )

    def plan_log(self, clips: ClipArrays, log_index: int) -> Iterator[ClipPlan]:
        """Every clip of log ``log_index`` of ``clips``, in clip order, memory carried."""
        self.reset()
        rows = np.flatnonzero(clips.log_index == log_index)
        for index in rows[np.argsort(clips.clip_index[rows], kind="stable")]:
            yield self.plan_clip(clips, int(index))
