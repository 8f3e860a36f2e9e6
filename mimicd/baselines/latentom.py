"""A LatentToM-style decentralized baseline: each agent encodes its own observation into an ego
latent and a consensus latent, and training keeps the agents' consensus latents consistent
(He et al., CoRL 2025: decentralized diffusion policies with a sheaf-style consistency between
agents' latents; communication at inference optional).

Here, in mimicd's DiT/EDM set-up, agent i has an MLP encoder of its normalised observation o^i
into ``[ego_i, consensus_i]`` and its own :class:`~mimicd.diffusion.DiffusionHead` over its own
action chunk, conditioned on that latent. The loss is every agent's EDM loss plus
``consistency_weight`` × the mean squared difference between every pair of agents' consensus
latents on the same time-aligned windows (so training needs ``--train.batching paired``).
Without communication (the default) each agent plans from its own two latents only: fully
decentralized. With ``latentom.communicate`` each agent's consensus latent is replaced at
execution by the mean of all agents' (each computed from its own observation), which needs
communication: the policy says so (``needs_communication``), like the centralized reference.

Choices the paper leaves open, made to fit mimicd:

- The sheaf's restriction maps are the identity: the consistency term pulls the consensus
  latents together directly (the paper learns maps between agents' latent spaces).
- The encoders are small MLPs over mimicd's observation vectors (the paper encodes images).
- The denoiser is mimicd's DiT, conditioned on the latent instead of the raw observation.
"""

from __future__ import annotations

import torch
from torch import nn

from mimicd import keys
from mimicd.config import LatentToMConfig, MultiAgentDiffusionConfig, MultiAgentPolicyConfig
from mimicd.diffusion import DiffusionHead, diffusion_heads, plan_bound
from mimicd.nn.mlp import MLPNet
from mimicd.nn.normalizer import Normalizer
from mimicd.observation import ObservationFunction, agent_entry, perturb_states
from mimicd.policy import STATE_KEY, AgentInputs, MultiAgentPolicy
from mimicd.replanning import PlanBound


class LatentEncoder(nn.Module):
    """o^i (raw) -> ``[ego, consensus]``: the agent's normaliser, then an MLP."""

    def __init__(self, cfg: LatentToMConfig, obs_norm: Normalizer):
        super().__init__()
        self.obs_norm, self.ego_width = obs_norm, cfg.ego_width
        self.net = MLPNet(obs_norm.mean.numel(), cfg.hidden, cfg.ego_width + cfg.consensus_width)

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        z = self.net(self.obs_norm(obs))
        return z[..., : self.ego_width], z[..., self.ego_width :]


class LatentHead(nn.Module):
    """One agent's encoder and its denoiser over its own plan, conditioned on the latent."""

    def __init__(self, encoder: LatentEncoder, head: DiffusionHead):
        super().__init__()
        self.encoder, self.head = encoder, head


class LatentConsensusPolicy(MultiAgentPolicy):
    """Method ``latentom``: per agent an ego / consensus latent of its own observation and a
    diffusion head on it, trained jointly with the consensus consistency term."""

    def __init__(
        self,
        cfg: MultiAgentDiffusionConfig,
        latent: LatentToMConfig,
        agents: list[str],
        obs_fns: list[ObservationFunction],
        heads: list[LatentHead],
        bounds: list[PlanBound | None] | None = None,
    ):
        super().__init__(agents, obs_fns, cfg.n_action_steps, bounds)
        self.cfg, self.latent = cfg, latent
        self.heads = nn.ModuleList(heads)
        self.needs_communication = latent.communicate  # the averaged consensus is shared

    @classmethod
    def build(cls, cfg: MultiAgentPolicyConfig, spec, stats, inputs: AgentInputs, data, measure):
        dc, lc = cfg.diffusion, cfg.latentom
        build = diffusion_heads(dc, spec, stats, inputs, data, measure, cfg.frame_stride)
        width = lc.ego_width + lc.consensus_width
        unit = Normalizer(torch.zeros(width), torch.ones(width))  # the latent: as it comes
        heads = [
            LatentHead(LatentEncoder(lc, norm), build(unit, parts))
            for norm, parts in zip(inputs.obs_norms, inputs.actions, strict=True)
        ]
        bounds = [plan_bound(dc, stats, inputs.agents, a) for a in inputs.actions]
        return cls(dc, lc, inputs.agents, inputs.obs_fns, heads, bounds)

    def losses(self, batches, generator=None):
        if any(b is not batches[0] for b in batches):
            raise ValueError(
                "latentom keeps the agents' consensus latents consistent on the same moments: "
                "train it on time-aligned windows (--train.batching paired)"
            )
        batch = batches[0]
        if self.training and self.cfg.loss.state_noise > 0:
            batch = perturb_states(batch, self.agents, self.cfg.loss.state_noise, generator)
        terms, consensus = {}, []
        for i, h in enumerate(self.heads):
            ego, shared = h.encoder(self.obs_fns[i](batch))
            consensus.append(shared)
            state = agent_entry(batch, self.agents, i, STATE_KEY) if self.cfg.uses_state else None
            terms[f"loss_{self.agents[i]}"] = h.head.loss(
                torch.cat([ego, shared], -1),
                agent_entry(batch, self.agents, i, (keys.ACTION,)),
                agent_entry(batch, self.agents, i, (keys.ACTION_IS_PAD,)),
                state,
                generator,
            )
        n = len(consensus)  # every pair of agents: a team of one has nothing to agree on
        gaps = [((consensus[i] - consensus[j]) ** 2).mean() for i in range(n) for j in range(i)]
        gap = torch.stack(gaps).mean() if gaps else consensus[0].sum() * 0
        terms["loss_consistency"] = self.latent.consistency_weight * gap
        return terms

    def plan(self, i, obs, generator=None):
        ego, shared = self.heads[i].encoder(self.obs_fns[i](obs))
        if self.latent.communicate:  # every agent's consensus, each from its own observation
            everyone = [h.encoder(self.obs_fns[j](obs))[1] for j, h in enumerate(self.heads)]
            shared = torch.stack(everyone).mean(0)
        state = agent_entry(obs, self.agents, i, STATE_KEY) if self.cfg.uses_state else None
        return self.heads[i].head.sample(torch.cat([ego, shared], -1), state, generator)
