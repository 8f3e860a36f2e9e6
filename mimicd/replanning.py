"""Receding-horizon execution: each agent's action queue, and the optional plan bound.

An agent plans ``H`` steps from its own observation, executes the first ``h``
(``n_action_steps``) and replans when its queue runs empty (DESIGN.md §1). The queues are the
only memory an agent keeps between steps; they live here, apart from the models, so that a
head's sampler stays a pure function of (observation, noise).
"""

from __future__ import annotations

from collections import deque

import torch
from torch import nn


class ActionQueues:
    """One FIFO of pending actions per agent (LeRobot's ``select_action`` queue, per agent)."""

    def __init__(self, n_agents: int, n_action_steps: int):
        self.n_action_steps = n_action_steps
        self._queues: list[deque] = [deque() for _ in range(n_agents)]

    def empty(self) -> list[int]:
        """The agents that must replan now."""
        return [i for i, q in enumerate(self._queues) if not q]

    def push(self, i: int, plan: torch.Tensor) -> None:
        """Queue the first ``h`` actions of agent i's plan ``[B, h', D]``."""
        self._queues[i].extend(plan[:, : self.n_action_steps].unbind(1))

    def pop(self, agents: list[int] | None = None) -> list[torch.Tensor]:
        """The next action ``[B, D]`` of every agent (or of ``agents``, in that order)."""
        agents = range(len(self._queues)) if agents is None else agents
        return [self._queues[i].popleft() for i in agents]

    def clear(self) -> None:
        for q in self._queues:
            q.clear()


class PlanBound(nn.Module):
    """Clamp raw planned actions ``[B, h', D]`` to the demonstrated range ``[low, high]`` ``[D]``
    widened by ``margin`` × its span on each side (``ExecutionConfig.plan_bound``)."""

    def __init__(self, low: torch.Tensor, high: torch.Tensor, margin: float):
        super().__init__()
        span = high - low
        # rebuilt from the dataset statistics with the policy: not part of its weights
        self.register_buffer("low", (low - margin * span).float(), persistent=False)
        self.register_buffer("high", (high + margin * span).float(), persistent=False)

    def forward(self, actions: torch.Tensor) -> torch.Tensor:
        return torch.clamp(actions, self.low, self.high)
