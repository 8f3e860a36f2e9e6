"""Dropout whose mask costs a quarter of a random draw per element.

``torch.nn.Dropout`` on the CPU draws one Bernoulli sample per element, which dominates the cost
of dropout on the DiT's MLP activations. :class:`Dropout` draws uniform 64-bit integers instead
and reads them as four 16-bit lanes, so one draw serves four elements (timings in
``benchmarks/README.md``). The keep probability is ``1 − p`` rounded to a multiple of 2⁻¹⁶
(|error| ≤ 8·10⁻⁶); kept values are scaled by ``1 / (1 − p)`` exactly as ``torch.nn.Dropout``.
Randomness comes from the global torch RNG.
"""

from __future__ import annotations

import torch
from torch import nn


def keep_mask(shape: torch.Size, p: float, device: torch.device) -> torch.Tensor:
    """A bool mask of ``shape`` with each element True with probability ≈ ``1 − p``."""
    n = shape.numel()
    words = torch.empty((n + 3) // 4, dtype=torch.int64, device=device)
    words.random_(-(2**63), 2**63 - 1)  # all 64 bits random
    lanes = words.view(torch.int16)[:n]  # 4 uniform int16 lanes per word
    threshold = -32768 + round(p * 65536)
    return (lanes >= threshold).view(shape)


class Dropout(nn.Module):
    """Drop-in for ``torch.nn.Dropout`` (same semantics) with a cheaper mask."""

    def __init__(self, p: float = 0.1):
        super().__init__()
        if not 0 <= p < 1:
            raise ValueError(f"dropout p must be in [0, 1), got {p}")
        self.p = p

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.training or self.p == 0:
            return x
        keep = keep_mask(x.shape, self.p, x.device)
        return torch.mul(x, keep).mul_(1 / (1 - self.p))  # bool promotes on the fly: no copy

    def extra_repr(self) -> str:
        return f"p={self.p}"
