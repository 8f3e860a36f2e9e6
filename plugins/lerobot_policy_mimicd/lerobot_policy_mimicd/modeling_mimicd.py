"""One mimicd agent as a LeRobot ``PreTrainedPolicy``: its own head, plan bound, observation
function and action queue, planning from LeRobot's flat batches."""

from __future__ import annotations

import torch
from lerobot.policies.pretrained import PreTrainedPolicy
from torch import Tensor

from lerobot_policy_mimicd.configuration_mimicd import MimicdConfig
from mimicd.flat_batch import from_flat
from mimicd.one_agent import agent_index, one_agent
from mimicd.policy import rebuild_policy


class MimicdPolicy(PreTrainedPolicy):
    """Agent ``config.agent`` of a mimicd policy (MIMIC-D, Vanilla diffusion, MLP BC or
    MA-GAIL), receding horizon: :meth:`select_action` plans from the agent's own observation
    when its queue is empty and returns the queue's next action ``[B, D]``.

    ``model`` is the mimicd policy cut to this agent (:func:`mimicd.one_agent.one_agent`), so
    its plans are exactly the whole policy's for this agent; ``reset(seed)`` seeds its noise
    generator as ``MultiAgentPolicy.reset(seed)`` does."""

    config_class = MimicdConfig
    name = "mimicd"

    def __init__(self, config: MimicdConfig, **kwargs):  # make_policy's dataset_stats/_meta:
        super().__init__(config)  # unused, the statistics are the network's own
        config.validate_features()
        whole, _ = rebuild_policy(config.run, config.dataset, f"mimicd agent {config.agent}")
        self.index = agent_index(whole, config.agent)
        self.model = one_agent(whole, self.index)
        missing = sorted(set(self.model.obs_fns[self.index].features) - set(config.input_features))
        if missing:
            raise ValueError(f"agent {config.agent} observes {missing}, not in input_features")

    @classmethod
    def _load_as_safetensor(cls, model, model_file: str, map_location: str, strict: bool):
        # strict whatever the caller asks: a weight that does not load would plan at random
        return super()._load_as_safetensor(model, model_file, map_location, True)

    def get_optim_params(self) -> dict:
        return self.parameters()

    def reset(self, seed: int | None = None) -> None:
        """Empty the action queue; with ``seed``, the agent's own generator (mimicd's)."""
        self.model.reset(seed)

    def _observation(self, batch: dict[str, Tensor]):
        return from_flat(batch, self.model.agents)

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        """The agent's next plan ``[B, h', D]`` (its queue untouched)."""
        (plan,) = self.model.agent_chunks(self._observation(batch), [self.index])
        return plan

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        (action,) = self.model.select_agent_actions(self._observation(batch), [self.index])
        return action

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict | None]:
        raise NotImplementedError(
            "a mimicd agent trains in mimicd (mimicd-train), jointly with the other agents of "
            "its policy; LeRobot loads it for inference"
        )
