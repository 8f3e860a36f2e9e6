"""A MADiff-style decentralized baseline: each agent's diffusion model plans the whole team's
future from its own observation ("teammate modelling", Zhu et al., NeurIPS 2024) and executes
its own part.

MADiff diffuses over joint trajectories; in decentralized execution each agent predicts its
teammates' futures from what it observes itself. Here, in mimicd's DiT/EDM set-up, agent i has
one :class:`~mimicd.diffusion.DiffusionHead` over the joint action chunk (every agent's plan
concatenated along the feature dim, ``[B, H, ΣD]``, as the centralized reference's), conditioned
on its own observation o^i only. Training sums every agent's loss on the joint demonstrated
chunk; at execution agent i samples the joint plan with its own generator and keeps its own
slice, so nothing is shared between agents.

Choices the paper leaves open, made to fit mimicd:

- The network is mimicd's DiT per agent (MADiff uses a U-Net with attention across agents).
- MADiff plans observations and recovers actions by inverse dynamics; here, as for MIMIC-D, the
  plan is of actions (waypoints), so no inverse dynamics model is needed.
- Inpainting the current state (``inpaint_state``) and relative plans inpaint / offset with the
  whole team's current state, which agent i observes only with ``observation.other_states``
  (MIMIC-D's observation): the two are required together.
"""

from __future__ import annotations

import torch

from mimicd import keys
from mimicd.config import MultiAgentPolicyConfig
from mimicd.diffusion import MultiAgentDiffusionPolicy, diffusion_heads, plan_bound
from mimicd.observation import agent_entry, perturb_states
from mimicd.policy import STATE_KEY, AgentInputs


class TeammateDiffusionPolicy(MultiAgentDiffusionPolicy):
    """One joint-plan :class:`~mimicd.diffusion.DiffusionHead` per agent, each conditioned on
    that agent's own observation (method ``madiff``): MIMIC-D's policy with heads whose plans
    cover the team."""

    action_dims: list[int]  # each agent's slice of the team's plan (set by build)

    @classmethod
    def build(cls, cfg: MultiAgentPolicyConfig, spec, stats, inputs: AgentInputs, data, measure):
        dc = cfg.diffusion
        if dc.uses_state and not cfg.observation.other_states:
            raise ValueError(
                "madiff inpaints (or offsets) the team's plan with every agent's current state, "
                "which an agent observes only with observation.other_states true; or set "
                "diffusion.inpaint_state false and diffusion.plan_frame absolute"
            )
        build = diffusion_heads(dc, spec, stats, inputs, data, measure, cfg.frame_stride)
        team = [p for a in inputs.actions for p in a]  # every agent's actions: one joint plan
        heads = [build(norm, team) for norm in inputs.obs_norms]
        bounds = [plan_bound(dc, stats, inputs.agents, a) for a in inputs.actions]
        policy = cls(dc, inputs.agents, inputs.obs_fns, heads, bounds)
        policy.action_dims = [len(a.action_names) for a in spec.agents]
        return policy

    def _joint(self, td, key) -> torch.Tensor:
        return torch.cat(
            [agent_entry(td, self.agents, i, key) for i in range(len(self.agents))], -1
        )

    def agent_loss(self, i, batch, generator=None):
        if self.training and self.cfg.loss.state_noise > 0:
            batch = perturb_states(batch, self.agents, self.cfg.loss.state_noise, generator)
        state = self._joint(batch, STATE_KEY) if self.cfg.uses_state else None
        loss = self.heads[i].loss(
            self.obs_fns[i](batch),
            self._joint(batch, (keys.ACTION,)),
            agent_entry(batch, self.agents, i, (keys.ACTION_IS_PAD,)),
            state,
            generator,
        )
        return {f"loss_{self.agents[i]}": loss}

    def plan(self, i, obs, generator=None):
        state = self._joint(obs, STATE_KEY) if self.cfg.uses_state else None
        team = self.heads[i].sample(self.obs_fns[i](obs), state, generator)  # [B, h', ΣD]
        return team.split(self.action_dims, dim=-1)[i]
