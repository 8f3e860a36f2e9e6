"""One agent's part of a trained multi-agent policy: what that agent deploys on its own robot.

Execution is decentralized, so agent i's plan needs only its own head, its plan bound and its
observation function (DESIGN.md §1). :func:`one_agent` keeps exactly that and drops every other
agent's weights and the modules only training uses (MA-GAIL's discriminator); the copy plans
for agent i exactly as the whole policy does, with the same generator (``reset(seed)``).
"""

from __future__ import annotations

import copy

from torch import nn

from mimicd.policy import MultiAgentPolicy


def agent_index(policy: MultiAgentPolicy, agent: str | int) -> int:
    """The index of ``agent`` (a name or an index) among ``policy``'s agents."""
    if isinstance(agent, int) and 0 <= agent < len(policy.agents):
        return agent
    if agent in policy.agents:
        return policy.agents.index(agent)
    raise ValueError(f"agent {agent!r} is not one of this policy's agents {policy.agents}")


def one_agent(policy: MultiAgentPolicy, agent: str | int) -> MultiAgentPolicy:
    """A copy of ``policy`` that holds only what ``agent`` plans with (its ``heads`` and
    ``bounds`` entry; the other agents' are emptied). Only that agent can plan with it
    (``select_agent_actions(obs, [i])``). Refused for a method that needs communication (its
    plans read other agents' observations) and for one that keeps weights outside its heads,
    bounds and ``training_only`` modules (they cannot be told apart per agent)."""
    name = type(policy).__name__
    if policy.needs_communication:
        raise ValueError(
            f"{name} needs communication at execution (each plan reads every agent's state), so "
            "no agent's part of it can run alone"
        )
    i = agent_index(policy, agent)
    one = copy.deepcopy(policy)
    for field in policy.training_only:
        delattr(one, field)
    for j in range(len(policy.agents)):
        if j != i:
            one.heads[j] = nn.Identity()
            one.bounds[j] = nn.Identity()
    own = (f"heads.{i}.", f"bounds.{i}.")
    foreign = [k for k in one.state_dict() if not k.startswith(own)]
    if foreign:
        raise ValueError(
            f"{name} keeps weights outside agent {policy.agents[i]}'s head and bound "
            f"({foreign[:3]}): list the modules that planning does not use in its training_only"
        )
    one.queues.clear()
    return one
