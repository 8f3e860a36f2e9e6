"""The LeRobot config of one mimicd agent: which agent, and the mimicd run it comes from."""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs import NormalizationMode, PreTrainedConfig
from lerobot.optim import AdamWConfig


@PreTrainedConfig.register_subclass("mimicd")
@dataclass
class MimicdConfig(PreTrainedConfig):
    """One agent of a trained mimicd policy.

    ``run`` and ``dataset`` are the mimicd run config and dataset record (agents, features,
    scene, normaliser statistics) of the policy it was exported from
    (:func:`lerobot_policy_mimicd.export_agent`): from them the agent's network is rebuilt
    before its weights load. ``input_features`` are the features the agent observes, named as
    in its dataset; ``output_features`` its ``action``. Normalisation is the network's own, so
    the processors' mode is IDENTITY (see the package README)."""

    agent: str = ""  # the agent's name in its dataset, e.g. "agent_0"
    run: dict = field(default_factory=dict)
    dataset: dict = field(default_factory=dict)
    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "STATE": NormalizationMode.IDENTITY,
            "ENV": NormalizationMode.IDENTITY,
            "ACTION": NormalizationMode.IDENTITY,
        }
    )

    def __post_init__(self):
        super().__post_init__()
        if not self.agent or not self.run or not self.dataset:
            raise ValueError(
                "a mimicd LeRobot config names its agent and holds its mimicd run and dataset "
                "records: write one with mimicd-export --run RUN --agent AGENT --lerobot OUT"
            )

    @property
    def observation_delta_indices(self) -> None:
        return None  # the agent observes the current frame only

    @property
    def action_delta_indices(self) -> None:
        return None  # training runs in mimicd, where the agents train jointly

    @property
    def reward_delta_indices(self) -> None:
        return None

    def get_optimizer_preset(self) -> AdamWConfig:
        train = self.run.get("train", {})
        return AdamWConfig(lr=train.get("lr", 2e-4), weight_decay=train.get("weight_decay", 0.0))

    def get_scheduler_preset(self) -> None:
        return None

    def validate_features(self) -> None:
        agents = [a["name"] for a in self.dataset["spec"]["agents"]]
        if self.agent not in agents:
            raise ValueError(f"agent {self.agent!r} is not one of the policy's agents {agents}")
