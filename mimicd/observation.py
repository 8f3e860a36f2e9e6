"""What each agent observes: observation functions over the dataset's per-agent features.

The dataset stores what every agent measures (``observation.state.<agent>``, optionally
``observation.goal.<agent>`` and the shared ``observation.environment_state``); *what agent i
sees* is a policy choice, made here (DESIGN.md §3). An :class:`ObservationFunction` selects and
concatenates features from a TensorDict in mimicd's layout, so one dataset serves every method:

=========================  ===============================================  =====================
method                     o^i                                              config
=========================  ===============================================  =====================
MIMIC-D                    own state + the other agents' current states     ``other_states=True``
Vanilla diffusion          own state only                                   ``other_states=False``
``*_extrainfo`` variants   ... + own goal                                   ``own_goal=True``
=========================  ===============================================  =====================

The same function reads training windows (batch ``[B]``), environment observations (batch
``[E]``) and dataset frames, in either layout: agents stacked under ``"agents"`` (batch
``[*B, N]``) or one group per agent.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict

from mimicd import keys
from mimicd.config import AgentObservationConfig


def agent_entry(td: TensorDict, agents: list[str], i: int, key: tuple[str, ...]) -> torch.Tensor:
    """Agent ``i``'s entry ``key`` (e.g. ``("observation", "state")``) of ``td``: ``[*B, D]``.

    Works for both layouts: stacked homogeneous agents (``("agents", *key)`` with batch
    ``[*B, N]``) and one group per agent (``(agents[i], *key)``).
    """
    if keys.AGENTS in td.keys():
        group = td.get(keys.AGENTS)
        return group.get(key).select(group.batch_dims - 1, i)  # drop the N dim
    return td.get((agents[i], *key))


def perturb_states(
    td: TensorDict, agents: list[str], std: float, generator: torch.Generator | None = None
) -> TensorDict:
    """A copy of ``td`` with N(0, std²) noise added to every agent's ``("observation",
    "state")`` (both layouts); everything else, the actions included, is unchanged.

    Training on perturbed states with clean target plans teaches a policy to steer back to the
    demonstrations from where its own execution errors take it (DART-style noise injection).
    """
    out = td.clone()
    names = [keys.AGENTS] if keys.AGENTS in td.keys() else agents
    for name in names:
        key = (name, keys.OBSERVATION, keys.STATE)
        x = out.get(key)
        noise = torch.randn(x.shape, generator=generator, device=x.device, dtype=x.dtype)
        out.set(key, x + std * noise)
    return out


@dataclass(frozen=True)
class Part:
    """One block of an observation vector: an agent's feature, or a shared feature."""

    feature: str  # LeRobot feature kind, e.g. "observation.state"
    agent: int | None  # whose feature (None: shared)


