"""The 1-D DiT denoiser: zero output at init, paper size, learning."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from mimicd import edm
from mimicd.nn import DiT, DiTConfig


@pytest.mark.parametrize("embedding", ["linear", "tokens"])
def test_zero_output_at_init_and_shapes(embedding):
    cfg = DiTConfig(action_dim=3, obs_dim=5, horizon=7, width=32, depth=2, heads=4)
    net = DiT(dataclasses.replace(cfg, obs_embedding=embedding))
    out = net(torch.randn(4, 7, 3), torch.randn(4), torch.randn(4, 5))
    assert out.shape == (4, 7, 3) and torch.equal(out, torch.zeros_like(out))


def test_paper_size():
    net = DiT(DiTConfig(action_dim=2, obs_dim=4))  # width 256, 4 heads, depth 3
    n = sum(p.numel() for p in net.parameters())
    assert 3.8e6 < n < 4.1e6  # the official swap agent has 3.95 M


def test_config_is_validated():
    with pytest.raises(ValueError, match="divisible by heads"):
        DiTConfig(action_dim=2, obs_dim=2, width=30, heads=4)
    with pytest.raises(ValueError, match="horizon"):
        DiTConfig(action_dim=2, obs_dim=2, horizon=0)
    with pytest.raises(ValueError, match="obs_embedding must be one of"):
        DiTConfig(action_dim=2, obs_dim=2, obs_embedding="mean")


@pytest.mark.parametrize("embedding", ["linear", "tokens"])
def test_dropped_observation_scalars_are_replaced_by_the_null_token(embedding):
    torch.manual_seed(0)
    cfg = DiTConfig(action_dim=2, obs_dim=3, width=32, heads=4, obs_embedding=embedding)
    embed = DiT(cfg).obs_embed.eval()
    obs = torch.randn(2, 3)
    none = torch.zeros(2, 3, dtype=torch.bool)
    assert torch.allclose(*embed(obs, none).unbind(0))  # nothing kept: obs is ignored
    assert not torch.allclose(*embed(obs).unbind(0))
    first = torch.tensor([[True, False, False]] * 2)
    other = obs.clone()
    other[:, 1:] = torch.randn(2, 2)  # change only the dropped scalars
    assert torch.equal(embed(obs, first), embed(other, first))


def test_token_only_masking_leaks_the_dropped_scalar_as_the_official_code():
    torch.manual_seed(0)
    cfg = DiTConfig(action_dim=2, obs_dim=3, width=32, heads=4, obs_embedding="linear")
    embed = DiT(cfg).obs_embed.eval()
    obs = torch.randn(2, 3)
    first = torch.tensor([[True, False, False]] * 2)
    other = obs.clone()
    other[:, 1:] = torch.randn(2, 2)  # change only the dropped scalars
    # only their own tokens are replaced: the kept token, linear in all of obs, still sees them
    assert not torch.allclose(embed(obs, first, True), embed(other, first, True))
    assert torch.equal(embed(obs, first), embed(other, first))
    none = torch.zeros(2, 3, dtype=torch.bool)  # every token replaced: unconditional either way
    assert torch.allclose(embed(obs, none, True), embed(other, none, True))
    assert torch.allclose(embed(obs, none, True), embed(obs, none))
    # the tokens embedding gives each token its own scalar only: both modes agree
    tok = DiT(dataclasses.replace(cfg, obs_embedding="tokens")).obs_embed.eval()
    assert torch.equal(tok(obs, first, True), tok(obs, first))


@pytest.mark.parametrize("embedding", ["linear", "tokens"])
def test_one_batch_overfit_and_observation_conditioning(embedding):
    torch.manual_seed(0)
    cfg = DiTConfig(action_dim=2, obs_dim=2, horizon=8, width=64, depth=2, heads=4, dropout=0.0)
    net = DiT(dataclasses.replace(cfg, obs_embedding=embedding))
    obs = torch.randn(16, 2)
    actions = obs.unsqueeze(1).expand(16, 8, 2) + 0.1 * torch.randn(
        16, 8, 2
    )  # chunk depends on obs
    opt = torch.optim.AdamW(net.parameters(), lr=2e-3)

    def loss():
        return edm.edm_loss(net, actions, obs, 1.0, torch.Generator().manual_seed(0)).mean()

    first = loss().item()
    for _ in range(300):
        opt.zero_grad()
        loss().backward()
        opt.step()
    assert loss().item() < first / 10
    out = net(torch.randn(2, 8, 2), torch.zeros(2), torch.randn(2, 2))
    assert not torch.allclose(out[0], out[1])  # the output now depends on the observation
