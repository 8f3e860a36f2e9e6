"""EDM (Karras et al. 2022) for action chunks: preconditioning, loss, σ schedule, samplers.

Symbols follow the paper (Table 1): the denoiser is

    D(x; σ) = c_skip(σ)·x + c_out(σ)·F(c_in(σ)·x, c_noise(σ), o)
    c_skip = σd² / (σ² + σd²)    c_out = σ·σd / √(σ² + σd²)
    c_in = 1 / √(σ² + σd²)       c_noise = ¼ ln σ

with σd = ``sigma_data`` (per agent in MIMIC-D). Training draws ln σ ~ N(P_mean, P_std²) and
weights the squared error by λ(σ) = (σ² + σd²) / (σ·σd)². Sampling integrates the
probability-flow ODE dx/dσ = (x − D(x; σ)) / σ over the Karras schedule with Euler steps (the
official MIMIC-D sampler) or Heun steps (EDM's Algorithm 1), the last step landing on σ = 0.

Every function is pure: ``net`` comes first, randomness through an explicit ``torch.Generator``.
``net(x, c_noise, obs)`` maps ``[B, H, D]``, ``[B]``, ``[B, Do]`` to ``[B, H, D]``.
"""

from __future__ import annotations

from collections.abc import Callable

import torch

Net = Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor]

# the official MIMIC-D settings (DESIGN.md §1)
SIGMA_MIN = 0.001
SIGMA_MAX = 50.0
RHO = 7.0
P_MEAN = -1.2
P_STD = 1.2


def preconditioning(sigma: torch.Tensor, sigma_data: float | torch.Tensor):
    """``(c_skip, c_out, c_in, c_noise)`` for noise levels ``sigma`` (any shape)."""
    sigma_data = torch.as_tensor(sigma_data, dtype=sigma.dtype, device=sigma.device)
    s2 = sigma**2 + sigma_data**2
    c_skip = sigma_data**2 / s2
    c_out = sigma * sigma_data / s2.sqrt()
    c_in = 1 / s2.sqrt()
    c_noise = sigma.log() / 4
    return c_skip, c_out, c_in, c_noise


def denoise(
    net: Net, x: torch.Tensor, sigma: torch.Tensor, obs: torch.Tensor, sigma_data
) -> torch.Tensor:
    """The preconditioned denoiser D(x; σ, o). ``x`` [B, H, D], ``sigma`` [B], ``obs`` [B, Do]."""
    c_skip, c_out, c_in, c_noise = preconditioning(sigma, sigma_data)
    c = (c_skip.view(-1, 1, 1), c_out.view(-1, 1, 1), c_in.view(-1, 1, 1))  # [B, 1, 1]
    return c[0] * x + c[1] * net(c[2] * x, c_noise, obs)


def loss_weight(sigma: torch.Tensor, sigma_data) -> torch.Tensor:
    """λ(σ) = (σ² + σd²) / (σ·σd)²."""
    return (sigma**2 + sigma_data**2) / (sigma * sigma_data) ** 2


