"""A plain MLP (the BC policies, MA-GAIL's generators and discriminator)."""

from __future__ import annotations

from torch import nn


class MLPNet(nn.Sequential):
    """``in_dim -> hidden... -> out_dim`` with Mish activations and optional dropout."""

    def __init__(self, in_dim: int, hidden: tuple[int, ...], out_dim: int, dropout: float = 0.0):
        layers: list[nn.Module] = []
        for width in hidden:
            layers += [nn.Linear(in_dim, width), nn.Mish()]
            if dropout:
                layers.append(nn.Dropout(dropout))
            in_dim = width
        layers.append(nn.Linear(in_dim, out_dim))
        super().__init__(*layers)
