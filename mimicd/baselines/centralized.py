"""A centralized diffusion reference: one denoiser over every agent's plan, conditioned on the
joint state. It needs communication at execution (one joint plan, split between the agents), so
it is the upper-bound reference the paper does not report, not a decentralized method.

The joint plan concatenates the agents' plans along the feature dim (``[B, H, ΣD]``); the joint
observation concatenates every agent's observed features.
"""

from __future__ import annotations

import torch

from mimicd import keys
from mimicd.config import MultiAgentDiffusionConfig, MultiAgentPolicyConfig
from mimicd.diffusion import DiffusionHead, diffusion_heads, plan_bound
from mimicd.nn.normalizer import Normalizer
from mimicd.observation import ObservationFunction, agent_entry, parts_stats, perturb_states
from mimicd.policy import STATE_KEY, AgentInputs, MultiAgentPolicy
from mimicd.replanning import PlanBound


class CentralizedDiffusionPolicy(MultiAgentPolicy):
    """One :class:`~mimicd.diffusion.DiffusionHead` for all agents jointly."""

    needs_communication = True  # every agent's plan is read from the joint state

    def __init__(
        self,
        cfg: MultiAgentDiffusionConfig,
        agents,
        joint_obs: ObservationFunction,
        head: DiffusionHead,
        action_dims: list[int],
        bounds: list[PlanBound | None] | None = None,
    ):
        super().__init__(agents, [joint_obs] * len(agents), cfg.n_action_steps, bounds)
        self.cfg = cfg
        self.head = head
        self.action_dims = list(action_dims)

    @classmethod
    def build(
        cls, cfg: MultiAgentPolicyConfig, spec, stats, inputs: AgentInputs, data, measure: bool
    ):
        dc, agents = cfg.diffusion, inputs.agents
        build = diffusion_heads(dc, spec, stats, inputs, data, measure, cfg.frame_stride)
        bounds = [plan_bound(dc, stats, agents, a) for a in inputs.actions]
        joint = ObservationFunction(agents, None, cfg.observation, spec.feature_dims())
        everyone = [p for a in inputs.actions for p in a]  # every agent's actions: one plan
        head = build(Normalizer(*parts_stats(stats, agents, joint.parts)), everyone)
        dims = [len(a.action_names) for a in spec.agents]
        return cls(dc, agents, joint, head, dims, bounds)

    def _joint(self, td, key) -> torch.Tensor:
        return torch.cat(
            [agent_entry(td, self.agents, i, key) for i in range(len(self.agents))], -1
        )

    def losses(self, batches, generator=None):
        batch = batches[0]  # one joint sample: per-agent draws do not apply
        if self.training and self.cfg.loss.state_noise > 0:
            batch = perturb_states(batch, self.agents, self.cfg.loss.state_noise, generator)
        is_pad = agent_entry(batch, self.agents, 0, (keys.ACTION_IS_PAD,))
        state = self._joint(batch, STATE_KEY) if self.cfg.uses_state else None
        loss = self.head.loss(
            self.obs_fns[0](batch), self._joint(batch, (keys.ACTION,)), is_pad, state, generator
        )
        return {"loss_joint": loss}

    def plan_agents(self, obs, agents):
        gen = self._generators[0] if self._generators else None
        state = self._joint(obs, STATE_KEY) if self.cfg.uses_state else None
        joint = self.head.sample(self.obs_fns[0](obs), state, gen)  # [B, h', ΣD]
        parts = joint.split(self.action_dims, dim=-1)
        return {i: parts[i] for i in agents}

    def plan(self, i, obs, generator=None):
        return self.plan_agents(obs, [i])[i]
