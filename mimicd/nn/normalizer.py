"""Per-dim normalisation with the statistics held as buffers (so checkpoints carry them)."""

from __future__ import annotations

import torch
from torch import nn


class Normalizer(nn.Module):
    """``(x − mean) / std``; dims whose std is below ``eps`` (constant dims) pass through."""

    def __init__(self, mean: torch.Tensor, std: torch.Tensor, eps: float = 1e-6):
        super().__init__()
        std = torch.where(std < eps, torch.ones_like(std), std)
        self.register_buffer("mean", mean.detach().float().clone())
        self.register_buffer("std", std.detach().float().clone())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean) / self.std

    def unnormalize(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.std + self.mean
