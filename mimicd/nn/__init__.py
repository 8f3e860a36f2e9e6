"""Denoiser backbones."""

from mimicd.nn.dit import DiT, DiTConfig

__all__ = ["DiT", "DiTConfig"]
