"""Rectified flow as the SI paper uses it: t=1 is noise, t=0 is data, the net regresses ε - x0."""

from __future__ import annotations

from collections.abc import Callable

import torch

TIME_FLOOR = 1e-3  # keeps t away from 0, where the target carries no noise information


def sample_time(batch: int, generator: torch.Generator | None = None) -> torch.Tensor:
    """t ~ Beta(1.5, 1) on [TIME_FLOOR, 1]: biased toward the noisy end, as in the seed."""
    # Beta(a, 1) has the closed-form inverse CDF u^(1/a), which takes a generator.
    u = torch.rand(batch, generator=generator)
    return u.pow(1.0 / 1.5) * (1.0 - TIME_FLOOR) + TIME_FLOOR


def interpolate(x0: torch.Tensor, noise: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """x_t = t·ε + (1 - t)·x0, t broadcast over every axis but the batch."""
    t = t.view(-1, *([1] * (x0.dim() - 1)))
    return t * noise + (1.0 - t) * x0


def guided_velocity(cond: torch.Tensor, uncond: torch.Tensor, scale: float) -> torch.Tensor:
    """v = v_u + w (v_c - v_u); w = 1 is the conditional field, w = 0 the unconditional one."""
    return uncond + scale * (cond - uncond)


def euler_sample(
    velocity: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
    noise: torch.Tensor,
    steps: int,
) -> torch.Tensor:
    """Integrate from t=1 (the noise) to t=0 in ``steps`` uniform Euler steps."""
    x = noise
    dt = -1.0 / steps
    for i in range(steps):
        t = torch.full((x.shape[0],), 1.0 - i / steps, dtype=x.dtype, device=x.device)
        x = x + dt * velocity(x, t)
    return x
