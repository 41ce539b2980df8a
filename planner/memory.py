"""Temporal streaming: the compressed-clip FIFO bank and its SE(2) ego-motion encoding.

Each clip's compressor writes M tokens into a per-row FIFO bank together with the pose and
time of the clip that produced them. When the next clip reads the bank, every entry gets an
encoding of where that clip was relative to the current ego frame, so history stays
geometrically aligned as the car moves. The encoding of "here, now" is exactly zero, and empty
slots are masked out, so an empty bank is the memory-free model.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

POSITION_SCALE_M = 10.0
AGE_SCALE_S = 2.0


@dataclass(frozen=True)
class MemoryBank:
    tokens: torch.Tensor  # (B, C, d), oldest first
    poses: torch.Tensor  # (B, C, 3): x, y, yaw in the log's odom frame
    times: torch.Tensor  # (B, C) seconds
    valid: torch.Tensor  # (B, C) bool

    @classmethod
    def empty(cls, batch: int, capacity: int, d_model: int, device: torch.device) -> MemoryBank:
        return cls(
            torch.zeros(batch, capacity, d_model, device=device),
            torch.zeros(batch, capacity, 3, dtype=torch.float64, device=device),
            torch.zeros(batch, capacity, dtype=torch.float64, device=device),
            torch.zeros(batch, capacity, dtype=torch.bool, device=device),
        )

    @property
    def capacity(self) -> int:
        return self.tokens.shape[1]

    def push(
        self,
        tokens: torch.Tensor,
        pose: torch.Tensor,
        time_s: torch.Tensor,
        active: torch.Tensor | None = None,
    ) -> MemoryBank:
        """Append one clip's M tokens per row, evicting the oldest. Older entries are detached,
        so training backpropagates through one hop. Rows with ``active`` False keep their bank."""
        m = tokens.shape[1]
        new_tokens = torch.cat([self.tokens.detach()[:, m:], tokens], dim=1)
        new_poses = torch.cat([self.poses[:, m:], pose[:, None].expand(-1, m, -1)], dim=1)
        new_times = torch.cat([self.times[:, m:], time_s[:, None].expand(-1, m)], dim=1)
        new_valid = torch.cat(
            [self.valid[:, m:], torch.ones_like(self.valid[:, :m], dtype=torch.bool)], dim=1
        )
        if active is None:
            return MemoryBank(new_tokens, new_poses, new_times, new_valid)
        keep = ~active
        return MemoryBank(
            torch.where(keep[:, None, None], self.tokens.detach(), new_tokens),
            torch.where(keep[:, None, None], self.poses, new_poses),
            torch.where(keep[:, None], self.times, new_times),
            torch.where(keep[:, None], self.valid, new_valid),
        )


def relative_poses(entries: torch.Tensor, current: torch.Tensor) -> torch.Tensor:
    """Entry poses (B, C, 3) expressed in the current ego frame (B, 3): (dx, dy, dyaw)."""
    dx = entries[..., 0] - current[:, None, 0]
    dy = entries[..., 1] - current[:, None, 1]
    cos, sin = torch.cos(current[:, None, 2]), torch.sin(current[:, None, 2])
    local_x = cos * dx + sin * dy
    local_y = -sin * dx + cos * dy
    dyaw = torch.atan2(
        torch.sin(entries[..., 2] - current[:, None, 2]),
        torch.cos(entries[..., 2] - current[:, None, 2]),
    )
    return torch.stack([local_x, local_y, dyaw], dim=-1)


class EgoMotionEncoding(nn.Module):
    """[Fourier(dx, dy), sin dyaw, cos dyaw - 1, age] → bias-free MLP: zero at the identity."""

    def __init__(self, d_model: int, frequencies: int = 4) -> None:
        super().__init__()
        self.register_buffer(
            "freqs", 2.0 ** torch.arange(frequencies, dtype=torch.float32), persistent=False
        )
        features = 4 * frequencies + 3
        self.mlp = nn.Sequential(
            nn.Linear(features, d_model, bias=False),
            nn.SiLU(),
            nn.Linear(d_model, d_model, bias=False),
        )

    def forward(self, relative: torch.Tensor, age_s: torch.Tensor) -> torch.Tensor:
        xy = relative[..., :2].float() / POSITION_SCALE_M
        angles = xy[..., None] * self.freqs  # (..., 2, F)
        # sin(0) = 0 and cos(0) - 1 = 0 keep the identity pose at exactly zero.
        fourier = torch.cat([angles.sin(), angles.cos() - 1.0], dim=-1).flatten(-2)
        yaw = relative[..., 2].float()
        extra = torch.stack([yaw.sin(), yaw.cos() - 1.0, age_s.float() / AGE_SCALE_S], dim=-1)
        return self.mlp(torch.cat([fourier, extra], dim=-1))


class MemoryCompressor(nn.Module):
    """M learned queries cross-attend to a clip's final hidden states (prefix and text)."""

    def __init__(self, d_model: int, n_heads: int, tokens: int) -> None:
        super().__init__()
        self.queries = nn.Parameter(torch.randn(tokens, d_model) * 0.02)
        self.norm_q = nn.LayerNorm(d_model)
        self.norm_kv = nn.LayerNorm(d_model)
        self.attention = nn.MultiheadAttention(d_model, n_heads, batch_first=True)
        self.norm_ffn = nn.LayerNorm(d_model)
        self.ffn = nn.Sequential(
            nn.Linear(d_model, 2 * d_model), nn.GELU(), nn.Linear(2 * d_model, d_model)
        )

    def forward(self, hidden: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        queries = self.norm_q(self.queries).expand(hidden.shape[0], -1, -1)
        keys = self.norm_kv(hidden)
        out, _ = self.attention(queries, keys, keys, key_padding_mask=~valid, need_weights=False)
        out = out + self.queries
        return out + self.ffn(self.norm_ffn(out))
