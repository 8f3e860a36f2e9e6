"""MA-GAIL as the MIMIC-D paper trains it: a conditional GAN on expert (observation, action) pairs.

One generator per agent maps its normalised observation (and optionally a latent z) to its next
``horizon`` normalised actions. One discriminator, shared by all agents, scores (observation,
actions, agent one-hot) tuples; smaller agents' inputs are zero-padded to the largest. As in the
official implementation there are no environment rollouts: fake samples are the generators'
outputs on expert observations.

Training is simultaneous gradient descent on one summed loss, so the trainer's single optimizer
step updates every player: ``loss_<agent>`` is agent i's non-saturating generator loss, computed
through a *detached copy* of the discriminator's parameters (its gradient reaches only generator
i), and ``loss_discriminator`` scores the experts against *detached* fakes (its gradient reaches
only the discriminator).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn
from torch.func import functional_call

from mimicd import keys
from mimicd.config import GAILConfig
from mimicd.nn.mlp import MLPNet
from mimicd.nn.normalizer import Normalizer
from mimicd.observation import ObservationFunction, agent_entry
from mimicd.policy import AgentInputs, MultiAgentPolicy


class GeneratorHead(nn.Module):
    """One agent's generator with its own normalisers."""

    def __init__(self, cfg: GAILConfig, obs_norm: Normalizer, action_norm: Normalizer):
        super().__init__()
        self.cfg = cfg
        self.obs_norm, self.action_norm = obs_norm, action_norm
        self.action_dim = action_norm.mean.numel()
        in_dim = obs_norm.mean.numel() + cfg.noise_dim
        self.mlp = MLPNet(in_dim, cfg.generator_hidden, cfg.horizon * self.action_dim)

    def generate(self, obs: torch.Tensor, generator=None) -> torch.Tensor:
        """Normalised actions ``[B, H, D]`` for raw observations ``[B, Do]``."""
        o = self.obs_norm(obs)
        if self.cfg.noise_dim:
            z = torch.randn(
                o.shape[0], self.cfg.noise_dim, generator=generator, device=o.device, dtype=o.dtype
            )
            o = torch.cat([o, z], dim=-1)
        return self.mlp(o).view(obs.shape[0], self.cfg.horizon, self.action_dim)


class GAILPolicy(MultiAgentPolicy):
    """Per-agent generators, one shared discriminator, one summed GAN loss."""

    training_only = ("discriminator",)  # planning uses each agent's generator alone

    def __init__(self, cfg: GAILConfig, agents, obs_fns: list[ObservationFunction], heads):
        super().__init__(agents, obs_fns, cfg.n_action_steps)
        self.cfg = cfg
        self.heads = nn.ModuleList(heads)
        self.obs_width = max(f.dim for f in obs_fns)
        self.action_width = cfg.horizon * max(h.action_dim for h in heads)
        in_dim = self.obs_width + self.action_width + len(agents)
        self.discriminator = MLPNet(in_dim, cfg.discriminator_hidden, 1)

    @classmethod
    def build(cls, cfg, spec, stats, inputs: AgentInputs, data, measure: bool):
        norms = inputs.action_norms(stats)
        heads = [
            GeneratorHead(cfg.magail, o, a) for o, a in zip(inputs.obs_norms, norms, strict=True)
        ]
        return cls(cfg.magail, inputs.agents, inputs.obs_fns, heads)

    def _disc_input(self, i: int, obs_n: torch.Tensor, actions_n: torch.Tensor) -> torch.Tensor:
        b = obs_n.shape[0]
        flat = actions_n.reshape(b, -1)
        one_hot = torch.zeros(b, len(self.agents), device=obs_n.device, dtype=obs_n.dtype)
        one_hot[:, i] = 1
        return torch.cat(
            [
                F.pad(obs_n, (0, self.obs_width - obs_n.shape[1])),
                F.pad(flat, (0, self.action_width - flat.shape[1])),
                one_hot,
            ],
            dim=-1,
        )  # [B, Do_max + H·D_max + N]

    def losses(self, batches, generator=None):
        frozen = {k: v.detach() for k, v in self.discriminator.named_parameters()}
        terms, disc = {}, []
        for i, batch in enumerate(batches):
            head, h = self.heads[i], self.cfg.horizon
            obs = self.obs_fns[i](batch)
            real = head.action_norm(agent_entry(batch, self.agents, i, (keys.ACTION,))[:, :h])
            fake = head.generate(obs, generator)  # [B, H, D]
            obs_n = head.obs_norm(obs)
            d_fake = functional_call(
                self.discriminator, frozen, (self._disc_input(i, obs_n, fake),)
            )
            terms[f"loss_{self.agents[i]}"] = F.binary_cross_entropy_with_logits(
                d_fake, torch.ones_like(d_fake)
            )
            d_real = self.discriminator(self._disc_input(i, obs_n, real))
            d_fake = self.discriminator(self._disc_input(i, obs_n, fake.detach()))
            disc.append(
                F.binary_cross_entropy_with_logits(d_real, torch.ones_like(d_real))
                + F.binary_cross_entropy_with_logits(d_fake, torch.zeros_like(d_fake))
            )
        terms["loss_discriminator"] = sum(disc)
        return terms

    def plan(self, i, obs, generator=None):
        head = self.heads[i]
        return head.action_norm.unnormalize(head.generate(self.obs_fns[i](obs), generator))