class ObservationFunction:
    """o^i for one agent: a fixed list of feature blocks, concatenated to ``[*B, Do]``.

    Args:
        agents: agent names in dataset order.
        i: the observing agent; ``None`` for the joint observation of a centralized planner
            (every agent's state, and every goal with ``own_goal``).
        cfg: which features it sees.
        dims: dims of each LeRobot feature (``DatasetSpec.feature_dims()``).
    """

    def __init__(
        self, agents: list[str], i: int | None, cfg: AgentObservationConfig, dims: dict[str, int]
    ):
        self.agents, self.i = list(agents), i
        everyone = range(len(agents))
        parts: list[Part] = []
        if i is None:  # the joint observation of a centralized planner: every agent's state
            parts += [Part(keys.FEATURE_STATE, j) for j in everyone]
        else:
            if cfg.own_state:
                parts.append(Part(keys.FEATURE_STATE, i))
            if cfg.other_states:
                parts += [Part(keys.FEATURE_STATE, j) for j in everyone if j != i]
        if cfg.own_goal:
            if keys.agent_feature(keys.FEATURE_GOAL, agents[0]) not in dims:
                raise ValueError(
                    "AgentObservationConfig.own_goal is set but the dataset has no goals"
                )
            parts += [Part(keys.FEATURE_GOAL, j) for j in (everyone if i is None else [i])]
        shared = {  # option -> the shared feature it adds (both need an environment state)
            "environment_state": keys.FEATURE_ENVIRONMENT_STATE,
            "environment_start": keys.FEATURE_ENVIRONMENT_START,
        }
        for option, feature in shared.items():
            if not getattr(cfg, option):
                continue
            if keys.FEATURE_ENVIRONMENT_STATE not in dims:
                raise ValueError(
                    f"AgentObservationConfig.{option} is set but the dataset has no "
                    "observation.environment_state"
                )
            parts.append(Part(feature, None))
        if not parts:
            raise ValueError(f"agent {agents[i]} observes nothing (check AgentObservationConfig)")
        self.parts = tuple(parts)
        self.dims = tuple(dims[self._name(p)] for p in parts)

    def _feature(self, p: Part) -> str:
        """The feature ``p`` observes (e.g. ``observation.state.a``)."""
        return p.feature if p.agent is None else keys.agent_feature(p.feature, self.agents[p.agent])

    def _name(self, p: Part) -> str:
        """The stored LeRobot feature behind ``p`` (a derived feature's source)."""
        name = self._feature(p)
        return keys.DERIVED_FEATURES.get(name, (None, name))[1]

    @property
    def features(self) -> list[str]:
        """The features this agent observes, in order (e.g. ``observation.state.a``; the
        derived ``observation.environment_start``)."""
        return [self._feature(p) for p in self.parts]

    @property
    def dim(self) -> int:
        return sum(self.dims)

    def _read(self, td: TensorDict, p: Part) -> torch.Tensor:
        if p.feature in keys.DERIVED_FEATURES:
            key = keys.DERIVED_FEATURES[p.feature][0]
            if key not in td.keys(include_nested=True):
                raise KeyError(
                    f"agent {self.agents[self.i] if self.i is not None else 'joint'} observes "
                    f"{p.feature}, but the input has no {key} entry (training windows and the "
                    "lift environment provide it)"
                )
            return td.get(key)
        if p.agent is None:
            return td.get(keys.SHARED_FEATURES[p.feature])
        return agent_entry(td, self.agents, p.agent, keys.AGENT_FEATURES[p.feature])

    def __call__(self, td: TensorDict) -> torch.Tensor:
        """The observation vector ``[*B, Do]`` of agent ``i`` from ``td``."""
        return torch.cat([self._read(td, p) for p in self.parts], dim=-1)

    def stats(self, stats: TensorDict) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean and std ``[Do]`` of the observation, block by block, from dataset statistics
        (the layout of :func:`mimicd.data.compute_stats`)."""
        return parts_stats(stats, self.agents, self.parts)


def parts_stats(
    stats: TensorDict,
    agents: list[str],
    parts: tuple[Part, ...] | list[Part],
    names: tuple[str, ...] = ("mean", "std"),
) -> tuple[torch.Tensor, ...]:
    """The statistics ``names`` (default mean and std) of the concatenation of feature blocks
    ``parts``, block by block: one ``[D]`` tensor per name."""
    return tuple(torch.cat([feature_stat(stats, agents, p, n) for p in parts]) for n in names)


def feature_stat(stats: TensorDict, agents: list[str], p: Part, stat: str) -> torch.Tensor:
    """One statistic ``[D]`` of one feature block from :func:`mimicd.data.compute_stats`' layout
    (a derived feature is normalised as the stored feature it comes from)."""
    if p.feature in keys.DERIVED_FEATURES:
        p = Part(keys.DERIVED_FEATURES[p.feature][1], None)
    if p.agent is None:
        return stats.get((*keys.SHARED_FEATURES[p.feature], stat))
    key = (*keys.AGENT_FEATURES[p.feature], stat)
    if keys.AGENTS in stats.keys():
        return stats.get((keys.AGENTS, *key))[p.agent]  # stacked: [N, D]
    return stats.get((agents[p.agent], *key))
