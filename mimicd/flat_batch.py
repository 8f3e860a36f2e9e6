"""LeRobot's flat batches and mimicd's TensorDicts, one into the other.

A LeRobot policy takes a flat ``dict`` keyed by feature names, as ``LeRobotDataset`` frames,
robots and LeRobot's processors give it: ``{"observation.state.agent_0": [B, D], ...}`` (a
mimicd dataset's per-agent features are ``<kind>.<agent>``, DESIGN.md §3). mimicd's policies
read TensorDicts in TorchRL's multi-agent layout. :func:`from_flat` turns the first into the
second (one group per agent), :func:`to_flat` turns a policy's actions back into
``{"action.<agent>": [B, D]}``, so every :class:`~mimicd.policy.MultiAgentPolicy` accepts both.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping

import torch
from tensordict import TensorDict, TensorDictBase

from mimicd import keys


def is_flat(obs) -> bool:
    """``obs`` is a LeRobot flat batch (a mapping that is not a TensorDict)."""
    return isinstance(obs, Mapping) and not isinstance(obs, TensorDictBase)


def _key(feature: str, agents: list[str]) -> tuple[str, ...] | None:
    """Where the LeRobot feature ``feature`` lives in mimicd's layout, or None (not one of
    the features a mimicd policy reads: an index, a timestamp, a task, an image)."""
    if feature in keys.SHARED_FEATURES:
        return keys.SHARED_FEATURES[feature]
    if feature in keys.DERIVED_FEATURES:
        return keys.DERIVED_FEATURES[feature][0]
    for kind, key in keys.AGENT_FEATURES.items():
        agent = feature.removeprefix(f"{kind}.")
        if agent != feature and agent in agents:
            return (agent, *key)
    return None


def from_flat(batch: Mapping[str, torch.Tensor], agents: list[str]) -> TensorDict:
    """The TensorDict (one group per agent, batch ``[B]``) of the flat LeRobot ``batch``.

    Entries are ``[B, D]`` tensors (a ``[D]`` one is a batch of one); entries that are not
    mimicd features are left out. Raises where two features disagree on the batch size."""
    entries, sizes = {}, {}
    for name, value in batch.items():
        key = _key(name, agents)
        if key is None or not isinstance(value, torch.Tensor):
            continue
        entries[key] = value if value.ndim > 1 else value.unsqueeze(0)
        sizes[name] = entries[key].shape[0]
    if not entries:
        raise KeyError(
            f"the batch holds none of the features of agents {agents} (e.g. "
            f"{keys.agent_feature(keys.FEATURE_STATE, agents[0])}); it has {sorted(batch)}"
        )
    if len(set(sizes.values())) > 1:
        raise ValueError(f"the batch's features disagree on the batch size: {sizes}")
    (b,) = set(sizes.values())
    return TensorDict(entries, batch_size=[b])


def to_flat(actions: TensorDictBase, agents: list[str]) -> dict[str, torch.Tensor]:
    """``{"action.<agent>": tensor}`` of a policy's actions in either layout (stacked agents
    ``("agents", "action")`` ``[B, N, ...]``, or one ``(<agent>, "action")`` per agent)."""
    if keys.AGENTS in actions.keys():
        stacked = actions.get((keys.AGENTS, keys.ACTION))
        per_agent = stacked.unbind(actions.batch_dims)
    else:
        per_agent = [actions.get((a, keys.ACTION)) for a in agents]
    return {
        keys.agent_feature(keys.FEATURE_ACTION, a): v
        for a, v in zip(agents, per_agent, strict=True)
    }


def accepts_flat(method):
    """A policy method of one observation TensorDict that also takes a flat LeRobot batch
    (converted for the policy's ``agents``); a TensorDict it returns for a flat batch comes
    back flat (:func:`to_flat`), anything else as it is."""

    @functools.wraps(method)
    def wrapper(self, obs, *args, **kwargs):
        if not is_flat(obs):
            return method(self, obs, *args, **kwargs)
        out = method(self, from_flat(obs, self.agents), *args, **kwargs)
        return to_flat(out, self.agents) if isinstance(out, TensorDictBase) else out

    return wrapper
