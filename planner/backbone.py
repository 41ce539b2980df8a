"""The shared transformer: pre-norm layers whose attention can extend a key/value cache.

Training and inference both run a clip's prefix once, then its text, then the action block,
each against the cache of the blocks before it (inference feeds the text one token at a time).
Because earlier tokens never attend to later ones, both compute the same keys and values.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn


@dataclass
class KeyValueCache:
    keys: list[torch.Tensor]  # per layer (B, heads, S, head_dim)
    values: list[torch.Tensor]

    @property
    def length(self) -> int:
        return self.keys[0].shape[2]

    def select_rows(self, rows: torch.Tensor) -> KeyValueCache:
        """The cache of scene ``rows[i]`` for output row i (CFG and sweep rows share a scene)."""
        return KeyValueCache([k[rows] for k in self.keys], [v[rows] for v in self.values])

    def extend(self, other: KeyValueCache) -> KeyValueCache:
        return KeyValueCache(
            [torch.cat([a, b], dim=2) for a, b in zip(self.keys, other.keys, strict=True)],
            [torch.cat([a, b], dim=2) for a, b in zip(self.values, other.values, strict=True)],
        )


class SelfAttention(nn.Module):
    def __init__(self, d_model: int, n_heads: int) -> None:
        super().__init__()
        self.n_heads = n_heads
        self.qkv = nn.Linear(d_model, 3 * d_model)
        self.out = nn.Linear(d_model, d_model)

    def forward(
        self,
        x: torch.Tensor,
        mask: torch.Tensor,
        past: tuple[torch.Tensor, torch.Tensor] | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``mask`` (B, L, S) is True where query l may read key s; keys are the cached ones
        followed by this call's own tokens."""
        batch, length, width = x.shape
        q, k, v = (
            self.qkv(x).view(batch, length, 3, self.n_heads, -1).permute(2, 0, 3, 1, 4).unbind(0)
        )
        keys, values = (
            (k, v)
            if past is None
            else (torch.cat([past[0], k], dim=2), torch.cat([past[1], v], dim=2))
        )
        attended = F.scaled_dot_product_attention(q, keys, values, attn_mask=mask[:, None])
        return self.out(attended.transpose(1, 2).reshape(batch, length, width)), k, v


class TransformerLayer(nn.Module):
    def __init__(self, d_model: int, n_heads: int, ffn_mult: int) -> None:
        super().__init__()
        self.norm_attention = nn.LayerNorm(d_model)
        self.attention = SelfAttention(d_model, n_heads)
        self.norm_ffn = nn.LayerNorm(d_model)
        self.ffn = nn.Sequential(
            nn.Linear(d_model, ffn_mult * d_model),
            nn.GELU(),
            nn.Linear(ffn_mult * d_model, d_model),
        )

    def forward(
        self,
        x: torch.Tensor,
        mask: torch.Tensor,
        past: tuple[torch.Tensor, torch.Tensor] | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        attended, k, v = self.attention(self.norm_attention(x), mask, past)
        x = x + attended
        return x + self.ffn(self.norm_ffn(x)), k, v


class Backbone(nn.Module):
    def __init__(self, d_model: int, n_layers: int, n_heads: int, ffn_mult: int) -> None:
        super().__init__()
        self.layers = nn.ModuleList(
            TransformerLayer(d_model, n_heads, ffn_mult) for _ in range(n_layers)
        )
        self.final_norm = nn.LayerNorm(d_model)

    def forward(
        self, x: torch.Tensor, mask: torch.Tensor, cache: KeyValueCache | None = None
    ) -> tuple[torch.Tensor, KeyValueCache]:
        """Final normed hidden states of ``x`` and the keys/values ``x`` adds to the cache."""
        keys, values = [], []
        for index, layer in enumerate(self.layers):
            past = None if cache is None else (cache.keys[index], cache.values[index])
            x, k, v = layer(x, mask, past)
            keys.append(k)
            values.append(v)
        return self.final_norm(x), KeyValueCache(keys, values)
