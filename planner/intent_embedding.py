"""The intent embedders: the CFG teacher's e(k) and the distilled single-pass student.

e(k) = MLP(table[k]) with K+1 rows, row K the unconditional slot; it is added as a bias to every
token of the action block, so conditional and unconditional passes differ only in this vector.
The student e_dist(k) = ē(k) + MLP(ē(k)) starts at ē(k) = w·e(k) - (w-1)·e(K), the CFG-effective
vector a linear backbone would consume, and its zero-initialised MLP learns the rest.
"""

from __future__ import annotations

import torch
from torch import nn


class IntentEmbedder(nn.Module):
    def __init__(self, num_intents: int, hidden: int, d_model: int) -> None:
        super().__init__()
        self.table = nn.Embedding(num_intents + 1, hidden)
        self.mlp = nn.Sequential(nn.Linear(hidden, hidden), nn.SiLU(), nn.Linear(hidden, d_model))

    def forward(self, index: torch.Tensor) -> torch.Tensor:
        return self.mlp(self.table(index))

    def all_rows(self) -> torch.Tensor:
        """e(0) ... e(K), shape (K+1, d)."""
        return self(torch.arange(self.table.num_embeddings, device=self.table.weight.device))


class DistilledIntentEmbedder(nn.Module):
    def __init__(self, num_intents: int, hidden: int, d_model: int) -> None:
        super().__init__()
        self.base = nn.Parameter(torch.zeros(num_intents, d_model))
        self.mlp = nn.Sequential(nn.Linear(d_model, hidden), nn.SiLU(), nn.Linear(hidden, d_model))
        nn.init.zeros_(self.mlp[-1].weight)
        nn.init.zeros_(self.mlp[-1].bias)

    @torch.no_grad()
    def warm_start(self, teacher: IntentEmbedder, guidance_scale: float) -> None:
        rows = teacher.all_rows()
        conditional, unconditional = rows[:-1], rows[-1:]
        self.base.copy_(guidance_scale * conditional - (guidance_scale - 1.0) * unconditional)

    def forward(self, index: torch.Tensor) -> torch.Tensor:
        base = self.base[index]
        return base + self.mlp(base)
