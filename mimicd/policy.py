"""Multi-agent policies with decentralized execution, and MIMIC-D's per-agent diffusion heads.

Every method (MIMIC-D, Vanilla, BC, MA-GAIL, the centralized reference) shares LeRobot's policy
API through :class:`MultiAgentPolicy`:

=============================  ===========================================================
``forward(batch)``             TensorDict of ``loss_<agent>`` terms and ``loss`` = their sum
``predict_action_chunk(obs)``  every agent's next plan of actions, ``[B, h', D]`` per agent
``select_action(obs)``         one action per agent; agent i replans from its own observation
                               when its queue is empty (plan, execute h steps, replan)
``reset(seed)``                empty the queues, reseed each agent's own noise generator
=============================  ===========================================================

``batch`` holds training windows (:class:`mimicd.data.WindowSampler`): batch ``[B]`` for
time-aligned joint windows, or ``[N, B]`` for independent per-agent draws, where row i is agent
i's own batch (the official code's choice). ``obs`` is a TensorDict in the dataset's layout
(``("agents", "observation", "state")`` ``[B, N, D]`` or per-agent groups), e.g. an environment's
observation at one time step.

Decentralization is structural: agent i's plan is computed from ``ObservationFunction`` i alone,
by head i, with agent i's own generator; nothing is shared between agents at execution time.
"""

from __future__ import annotations

from collections import deque

import torch
from tensordict import TensorDict
from torch import nn

from mimicd import edm, keys
from mimicd.config import DiffusionConfig
from mimicd.nn.dit import DiT, DiTConfig
from mimicd.observation import ObservationFunction, agent_entry, perturb_states

STATE_KEY = (keys.OBSERVATION, keys.STATE)


