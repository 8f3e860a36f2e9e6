"""MLP behaviour cloning: one deterministic MLP per agent, trained jointly, executed decentralized.

Agent i's MLP maps its normalised observation to its next ``horizon`` normalised actions; the loss
is the mean squared error over the steps that are not end-padding, summed over agents.
"""

from __future__ import annotations

import torch
from torch import nn

from mimicd import keys
from mimicd.config import BCConfig
from mimicd.edm import masked_mse
from mimicd.nn.mlp import MLPNet
from mimicd.nn.normalizer import Normalizer
from mimicd.observation import ObservationFunction, agent_entry
from mimicd.policy import AgentInputs, MultiAgentPolicy


class BCHead(nn.Module):
    """One agent's deterministic MLP policy with its own normalisers."""

    def __init__(self, cfg: BCConfig, obs_norm: Normalizer, action_norm: Normalizer):
        super().__init__()
        self.cfg = cfg
        self.obs_norm, self.action_norm = obs_norm, action_norm
        self.action_dim = action_norm.mean.numel()
        self.mlp = MLPNet(
            obs_norm.mean.numel(), cfg.hidden, cfg.horizon * self.action_dim, cfg.dropout
        )

    def predict(self, obs: torch.Tensor) -> torch.Tensor:
        """Normalised actions ``[B, H, D]`` from raw observations ``[B, Do]``."""
        return self.mlp(self.obs_norm(obs)).view(obs.shape[0], self.cfg.horizon, self.action_dim)

    def loss(self, obs, actions, is_pad) -> torch.Tensor:
        h = self.cfg.horizon
        err = (self.predict(obs) - self.action_norm(actions[:, :h])) ** 2  # [B, H, D]
        return masked_mse(err, ~is_pad[:, :h]).mean()


class BCPolicy(MultiAgentPolicy):
    """Jointly trained MLP BC; each agent acts from its own observation function."""

    def __init__(self, cfg: BCConfig, agents, obs_fns: list[ObservationFunction], heads):
        super().__init__(agents, obs_fns, cfg.n_action_steps)
        self.cfg = cfg
        self.heads = nn.ModuleList(heads)

    @classmethod
    def build(cls, cfg, spec, stats, inputs: AgentInputs, data, measure: bool):
        norms = inputs.action_norms(stats)
        heads = [BCHead(cfg.bc, o, a) for o, a in zip(inputs.obs_norms, norms, strict=True)]
        return cls(cfg.bc, inputs.agents, inputs.obs_fns, heads)

    def agent_loss(self, i, batch, generator=None):
        loss = self.heads[i].loss(
            self.obs_fns[i](batch),
            agent_entry(batch, self.agents, i, (keys.ACTION,)),
            agent_entry(batch, self.agents, i, (keys.ACTION_IS_PAD,)),
        )
        return {f"loss_{self.agents[i]}": loss}

    def plan(self, i, obs, generator=None):
        head = self.heads[i]
        return head.action_norm.unnormalize(head.predict(self.obs_fns[i](obs)))
