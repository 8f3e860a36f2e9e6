"""Build a policy of any method for a dataset: observation functions, normalisers, σd, heads.

``make_policy(cfg, spec, stats, data)`` is the one place that turns a :class:`PolicyConfig` into
a module; checkpoint loading rebuilds policies through it, so no code is ever unpickled.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict

from mimicd import keys
from mimicd.baselines.bc import BCHead, BCPolicy
from mimicd.baselines.centralized import CentralizedDiffusionPolicy
from mimicd.baselines.magail import GAILPolicy, GeneratorHead
from mimicd.config import PolicyConfig
from mimicd.data.schema import DatasetSpec
from mimicd.data.windows import window_table
from mimicd.observation import ObservationFunction, Part, agent_entry, parts_stats
from mimicd.policy import STATE_KEY, DiffusionHead, DiffusionPolicy, MultiAgentPolicy, Normalizer


def _norm(stats: TensorDict, agents: list[str], parts: list[Part]) -> Normalizer:
    return Normalizer(*parts_stats(stats, agents, parts))


def _range(stats: TensorDict, agents: list[str], parts: list[Part]):
    """Demonstrated (min, max) ``[D]`` of the concatenated feature blocks (``plan_bound``)."""
    return parts_stats(stats, agents, parts, ("min", "max"))


def every_window(
    data: TensorDict, agents: list[str], idx, horizon: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """The action chunks ``[F, H, D]`` of the window at every frame of ``data`` and the states
    ``[F, D]`` they start from, for agent ``idx`` (or a list of them, concatenated along D)."""
    idx = [idx] if isinstance(idx, int) else list(idx)
    table, _ = window_table(data[keys.EPISODE], horizon)  # [F, H]
    actions = torch.cat([agent_entry(data, agents, i, (keys.ACTION,)) for i in idx], -1)
    state = torch.cat([agent_entry(data, agents, i, STATE_KEY) for i in idx], -1)
    return actions[table], state


def measure_sigma_data(head: DiffusionHead, data: TensorDict, agents: list[str], idx) -> float:
    """σd = std of the head's normalised training plans over every window of ``data``.

    ``idx`` is the agent index (or a list of them, for a joint plan).
    """
    actions, state = every_window(data, agents, idx, head.cfg.horizon)
    with torch.no_grad():
        plans = head.clean_plan(actions, state)  # [F, H, D]
    return float(plans.double().std())


def relative_plan_norm(
    dc, data: TensorDict | None, agents: list[str], idx, dims: int
) -> Normalizer:
    """Per-step statistics ``[H, D]`` of the plans' offsets from the current state, over every
    window of ``data`` (``plan_frame="relative"``); placeholders when ``data`` is None (the
    buffers then come from a checkpoint)."""
    h = dc.horizon
    if data is None:
        return Normalizer(torch.zeros(h, dims), torch.ones(h, dims))
    actions, state = every_window(data, agents, idx, h)
    plans = actions.double()  # [F, H, D]
    if dc.inpaint_state:
        plans = torch.cat([state.double().unsqueeze(1), plans[:, : h - 1]], dim=1)
    offsets = plans - state.double().unsqueeze(1)
    return Normalizer(offsets.mean(0), offsets.std(0))


def make_policy(
    cfg: PolicyConfig,
    spec: DatasetSpec,
    stats: TensorDict,
    data: TensorDict | None = None,
    measure: bool = True,
) -> MultiAgentPolicy:
    """A freshly initialised policy of ``cfg.method`` for the agents of ``spec``.

    Args:
        stats: per-agent statistics (:func:`mimicd.data.compute_stats` or ``load_stats``).
        data: the training frames, needed only to measure σd when ``sigma_data`` is None.
        measure: measure σd (False when the weights, σd included, come from a checkpoint).
    """
    agents, dims = spec.agent_names, spec.feature_dims()
    n = len(agents)
    obs_fns = [ObservationFunction(agents, i, cfg.observation, dims) for i in range(n)]
    obs_norms = [_norm(stats, agents, list(f.parts)) for f in obs_fns]
    action_norms = [_norm(stats, agents, [Part(keys.FEATURE_ACTION, i)]) for i in range(n)]
    action_dims = [len(a.action_names) for a in spec.agents]
    state_dims = [len(a.state_names) for a in spec.agents]
    dc = cfg.diffusion
    if cfg.method in ("diffusion", "centralized") and dc.uses_state:
        for a, ds, da in zip(agents, state_dims, action_dims, strict=True):
            if ds != da:
                raise ValueError(
                    f"diffusion.inpaint_state and plan_frame=relative need state dims = action "
                    f"dims, but agent {a} has {ds} state and {da} action dims: set "
                    "--policy.diffusion.inpaint_state=false --policy.diffusion.plan_frame=absolute"
                )
    relative = cfg.method in ("diffusion", "centralized") and dc.plan_frame == "relative"
    if relative and measure and data is None:
        raise ValueError("plan_frame=relative measures plan statistics: no training data given")
    if relative:
        data_ = data if measure else None
        action_norms = [
            relative_plan_norm(dc, data_, agents, i, d) for i, d in enumerate(action_dims)
        ]
    measure = measure and dc.sigma_data is None
    if measure and data is None and cfg.method in ("diffusion", "centralized"):
        raise ValueError("sigma_data is None (measure it) but no training data was given")

    def sigma(head_fn, idx) -> DiffusionHead:
        head = head_fn(1.0 if dc.sigma_data is None else dc.sigma_data)
        if measure:
            head.sigma_data.fill_(measure_sigma_data(head, data, agents, idx))
        return head

    if cfg.method == "diffusion":
        heads = [
            sigma(
                lambda s, i=i: DiffusionHead(
                    dc,
                    obs_norms[i],
                    action_norms[i],
                    s,
                    _range(stats, agents, [Part(keys.FEATURE_ACTION, i)]),
                ),
                i,
            )
            for i in range(n)
        ]
        return DiffusionPolicy(dc, agents, obs_fns, heads)
    if cfg.method == "centralized":
        joint = ObservationFunction(agents, None, cfg.observation, dims)
        joint_parts = [Part(keys.FEATURE_ACTION, i) for i in range(n)]
        joint_norm = _norm(stats, agents, joint_parts)
        if relative:
            joint_norm = relative_plan_norm(dc, data_, agents, list(range(n)), sum(action_dims))
        head = sigma(
            lambda s: DiffusionHead(
                dc,
                _norm(stats, agents, list(joint.parts)),
                joint_norm,
                s,
                _range(stats, agents, joint_parts),
            ),
            list(range(n)),
        )
        return CentralizedDiffusionPolicy(dc, agents, joint, head, action_dims)
    if cfg.method == "bc":
        heads = [BCHead(cfg.bc, obs_norms[i], action_norms[i]) for i in range(n)]
        return BCPolicy(cfg.bc, agents, obs_fns, heads)
    heads = [GeneratorHead(cfg.magail, obs_norms[i], action_norms[i]) for i in range(n)]
    return GAILPolicy(cfg.magail, agents, obs_fns, heads)
