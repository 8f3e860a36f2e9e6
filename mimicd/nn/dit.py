"""A 1-D DiT denoiser over an action chunk: one token per time step, adaLN-Zero conditioning.

The conditioning vector is the noise embedding (c_noise = ¼ ln σ through a 2-layer Mish MLP)
plus the observation embedding (:class:`ObservationEmbedding`: one token per observation
scalar, each a linear function of the whole observation, one self-attention layer, the tokens
flattened and projected to the model width), as in the official MIMIC-D denoiser. Each block is a
pre-LN transformer block whose LayerNorm shift/scale and residual gates come from the
conditioning vector (DiT's adaLN-Zero); all modulation layers and the output layer start at
zero, so the network outputs exactly 0 at initialisation (``initialize_weights``).

Paper size: width 256, 4 heads, depth 3, dropout 0.1 (about 3.9 M parameters for 2-D actions and
a 4-D observation).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from mimicd.config import DiTConfig
from mimicd.nn.dropout import Dropout


def modulate(x: torch.Tensor, shift: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    # x [..., H, W], shift/scale [..., W]: shift + x·(1 + scale) in one kernel
    return torch.addcmul(shift.unsqueeze(-2), x, 1 + scale.unsqueeze(-2))


class ObservationEmbedding(nn.Module):
    """The observation ``[B, Do]`` as ``Do`` tokens of one linear map of all of it, one
    self-attention layer (no residual, norm or dropout), flattened and projected: ``[B, W]``.

    No normalisation, dropout or pooling stands between an observation scalar and the
    conditioning vector.
    """

    def __init__(self, obs_dim: int, token_width: int, width: int):
        super().__init__()
        self.obs_dim, self.token_width = obs_dim, token_width
        self.embedding = nn.Linear(obs_dim, obs_dim * token_width)
        self.null = nn.Parameter(torch.empty(obs_dim, token_width))  # a dropped scalar's token
        heads = max(1, min(8, token_width // 16))
        while token_width % heads:
            heads -= 1
        self.attn = nn.MultiheadAttention(token_width, heads, batch_first=True)
        self.proj = nn.Linear(obs_dim * token_width, width)

    def forward(self, obs: torch.Tensor, keep: torch.Tensor | None = None) -> torch.Tensor:
        """``keep`` [B, Do]: scalars to keep. A dropped scalar's own token is replaced by the
        null token, as in the official code; the other tokens, each linear in the whole
        observation, still carry it (all dropped: the unconditional model)."""
        tokens = self.embedding(obs).unflatten(-1, (self.obs_dim, self.token_width))  # [B, Do, Wo]
        if keep is not None:  # condition dropout / the unconditional pass of guidance
            tokens = torch.where(keep.unsqueeze(-1), tokens, self.null)
        tokens = self.attn(tokens, tokens, tokens, need_weights=False)[0]  # [B, Do, Wo]
        return self.proj(tokens.flatten(1))  # [B, W]


class SelfAttention(nn.Module):
    """Multi-head self-attention with dropout on the attention weights (as torch's
    ``MultiheadAttention``), using :class:`~mimicd.nn.dropout.Dropout`'s cheaper masks and
    ``scaled_dot_product_attention`` when nothing is dropped."""

    def __init__(self, width: int, heads: int, dropout: float):
        super().__init__()
        self.heads = heads
        self.qkv = nn.Linear(width, 3 * width)
        self.proj = nn.Linear(width, width)
        self.attn_drop = Dropout(dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, h, w = x.shape
        qkv = self.qkv(x).view(b, h, 3, self.heads, w // self.heads).permute(2, 0, 3, 1, 4)
        q, k, v = qkv.unbind(0)  # [B, heads, H, W / heads]
        if self.training and self.attn_drop.p > 0:
            weights = (q @ k.transpose(-2, -1) * q.shape[-1] ** -0.5).softmax(-1)  # [B, h, H, H]
            out = self.attn_drop(weights) @ v
        else:
            out = F.scaled_dot_product_attention(q, k, v)
        return self.proj(out.transpose(1, 2).reshape(b, h, w))  # [B, H, W]


class DiTBlock(nn.Module):
    def __init__(self, width: int, heads: int, mlp_ratio: float, dropout: float):
        super().__init__()
        self.norm1 = nn.LayerNorm(width, elementwise_affine=False, eps=1e-6)
        self.attn = SelfAttention(width, heads, dropout)
        self.norm2 = nn.LayerNorm(width, elementwise_affine=False, eps=1e-6)
        hidden = int(width * mlp_ratio)
        self.mlp = nn.Sequential(
            nn.Linear(width, hidden),
            nn.GELU(),  # exact (erf) GELU: faster on the CPU than the tanh form
            Dropout(dropout),
            nn.Linear(hidden, width),
        )
        self.modulation = nn.Sequential(nn.SiLU(), nn.Linear(width, 6 * width))

    def forward(self, x: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        shift1, scale1, gate1, shift2, scale2, gate2 = self.modulation(c).chunk(6, dim=-1)  # [B, W]
        h = modulate(self.norm1(x), shift1, scale1)  # [B, H, W]
        x = x + gate1.unsqueeze(1) * self.attn(h)
        h = modulate(self.norm2(x), shift2, scale2)
        return x + gate2.unsqueeze(1) * self.mlp(h)  # [B, H, W]


class DiTDenoiser(nn.Module):
    """F(c_in·x, c_noise, o) of EDM: ``[B, H, D]``, ``[B]``, ``[B, Do]`` -> ``[B, H, D]``.

    Args:
        cfg: the network's size.
        action_dim: D, dims of one action; ``obs_dim``: Do; ``horizon``: H, steps in a chunk.
    """

    def __init__(self, cfg: DiTConfig, action_dim: int, obs_dim: int, horizon: int):
        super().__init__()
        for name, value in (("action_dim", action_dim), ("obs_dim", obs_dim), ("horizon", horizon)):
            if value < 1:
                raise ValueError(f"DiT {name} must be >= 1, got {value}")
        self.cfg = cfg
        w = cfg.width
        self.action_in = nn.Linear(action_dim, w)
        self.position = nn.Parameter(torch.zeros(1, horizon, w))
        self.noise_embed = nn.Sequential(nn.Linear(1, w), nn.Mish(), nn.Linear(w, w))
        self.obs_embed = ObservationEmbedding(obs_dim, cfg.obs_token_width, w)
        self.blocks = nn.ModuleList(
            DiTBlock(w, cfg.heads, cfg.mlp_ratio, cfg.dropout) for _ in range(cfg.depth)
        )
        self.norm_out = nn.LayerNorm(w, elementwise_affine=False, eps=1e-6)
        self.modulation_out = nn.Sequential(nn.SiLU(), nn.Linear(w, 2 * w))
        self.action_out = nn.Linear(w, action_dim)
        self.initialize_weights()

    def initialize_weights(self) -> None:
        """Every non-default initialisation of the model, in one place."""
        # Linear layers: Xavier-uniform weights, zero biases (as DiT).
        for m in self.modules():
            if isinstance(m, nn.Linear):
                nn.init.xavier_uniform_(m.weight)
                if m.bias is not None:
                    nn.init.zeros_(m.bias)
        # Positional embedding and observation tokens: small Gaussian.
        nn.init.normal_(self.position, std=0.02)
        nn.init.normal_(self.obs_embed.null, std=0.02)
        # adaLN-Zero: every block starts as the identity (zero shift, scale and gates) ...
        for block in self.blocks:
            nn.init.zeros_(block.modulation[-1].weight)
            nn.init.zeros_(block.modulation[-1].bias)
        # ... and the output is exactly 0, so D(x; σ) = c_skip·x at initialisation.
        nn.init.zeros_(self.modulation_out[-1].weight)
        nn.init.zeros_(self.modulation_out[-1].bias)
        nn.init.zeros_(self.action_out.weight)
        nn.init.zeros_(self.action_out.bias)

    def forward(
        self,
        x: torch.Tensor,
        c_noise: torch.Tensor,
        obs: torch.Tensor,
        obs_keep: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """``obs_keep`` ``[B, Do]`` (bool): observation scalars to keep; the others' tokens are
        replaced by a learned null token (condition dropout; all False = the unconditional
        model)."""
        return self.forward_embedded(x, c_noise, self.obs_embed(obs, obs_keep))

    def forward_embedded(
        self, x: torch.Tensor, c_noise: torch.Tensor, obs_embedding: torch.Tensor
    ) -> torch.Tensor:
        """:meth:`forward` with the observation already embedded (``[B, W]``, from
        ``obs_embed``): a sampler computes it once per plan instead of once per step."""
        h = self.action_in(x) + self.position  # [B, H, W]
        c = self.noise_embed(c_noise.view(-1, 1)) + obs_embedding  # [B, W]
        for block in self.blocks:
            h = block(h, c)  # [B, H, W]
        shift, scale = self.modulation_out(c).chunk(2, dim=-1)  # [B, W]
        return self.action_out(modulate(self.norm_out(h), shift, scale))  # [B, H, D]
