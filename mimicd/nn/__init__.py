"""Network backbones: the DiT denoiser and a plain MLP."""

from mimicd.nn.dit import DiT
from mimicd.nn.mlp import MLP

__all__ = ["MLP", "DiT"]