def training_denoise(
    net: Net,
    actions: torch.Tensor,
    obs: torch.Tensor,
    sigma_data,
    generator: torch.Generator | None = None,
    P_mean: float = P_MEAN,
    P_std: float = P_STD,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Draw ln σ ~ N(P_mean, P_std²) and noise n, then denoise.

    Returns ``(D(actions + σ·n; σ) [B, H, D], σ [B])``.
    """
    b = actions.shape[0]
    rnd = torch.randn(b, generator=generator, device=actions.device, dtype=actions.dtype)
    sigma = (rnd * P_std + P_mean).exp()  # [B]
    noise = torch.randn(
        actions.shape, generator=generator, device=actions.device, dtype=actions.dtype
    )
    return denoise(net, actions + sigma.view(-1, 1, 1) * noise, sigma, obs, sigma_data), sigma


def masked_mse(err: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    """Mean of ``err`` ``[B, H, D]`` over the steps where ``mask`` ``[B, H]`` is set: ``[B]``."""
    if mask is None:
        return err.mean(dim=(1, 2))
    w = mask.to(err.dtype).unsqueeze(-1)  # [B, H, 1]
    return (err * w).sum(dim=(1, 2)) / (w.sum(dim=(1, 2)) * err.shape[-1]).clamp_min(1)


def edm_loss(
    net: Net,
    actions: torch.Tensor,
    obs: torch.Tensor,
    sigma_data,
    generator: torch.Generator | None = None,
    mask: torch.Tensor | None = None,
    P_mean: float = P_MEAN,
    P_std: float = P_STD,
) -> torch.Tensor:
    """Weighted denoising loss per sample, ``[B]``, of clean (normalised) chunks ``actions``.

    Args:
        actions: ``[B, H, D]`` clean action chunks; ``obs``: ``[B, Do]``.
        mask: optional ``[B, H]`` weights of each step (e.g. ``~action_is_pad``); the loss is the
            mean over the weighted steps and dims.
    """
    d, sigma = training_denoise(net, actions, obs, sigma_data, generator, P_mean, P_std)
    return loss_weight(sigma, sigma_data) * masked_mse((d - actions) ** 2, mask)


def warm_sigmas(sigmas: torch.Tensor, sigma_start: float) -> torch.Tensor:
    """The part of a schedule ``sigmas`` (ending in 0) below ``sigma_start``, led by
    ``sigma_start``: the steps of a sampler that starts from a clean chunk noised to it."""
    if not 0 < sigma_start < float(sigmas[0]):
        raise ValueError(f"need 0 < sigma_start < {float(sigmas[0])}, got {sigma_start}")
    rest = sigmas[sigmas < sigma_start]
    return torch.cat([torch.tensor([sigma_start], dtype=sigmas.dtype), rest])


def karras_sigmas(
    n: int, sigma_min: float = SIGMA_MIN, sigma_max: float = SIGMA_MAX, rho: float = RHO
) -> torch.Tensor:
    """The Karras schedule σ_0 = σ_max > … > σ_{n−1} = σ_min, with σ_n = 0 appended: ``[n + 1]``."""
    if n < 1:
        raise ValueError(f"the number of sampling steps must be >= 1, got {n}")
    if not 0 < sigma_min < sigma_max:
        raise ValueError(f"need 0 < sigma_min < sigma_max, got {sigma_min}, {sigma_max}")
    i = torch.arange(n, dtype=torch.float64)
    frac = i / (n - 1) if n > 1 else torch.zeros(1, dtype=torch.float64)
    lo, hi = sigma_min ** (1 / rho), sigma_max ** (1 / rho)
    sigmas = (hi + frac * (lo - hi)) ** rho
    return torch.cat([sigmas, torch.zeros(1, dtype=torch.float64)]).float()


def sample(
    net: Net,
    obs: torch.Tensor,
    shape: tuple[int, int],
    sigma_data,
    n_steps: int = 10,
    generator: torch.Generator | None = None,
    method: str = "euler",
    inpaint: torch.Tensor | None = None,
    sigmas: torch.Tensor | None = None,
    x_init: torch.Tensor | None = None,
    noise: torch.Tensor | None = None,
) -> torch.Tensor:
    """Sample action chunks ``[B, H, D]`` for observations ``obs`` ``[B, Do]`` (deterministic ODE).

    Args:
        shape: ``(H, D)`` of one chunk.
        method: ``"euler"`` (the official MIMIC-D sampler) or ``"heun"`` (EDM Algorithm 1; its
            second-order correction is skipped on the last step, to σ = 0).
        inpaint: optional ``[B, D]`` value forced on the chunk's first step after every step
            (MIMIC-D: the agent's current state, normalised like its actions).
        x_init: optional ``[B, H, D]`` clean chunk to start from (warm start): the sampler
            starts at ``x_init + sigmas[0]·ε`` instead of ``sigmas[0]·ε`` (see
            :func:`warm_sigmas` for the schedule's tail).
        noise: optional ``[B, H, D]`` standard-normal draw to start from instead of drawing one
            from ``generator`` (the sampler is otherwise deterministic).
    """
    if method not in ("euler", "heun"):
        raise ValueError(f"method must be 'euler' or 'heun', got {method!r}")
    sigmas = karras_sigmas(n_steps) if sigmas is None else sigmas
    sigmas = sigmas.to(device=obs.device, dtype=obs.dtype)
    b = obs.shape[0]
    if noise is None:
        noise = torch.randn((b, *shape), generator=generator, device=obs.device, dtype=obs.dtype)
    elif noise.shape != (b, *shape):
        raise ValueError(f"noise must have shape {(b, *shape)}, got {tuple(noise.shape)}")
    x = noise.to(obs.dtype) * sigmas[0]
    if x_init is not None:
        x = x + x_init
    for i in range(len(sigmas) - 1):
        s, s_next = sigmas[i], sigmas[i + 1]
        if inpaint is not None:
            x[:, 0] = inpaint
        d = (x - denoise(net, x, s.expand(b), obs, sigma_data)) / s  # dx/dσ
        x_next = x + (s_next - s) * d
        if method == "heun" and s_next > 0:
            if inpaint is not None:
                x_next[:, 0] = inpaint
            d_next = (x_next - denoise(net, x_next, s_next.expand(b), obs, sigma_data)) / s_next
            x_next = x + (s_next - s) * (d + d_next) / 2
        x = x_next
    if inpaint is not None:
        x[:, 0] = inpaint
    return x
