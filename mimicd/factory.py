"""``make_policy``: the one place that turns a :class:`PolicyConfig` into a policy module for a
dataset (observation functions, normalisers, σd, heads). Training builds it here
(:mod:`mimicd.run`), and loading a checkpoint rebuilds it here from the stored config, spec and
statistics, so no code is ever unpickled.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict

from mimicd import keys
from mimicd.baselines.bc import BCHead, BCPolicy
from mimicd.baselines.centralized import CentralizedDiffusionPolicy
from mimicd.baselines.magail import GAILPolicy, GeneratorHead
from mimicd.config import DiffusionConfig, PolicyConfig
from mimicd.data.schema import DatasetSpec
from mimicd.data.windows import window_table
from mimicd.nn.normalizer import Normalizer
from mimicd.observation import ObservationFunction, Part, agent_entry, parts_stats
from mimicd.policy import STATE_KEY, DiffusionHead, DiffusionPolicy, MultiAgentPolicy
from mimicd.replanning import PlanBound

# --- policies ----------------------------------------------------------------------------------


def make_policy(
    cfg: PolicyConfig,
    spec: DatasetSpec,
    stats: TensorDict,
    data: TensorDict | None = None,
    measure: bool = True,
    seed: int | None = None,
) -> MultiAgentPolicy:
    """A freshly initialised policy of ``cfg.method`` for the agents of ``spec``.

    Args:
        stats: per-agent statistics (:func:`mimicd.data.compute_stats` or ``load_stats``).
        data: the training frames, needed to measure σd (when ``sigma_data`` is None) and the
            statistics of relative plans.
        measure: measure them (False when the weights, σd included, come from a checkpoint).
        seed: seeds the global torch RNG the initial weights are drawn from.
    """
    if seed is not None:
        torch.manual_seed(seed)
    agents, n = spec.agent_names, len(spec.agents)
    obs_fns = [
        ObservationFunction(agents, i, cfg.observation, spec.feature_dims()) for i in range(n)
    ]
    obs_norms = [Normalizer(*parts_stats(stats, agents, f.parts)) for f in obs_fns]
    actions = [[Part(keys.FEATURE_ACTION, i)] for i in range(n)]
    if cfg.method == "bc":
        norms = [Normalizer(*parts_stats(stats, agents, a)) for a in actions]
        heads = [BCHead(cfg.bc, o, a) for o, a in zip(obs_norms, norms, strict=True)]
        return BCPolicy(cfg.bc, agents, obs_fns, heads)
    if cfg.method == "magail":
        norms = [Normalizer(*parts_stats(stats, agents, a)) for a in actions]
        heads = [GeneratorHead(cfg.magail, o, a) for o, a in zip(obs_norms, norms, strict=True)]
        return GAILPolicy(cfg.magail, agents, obs_fns, heads)
    dc = cfg.diffusion
    check_plan_dims(dc, spec)
    if measure and data is None and (dc.edm.sigma_data is None or dc.plan_frame == "relative"):
        raise ValueError(
            "a diffusion policy measures σd (edm.sigma_data None) or relative plan statistics "
            "from the training frames, but none were given"
        )
    bounds = [plan_bound(dc, stats, agents, a) for a in actions]
    build = HeadBuilder(dc, stats, agents, data if measure else None, cfg.frame_stride)
    if cfg.method == "diffusion":
        heads = [build(obs_norms[i], actions[i]) for i in range(n)]
        return DiffusionPolicy(dc, agents, obs_fns, heads, bounds)
    joint = ObservationFunction(agents, None, cfg.observation, spec.feature_dims())
    everyone = [p for a in actions for p in a]  # every agent's actions: one joint plan
    head = build(Normalizer(*parts_stats(stats, agents, joint.parts)), everyone)
    dims = [len(a.action_names) for a in spec.agents]
    return CentralizedDiffusionPolicy(dc, agents, joint, head, dims, bounds)


def check_plan_dims(dc: DiffusionConfig, spec: DatasetSpec) -> None:
    """Inpainting and relative plans put states and actions in one plan: equal dims needed."""
    if not dc.uses_state:
        return
    for a in spec.agents:
        if len(a.state_names) != len(a.action_names):
            raise ValueError(
                f"diffusion.inpaint_state and plan_frame=relative need state dims = action "
                f"dims, but agent {a.name} has {len(a.state_names)} state and "
                f"{len(a.action_names)} action dims: set --policy.diffusion.inpaint_state=false "
                "--policy.diffusion.plan_frame=absolute"
            )


def plan_bound(dc: DiffusionConfig, stats: TensorDict, agents: list[str], parts: list[Part]):
    """The :class:`PlanBound` of one agent's actions, or None when ``plan_bound`` is off."""
    margin = dc.execution.plan_bound
    if margin is None:
        return None
    return PlanBound(*parts_stats(stats, agents, parts, ("min", "max")), margin)


class HeadBuilder:
    """Builds :class:`DiffusionHead` s: normalisers from the statistics, and, with training
    ``data``, σd and relative-plan statistics measured over every window."""

    def __init__(
        self,
        dc: DiffusionConfig,
        stats,
        agents: list[str],
        data: TensorDict | None,
        stride: int = 1,
    ):
        self.dc, self.stats, self.agents, self.data = dc, stats, agents, data
        self.stride = stride

    def __call__(self, obs_norm: Normalizer, parts: list[Part]) -> DiffusionHead:
        idx = [p.agent for p in parts]  # whose actions make up the plan (several: centralized)
        windows = self.windows(idx) if self.data is not None else None
        action_norm = Normalizer(*parts_stats(self.stats, self.agents, parts))
        if self.dc.plan_frame == "relative":
            action_norm = self.relative_norm(windows, action_norm.mean.shape[-1])
        sigma_data = self.dc.edm.sigma_data
        head = DiffusionHead(
            self.dc, obs_norm, action_norm, 1.0 if sigma_data is None else sigma_data
        )
        if sigma_data is None and windows is not None:
            head.sigma_data.fill_(self.measure_sigma_data(head, windows))
        return head

    def windows(self, idx: list[int]) -> tuple[torch.Tensor, torch.Tensor]:
        """The action chunks ``[F, H, D]`` of the window at every frame and the states ``[F, D]``
        they start from, of agents ``idx`` concatenated along D."""
        table, _ = window_table(self.data[keys.EPISODE], self.dc.horizon, self.stride)  # [F, H]
        actions = torch.cat(
            [agent_entry(self.data, self.agents, i, (keys.ACTION,)) for i in idx], -1
        )
        state = torch.cat([agent_entry(self.data, self.agents, i, STATE_KEY) for i in idx], -1)
        return actions[table], state

    def measure_sigma_data(self, head: DiffusionHead, windows) -> float:
        """σd = std of the head's normalised training plans over every window (:meth:`windows`)."""
        actions, state = windows
        with torch.no_grad():
            plans = head.clean_plan(actions, state)  # [F, H, D]
        return float(plans.double().std())

    def relative_norm(self, windows, dims: int) -> Normalizer:
        """Per-step statistics ``[H, D]`` of the plans' offsets from the current state over every
        window (``plan_frame="relative"``); placeholders without data (a checkpoint holds them)."""
        h = self.dc.horizon
        if windows is None:
            return Normalizer(torch.zeros(h, dims), torch.ones(h, dims))
        actions, state = windows
        plans = actions.double()  # [F, H, D]
        if self.dc.inpaint_state:
            plans = torch.cat([state.double().unsqueeze(1), plans[:, : h - 1]], dim=1)
        offsets = plans - state.double().unsqueeze(1)
        return Normalizer(offsets.mean(0), offsets.std(0))