class Normalizer(nn.Module):
    """Per-dim ``(x − mean) / std`` with the statistics held as buffers (saved in checkpoints)."""

    def __init__(self, mean: torch.Tensor, std: torch.Tensor, eps: float = 1e-6):
        super().__init__()
        std = torch.where(std < eps, torch.ones_like(std), std)  # constant dims pass through
        self.register_buffer("mean", mean.detach().float().clone())
        self.register_buffer("std", std.detach().float().clone())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean) / self.std

    def unnormalize(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.std + self.mean


class MultiAgentPolicy(nn.Module):
    """Base of every method: agent bookkeeping, the summed loss, action queues, noise generators.

    Subclasses implement :meth:`agent_loss` (a dict of scalar terms for agent i; or
    :meth:`losses` for terms shared between agents) and :meth:`plan` (agent i's plan
    ``[B, h', D]`` from an observation TensorDict).
    """

    def __init__(self, agents: list[str], obs_fns: list[ObservationFunction], n_action_steps: int):
        super().__init__()
        self.agents = list(agents)
        self.obs_fns = obs_fns
        self.n_action_steps = n_action_steps
        self._queues: list[deque] = [deque() for _ in agents]
        self._generators: list[torch.Generator] | None = None

    @property
    def device(self) -> torch.device:
        return next(self.buffers()).device

    # -- training --------------------------------------------------------------------------
    def agent_loss(self, i: int, batch: TensorDict, generator=None) -> dict[str, torch.Tensor]:
        raise NotImplementedError

    def losses(self, batches: list[TensorDict], generator=None) -> dict[str, torch.Tensor]:
        """Every loss term, from each agent's own batch (override for shared terms)."""
        terms: dict[str, torch.Tensor] = {}
        for i, b in enumerate(batches):
            terms.update(self.agent_loss(i, b, generator))
        return terms

    def forward(self, batch: TensorDict, generator: torch.Generator | None = None) -> TensorDict:
        """Joint loss: ``loss_<agent>`` per agent (plus shared terms) and ``loss`` = their sum."""
        batches = [self.agent_batch(batch, i) for i in range(len(self.agents))]
        terms = self.losses(batches, generator)
        loss = sum(terms.values())  # Σ over every term: no agent can be dropped
        return TensorDict({**terms, "loss": loss}, batch_size=[])

    def agent_batch(self, batch: TensorDict, i: int) -> TensorDict:
        """Agent i's training windows: the batch itself, or row i of independent draws."""
        if batch.batch_dims == 2:
            if batch.batch_size[0] != len(self.agents):
                raise ValueError(
                    f"independent per-agent batches need batch [N={len(self.agents)}, B], got "
                    f"{list(batch.batch_size)}"
                )
            return batch[i]
        return batch

    # -- execution -------------------------------------------------------------------------
    def plan(self, i: int, obs: TensorDict, generator=None) -> torch.Tensor:
        raise NotImplementedError

    def plan_agents(self, obs: TensorDict, agents: list[int]) -> dict[int, torch.Tensor]:
        """Plans of the given agents (each from its own observation and generator)."""
        gens = self._generators or [None] * len(self.agents)
        return {i: self.plan(i, obs, gens[i]) for i in agents}

    @torch.no_grad()
    def predict_action_chunk(self, obs: TensorDict) -> TensorDict:
        """Every agent's plan, packed like the dataset's actions: ``("agents", "action")``
        ``[B, N, h', D]`` (stacked layout) or ``(<agent>, "action")`` ``[B, h', D]``."""
        plans = self.plan_agents(obs, list(range(len(self.agents))))
        return self._pack(obs, [plans[i] for i in range(len(self.agents))])

    @torch.no_grad()
    def select_action(self, obs: TensorDict) -> TensorDict:
        """One action per agent (``[B, N, D]`` or ``[B, D]`` per group); receding horizon."""
        empty = [i for i, q in enumerate(self._queues) if not q]
        if empty:
            for i, plan in self.plan_agents(obs, empty).items():
                self._queues[i].extend(plan[:, : self.n_action_steps].unbind(1))
        return self._pack(obs, [q.popleft() for q in self._queues])

    def compile_planner(self, enable: bool = True) -> None:
        """Compile every diffusion head's denoiser for planning (see
        :meth:`DiffusionHead.compile_planner`); methods without one plan eagerly."""
        for m in self.modules():
            if isinstance(m, DiffusionHead):
                m.compile_planner(enable)

    def reset(self, seed: int | None = None) -> None:
        """Clear the action queues and the plans diffusion heads keep for warm starts; with
        ``seed``, give agent i its own generator (seed, i)."""
        for q in self._queues:
            q.clear()
        for m in self.modules():
            if isinstance(m, DiffusionHead):
                m.forget()
        if seed is None:
            self._generators = None
            return
        self._generators = []
        for i in range(len(self.agents)):
            g = torch.Generator(self.device)
            g.manual_seed(seed * 1_000_003 + i)
            self._generators.append(g)

    def _pack(self, obs: TensorDict, values: list[torch.Tensor]) -> TensorDict:
        b = obs.batch_size
        if keys.AGENTS in obs.keys():
            stacked = torch.stack(values, dim=len(b))  # [*B, N, ...]
            group = TensorDict({keys.ACTION: stacked}, batch_size=[*b, len(values)])
            return TensorDict({keys.AGENTS: group}, batch_size=b)
        return TensorDict(
            {(a, keys.ACTION): v for a, v in zip(self.agents, values, strict=True)}, batch_size=b
        )


class DiffusionHead(nn.Module):
    """One agent's conditional EDM denoiser over its plan, with its own normalisers and σd.

    The plan is the agent's next ``H`` actions, or with ``inpaint_state`` its current state
    followed by its next ``H − 1`` actions (state normalised with the action statistics: in the
    navigation tasks both are positions).

    ``plan_frame="absolute"`` (the official choice) normalises the plan per dim with the
    dataset's action statistics. ``"relative"`` subtracts the current state first and
    normalises each plan step with its own statistics (``action_norm`` then holds ``[H, D]``):
    the next waypoint, a step of about 0.25 in a 20-unit swap world, is resolved at unit scale
    instead of 1/25 of it. On the official swap demos, 1,000 training steps give a teacher-forced
    next-waypoint error of 0.07 (relative) against 0.46 (absolute), for a demonstrated step of
    0.23 (``benchmarks/next_waypoint.py``; ``benchmarks/README.md``).
    """

    def __init__(
        self,
        cfg: DiffusionConfig,
        obs_norm: Normalizer,
        action_norm: Normalizer,
        sigma_data: float,
        action_range: tuple[torch.Tensor, torch.Tensor] | None = None,
    ):
        super().__init__()
        self.cfg = cfg
        self.obs_norm, self.action_norm = obs_norm, action_norm
        self.register_buffer("sigma_data", torch.tensor(float(sigma_data)))
        # demonstrated min and max of each raw action dim [D] (plan_bound); rebuilt from the
        # dataset stats with the head, so not part of its weights
        low, high = action_range if action_range is not None else (None, None)
        self.register_buffer("action_low", low, persistent=False)
        self.register_buffer("action_high", high, persistent=False)
        self._compiled = None  # the compiled planner's denoiser (compile_planner)
        self._previous = None  # the last plan, kept for a warm start (warm_start_sigma)
        self._noise = None  # the last plan's starting noise (noise_persistence)
        d = cfg.denoiser
        self.net = DiT(
            DiTConfig(
                action_dim=action_norm.mean.shape[-1],
                obs_dim=obs_norm.mean.numel(),
                horizon=cfg.horizon,
                width=d.width,
                depth=d.depth,
                heads=d.heads,
                mlp_ratio=d.mlp_ratio,
                obs_token_width=d.obs_token_width,
                obs_embedding=d.obs_embedding,
                dropout=d.dropout,
            )
        )

    def clean_plan(self, actions: torch.Tensor, state: torch.Tensor | None) -> torch.Tensor:
        """Normalised training plan ``[B, H, D]`` from raw actions ``[B, H, D]`` and state."""
        if self.cfg.inpaint_state:
            actions = torch.cat([state.unsqueeze(1), actions[:, : self.cfg.horizon - 1]], dim=1)
        if self.cfg.plan_frame == "relative":
            actions = actions - state.unsqueeze(1)
        return self.action_norm(actions)

    def raw_plan(self, x: torch.Tensor, state: torch.Tensor | None) -> torch.Tensor:
        """Inverse of :meth:`clean_plan` on a normalised plan ``[B, H, D]``."""
        actions = self.action_norm.unnormalize(x)
        if self.cfg.plan_frame == "relative":
            actions = actions + state.unsqueeze(1)
        return actions

    def loss(
        self,
        obs: torch.Tensor,
        actions: torch.Tensor,
        is_pad: torch.Tensor,
        state: torch.Tensor | None,
        generator: torch.Generator | None = None,
    ) -> torch.Tensor:
        """Mean EDM loss (+ endpoint term) of raw ``obs`` [B, Do], ``actions`` [B, H, D]."""
        cfg = self.cfg
        x0 = self.clean_plan(actions, state)  # [B, H, D]
        mask = ~is_pad
        if cfg.inpaint_state:
            mask = torch.cat([torch.ones_like(mask[:, :1]), mask[:, : cfg.horizon - 1]], dim=1)
        o = self.obs_norm(obs)  # [B, Do]
        keep = None
        if self.training and cfg.condition_dropout > 0:
            u = torch.rand(o.shape, generator=generator, device=o.device)
            keep = u >= cfg.condition_dropout  # [B, Do]

        tokens_only = cfg.condition_dropout_mode == "token"

        def net(x, c_noise, obs_):
            return self.net(x, c_noise, obs_, keep, tokens_only)

        sd = self.sigma_data
        d, sigma = edm.training_denoise(net, x0, o, sd, generator, cfg.P_mean, cfg.P_std)
        loss = edm.loss_weight(sigma, sd) * edm.masked_mse((d - x0) ** 2, mask)  # [B]
        if cfg.inpaint_state and cfg.endpoint_loss_weight > 0:
            loss = loss + cfg.endpoint_loss_weight * ((d[:, 0] - x0[:, 0]) ** 2).mean(-1)
        return loss.mean()

    def compile_planner(self, enable: bool = True) -> None:
        """Plan through a ``torch.compile``-d denoiser (Inductor, weights frozen into the graph
        as constants at the first plan, C++ wrapper): for inference with final weights only.
        Training, or any call with gradients enabled, keeps using the eager network. Calling it
        again is a no-op; ``enable=False`` goes back to eager planning. Each new batch size
        compiles once (seconds)."""
        if not enable:
            self._compiled = None
            return
        if self._compiled is not None:
            return
        options = {"freezing": True, "cpp_wrapper": True}
        self._compiled = torch.compile(self.net.forward_embedded, options=options, dynamic=False)

    def _denoiser(self):
        if self._compiled is not None and not self.training and not torch.is_grad_enabled():
            return self._compiled
        return self.net.forward_embedded

    def guided_net(self, obs: torch.Tensor):
        """F for sampling given normalised ``obs``: conditional, or classifier-free guided when
        ``guidance_scale`` ≠ 1. The observation is embedded once per plan, not once per step."""
        e = self.net.obs_embed(obs)  # [B, W]
        w = self.cfg.guidance_scale
        f = self._denoiser()
        if w == 1:
            return lambda x, c_noise, _obs: f(x, c_noise, e)
        drop = torch.zeros(obs.shape, dtype=torch.bool, device=obs.device)
        e_u = self.net.obs_embed(obs, drop)  # every scalar dropped: the unconditional model

        def net(x, c_noise, _obs):
            f_u = f(x, c_noise, e_u)
            return f_u + w * (f(x, c_noise, e) - f_u)

        return net

    def forget(self) -> None:
        """Drop the plan kept for a warm start and the kept sampler noise: the next plan
        starts from a fresh draw."""
        self._previous = None
        self._noise = None

    def _correlated_noise(self, batch: int, generator, device) -> torch.Tensor | None:
        """The standard-normal noise this plan starts from under ``noise_persistence`` ρ > 0:
        ρ·z + √(1 − ρ²)·ε, with z the previous plan's (kept until :meth:`forget`, or until the
        batch of episodes changes) and ε drawn from ``generator``; the first plan takes ε.
        None when the setting is off: the sampler draws its own."""
        rho = self.cfg.noise_persistence
        if rho == 0:
            return None
        shape = (batch, self.cfg.horizon, self.action_norm.mean.shape[-1])
        kept = self._noise if self._noise is not None and self._noise.shape == shape else None
        if kept is not None and rho == 1:
            return kept
        eps = torch.randn(shape, generator=generator, device=device)
        if kept is not None:
            eps = rho * kept + (1 - rho**2) ** 0.5 * eps
        self._noise = eps
        return eps

    def _warm_start(self, batch: int) -> torch.Tensor | None:
        """The kept plan ``[B, h', D]`` after its first h actions were executed, padded by
        holding its last action to the ``H`` actions of a training plan; None without one (or
        for another batch of episodes)."""
        plan = self._previous
        if plan is None or plan.shape[0] != batch:
            return None
        rest = plan[:, self.cfg.n_action_steps :]
        pad = self.cfg.horizon - rest.shape[1]
        return torch.cat([rest, rest[:, -1:].expand(-1, pad, -1)], dim=1)

    def bound(self, actions: torch.Tensor) -> torch.Tensor:
        """Raw actions ``[B, H, D]`` clamped to the demonstrated range widened by
        ``plan_bound`` × its span on each side; unchanged when ``plan_bound`` is None."""
        m = self.cfg.plan_bound
        if m is None:
            return actions
        if self.action_low is None:
            raise ValueError(
                "plan_bound needs the demonstrated action range: build the head "
                "through mimicd.factory.make_policy"
            )
        span = self.action_high - self.action_low
        return torch.clamp(actions, self.action_low - m * span, self.action_high + m * span)

    def sample(self, obs: torch.Tensor, state: torch.Tensor | None, generator=None) -> torch.Tensor:
        """Raw actions ``[B, plan_actions, D]`` for raw observations ``[B, Do]``.

        With ``warm_start_sigma`` > 0 the plan starts from this head's previous plan (see
        :meth:`_warm_start`; :meth:`forget` drops it), and is kept for the next one. With
        ``noise_persistence`` ρ > 0 its starting noise is correlated with the previous plan's;
        with ``plan_bound`` the plan is clamped by :meth:`bound`."""
        cfg = self.cfg
        o = self.obs_norm(obs)
        inpaint = None
        if cfg.inpaint_state:  # the plan's first step is the current state, as in training
            held = state.unsqueeze(1).expand(-1, cfg.horizon, -1)  # a plan that stays put
            inpaint = self.clean_plan(held, state)[:, 0]
        sigmas = edm.karras_sigmas(cfg.num_inference_steps, cfg.sigma_min, cfg.sigma_max, cfg.rho)
        x_init, previous = None, None
        if cfg.warm_start_sigma > 0:
            previous = self._warm_start(obs.shape[0])
        if previous is not None:
            sigmas = edm.warm_sigmas(sigmas, cfg.warm_start_sigma)
            x_init = self.clean_plan(previous, state)
        x = edm.sample(
            self.guided_net(o),
            o,
            (cfg.horizon, self.action_norm.mean.shape[-1]),
            self.sigma_data,
            generator=generator,
            method=cfg.sampler,
            inpaint=inpaint,
            sigmas=sigmas,
            x_init=x_init,
            noise=self._correlated_noise(obs.shape[0], generator, obs.device),
        )
        actions = self.bound(self.raw_plan(x, state))  # [B, H, D]
        plan = actions[:, 1:] if cfg.inpaint_state else actions
        if cfg.warm_start_sigma > 0:
            self._previous = plan
        return plan


class DiffusionPolicy(MultiAgentPolicy):
    """MIMIC-D (and Vanilla diffusion): one :class:`DiffusionHead` per agent, trained jointly.

    The two methods differ only in the observation functions (DESIGN.md §1).
    """

    def __init__(
        self,
        cfg: DiffusionConfig,
        agents: list[str],
        obs_fns: list[ObservationFunction],
        heads: list[DiffusionHead],
    ):
        super().__init__(agents, obs_fns, cfg.n_action_steps)
        self.cfg = cfg
        self.heads = nn.ModuleList(heads)

    def agent_loss(self, i, batch, generator=None):
        if self.training and self.cfg.state_noise > 0:
            batch = perturb_states(batch, self.agents, self.cfg.state_noise, generator)
        state = agent_entry(batch, self.agents, i, STATE_KEY) if self.cfg.uses_state else None
        loss = self.heads[i].loss(
            self.obs_fns[i](batch),
            agent_entry(batch, self.agents, i, (keys.ACTION,)),
            agent_entry(batch, self.agents, i, (keys.ACTION_IS_PAD,)),
            state,
            generator,
        )
        return {f"loss_{self.agents[i]}": loss}

    def plan(self, i, obs, generator=None):
        state = agent_entry(obs, self.agents, i, STATE_KEY) if self.cfg.uses_state else None
        return self.heads[i].sample(self.obs_fns[i](obs), state, generator)
