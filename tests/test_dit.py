"""The 1-D DiT denoiser: zero output at init, paper size, condition dropout, learning."""

from __future__ import annotations

import pytest
import torch

from mimicd import edm
from mimicd.config import DiTConfig
from mimicd.nn import DiTDenoiser

SMALL = DiTConfig(width=32, depth=2, heads=4)


def test_zero_output_at_init_and_shapes():
    net = DiTDenoiser(SMALL, action_dim=3, obs_dim=5, horizon=7)
    out = net(torch.randn(4, 7, 3), torch.randn(4), torch.randn(4, 5))
    assert out.shape == (4, 7, 3) and torch.equal(out, torch.zeros_like(out))


def test_paper_size():
    net = DiTDenoiser(
        DiTConfig(), action_dim=2, obs_dim=4, horizon=25
    )  # width 256, 4 heads, depth 3
    n = sum(p.numel() for p in net.parameters())
    assert 3.8e6 < n < 4.1e6  # the official swap agent has 3.95 M


def test_config_is_validated():
    with pytest.raises(ValueError, match="divisible by heads"):
        DiTConfig(width=30, heads=4)
    with pytest.raises(ValueError, match="horizon must be >= 1"):
        DiTDenoiser(SMALL, action_dim=2, obs_dim=2, horizon=0)
    with pytest.raises(ValueError, match="dropout must be in"):
        DiTConfig(dropout=1.0)


def test_a_dropped_scalar_loses_its_own_token_only_as_in_the_official_code():
    torch.manual_seed(0)
    embed = DiTDenoiser(SMALL, action_dim=2, obs_dim=3, horizon=4).obs_embed.eval()
    obs = torch.randn(2, 3)
    none = torch.zeros(2, 3, dtype=torch.bool)
    assert torch.allclose(*embed(obs, none).unbind(0))  # nothing kept: obs is ignored
    assert not torch.allclose(*embed(obs).unbind(0))
    first = torch.tensor([[True, False, False]] * 2)
    other = obs.clone()
    other[:, 1:] = torch.randn(2, 2)  # change only the dropped scalars
    # their own tokens are replaced, but the kept token, linear in all of obs, still sees them
    assert not torch.allclose(embed(obs, first), embed(other, first))
    assert torch.allclose(embed(obs, none), embed(other, none))  # every token replaced


def test_one_batch_overfit_and_observation_conditioning():
    torch.manual_seed(0)
    cfg = DiTConfig(width=64, depth=2, heads=4, dropout=0.0)
    net = DiTDenoiser(cfg, action_dim=2, obs_dim=2, horizon=8)
    obs = torch.randn(16, 2)
    actions = obs.unsqueeze(1).expand(16, 8, 2) + 0.1 * torch.randn(16, 8, 2)  # depends on obs
    opt = torch.optim.AdamW(net.parameters(), lr=2e-3)

    def loss():
        return edm.edm_loss(net, actions, obs, 1.0, torch.Generator().manual_seed(0))[0].mean()

    first = loss().item()
    for _ in range(300):
        opt.zero_grad()
        loss().backward()
        opt.step()
    assert loss().item() < first / 10
    out = net(torch.randn(2, 8, 2), torch.zeros(2), torch.randn(2, 2))
    assert not torch.allclose(out[0], out[1])  # the output now depends on the observation
