"""Network backbones: the DiT denoiser and a plain MLP."""

from mimicd.nn.dit import DiTDenoiser
from mimicd.nn.mlp import MLPNet

__all__ = ["DiTDenoiser", "MLPNet"]
