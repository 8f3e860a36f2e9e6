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

from pathlib import Path

import torch
from tensordict import TensorDict
from torch import nn

from mimicd import edm, keys
from mimicd.config import DiffusionConfig
from mimicd.nn.dit import DiT
from mimicd.nn.normalizer import Normalizer
from mimicd.observation import ObservationFunction, agent_entry, perturb_states
from mimicd.replanning import ActionQueues, PlanBound

STATE_KEY = (keys.OBSERVATION, keys.STATE)


class MultiAgentPolicy(nn.Module):
    """Base of every method: agent bookkeeping, the summed loss, action queues, noise generators.

    Subclasses implement :meth:`agent_loss` (a dict of scalar terms for agent i; or
    :meth:`losses` for terms shared between agents) and :meth:`plan` (agent i's plan
    ``[B, h', D]`` from an observation TensorDict). ``bounds`` (one
    :class:`~mimicd.replanning.PlanBound` or None per agent) clamp every plan before it is
    queued.
    """

    def __init__(
        self,
        agents: list[str],
        obs_fns: list[ObservationFunction],
        n_action_steps: int,
        bounds: list[PlanBound | None] | None = None,
    ):
        super().__init__()
        self.agents = list(agents)
        self.obs_fns = obs_fns
        self.queues = ActionQueues(len(agents), n_action_steps)
        bounds = bounds or [None] * len(agents)
        self.bounds = nn.ModuleList(b if b is not None else nn.Identity() for b in bounds)
        self._generators: list[torch.Generator] | None = None

    @classmethod
    def from_pretrained(
        cls,
        path_or_repo_id: str | Path,
        ema: bool = True,
        device: str | torch.device = "cpu",
        revision: str | None = None,
    ) -> MultiAgentPolicy:
        """A trained policy from a pretrained-policy folder (:mod:`mimicd.pretrained`), a run
        folder or checkpoint, or a Hugging Face Hub repo id (``USER/NAME`` that is not a local
        path, or ``hf:USER/NAME``; downloaded once into the HF cache, then loaded from it)."""
        from mimicd.downloads import HUB_PREFIX, pull_policy
        from mimicd.errors import HubError
        from mimicd.run import load_policy

        text = str(path_or_repo_id)
        path = Path(text)
        if text.startswith(HUB_PREFIX):
            path = pull_policy(text.removeprefix(HUB_PREFIX), revision)
        elif not path.exists():
            try:
                path = pull_policy(text, revision)
            except (HubError, ValueError) as e:
                raise HubError(f"{text} is not a local folder or file; as a Hub repo: {e}") from e
        return load_policy(path, ema=ema, device=device)[0]

    def save_pretrained(self, directory: str | Path) -> Path:
        """Write this policy as a pretrained-policy folder (:mod:`mimicd.pretrained`): its
        weights as they are now, with the run and data it came from and a model card.

        A policy knows where it came from when it was loaded (:func:`mimicd.run.load_policy`,
        :meth:`from_pretrained`) or is being trained (its trainer's ``policy``, or
        ``ema.module`` for the averaged weights; the step is the last checkpoint's)."""
        from mimicd.pretrained import save_pretrained

        origin = getattr(self, "origin", None)
        if origin is None:
            raise ValueError(
                "this policy was built, not loaded or trained, so nothing records its run and "
                "data: load it with mimicd.run.load_policy, or export its run with "
                "recipes/export.py"
            )
        return save_pretrained(directory, self.state_dict(), origin)

    @property
    def n_action_steps(self) -> int:
        """h, the plan steps each agent executes before it replans."""
        return self.queues.n_action_steps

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

    def _bounded_plans(self, obs: TensorDict, agents: list[int]) -> dict[int, torch.Tensor]:
        return {i: self.bounds[i](p) for i, p in self.plan_agents(obs, agents).items()}

    @torch.no_grad()
    def predict_action_chunk(self, obs: TensorDict) -> TensorDict:
        """Every agent's plan, packed like the dataset's actions: ``("agents", "action")``
        ``[B, N, h', D]`` (stacked layout) or ``(<agent>, "action")`` ``[B, h', D]``."""
        plans = self._bounded_plans(obs, list(range(len(self.agents))))
        return self._pack(obs, [plans[i] for i in range(len(self.agents))])

    @torch.no_grad()
    def select_action(self, obs: TensorDict) -> TensorDict:
        """One action per agent (``[B, N, D]`` or ``[B, D]`` per group); receding horizon."""
        everyone = list(range(len(self.agents)))
        return self._pack(obs, self.select_agent_actions(obs, everyone))

    @torch.no_grad()
    def select_agent_actions(self, obs: TensorDict, agents: list[int]) -> list[torch.Tensor]:
        """:meth:`select_action` for some agents only (the others plan nothing and their queues
        are untouched): each one's next action ``[B, D]``, in the order of ``agents``. A person
        driving one agent beside the policies (``recipes/teleop.py --policy``) uses it."""
        empty = [i for i in self.queues.empty() if i in agents]
        if empty:
            for i, plan in self._bounded_plans(obs, empty).items():
                self.queues.push(i, plan)
        return self.queues.pop(agents)

    def compile_planner(self, enable: bool = True) -> None:
        """Compile every diffusion head's denoiser for planning (see
        :meth:`DiffusionHead.compile_planner`); methods without one plan eagerly."""
        for m in self.modules():
            if isinstance(m, DiffusionHead):
                m.compile_planner(enable)

    def reset(self, seed: int | None = None) -> None:
        """Clear the action queues; with ``seed``, give agent i its own generator (seed, i)."""
        self.queues.clear()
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
    the next waypoint, a small step in the scene's units, is resolved at unit scale.
    """

    def __init__(
        self, cfg: DiffusionConfig, obs_norm: Normalizer, action_norm: Normalizer, sigma_data: float
    ):
        super().__init__()
        self.cfg = cfg
        self.obs_norm, self.action_norm = obs_norm, action_norm
        self.action_dim = action_norm.mean.shape[-1]
        self.register_buffer("sigma_data", torch.tensor(float(sigma_data)))
        self.net = DiT(cfg.network, self.action_dim, obs_norm.mean.numel(), cfg.horizon)
        self._planner = None  # a torch.compile-d denoiser for planning (compile_planner)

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
        cfg, lc = self.cfg, self.cfg.loss
        y = self.clean_plan(actions, state)  # [B, H, D]
        mask = ~is_pad
        if cfg.inpaint_state:  # the first plan step is the (never padded) current state
            mask = torch.cat([torch.ones_like(mask[:, :1]), mask[:, : cfg.horizon - 1]], dim=1)
        o = self.obs_norm(obs)  # [B, Do]
        keep = None
        if self.training and lc.condition_dropout > 0:
            u = torch.rand(o.shape, generator=generator, device=o.device)
            keep = u >= lc.condition_dropout  # [B, Do]

        def net(x, c_noise, obs_):
            return self.net(x, c_noise, obs_, keep)

        e = cfg.edm
        loss, d = edm.edm_loss(net, y, o, self.sigma_data, generator, mask, e.P_mean, e.P_std)
        if cfg.inpaint_state and lc.endpoint_loss_weight > 0:
            loss = loss + lc.endpoint_loss_weight * endpoint_loss(d, y)
        return loss.mean()

    def compile_planner(self, enable: bool = True) -> None:
        """Plan through a ``torch.compile``-d denoiser (Inductor, weights frozen into the graph
        as constants at the first plan, C++ wrapper): for inference with final weights only.
        Training, or any call with gradients enabled, keeps using the eager network. Calling it
        again is a no-op; ``enable=False`` goes back to eager planning. Each new batch size
        compiles once (seconds)."""
        if not enable:
            self._planner = None
        elif self._planner is None:
            options = {"freezing": True, "cpp_wrapper": True}
            self._planner = torch.compile(self.net.forward_embedded, options=options, dynamic=False)

    def conditioned(self, obs: torch.Tensor) -> edm.Net:
        """F for sampling given normalised ``obs`` [B, Do]: the conditional network, or
        classifier-free guided when ``guidance_scale`` ≠ 1. The observation is embedded once
        per plan, not once per sampler step."""
        f = self.net.forward_embedded
        if self._planner is not None and not self.training and not torch.is_grad_enabled():
            f = self._planner
        e = self.net.obs_embed(obs)  # [B, W]

        def cond(x, c_noise, _obs):
            return f(x, c_noise, e)

        w = self.cfg.execution.guidance_scale
        if w == 1:
            return cond
        e_u = self.net.obs_embed(obs, torch.zeros(obs.shape, dtype=torch.bool, device=obs.device))
        return edm.guided(cond, lambda x, c_noise, _obs: f(x, c_noise, e_u), w)

    def sample(self, obs: torch.Tensor, state: torch.Tensor | None, generator=None) -> torch.Tensor:
        """Raw actions ``[B, plan_actions, D]`` for raw observations ``[B, Do]``: noise ->
        sampler (first step inpainted with the current state) -> unnormalise."""
        cfg, e, ex = self.cfg, self.cfg.edm, self.cfg.execution
        o = self.obs_norm(obs)
        inpaint = None
        if cfg.inpaint_state:  # the plan's first step is the current state, as in training
            held = state.unsqueeze(1).expand(-1, cfg.horizon, -1)  # a plan that stays put
            inpaint = self.clean_plan(held, state)[:, 0]
        sigmas = edm.karras_sigmas(ex.num_inference_steps, e.sigma_min, e.sigma_max, e.rho)
        shape = (cfg.horizon, self.action_dim)
        x = edm.sample(
            self.conditioned(o), o, shape, self.sigma_data, sigmas, generator, ex.sampler, inpaint
        )
        actions = self.raw_plan(x, state)  # [B, H, D]
        return actions[:, 1:] if cfg.inpaint_state else actions


def endpoint_loss(denoised: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """MIMIC-D's endpoint term: the squared error of the denoised first plan step (the
    inpainted current state), mean over dims: ``[B]``."""
    return ((denoised[:, 0] - y[:, 0]) ** 2).mean(-1)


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
        bounds: list[PlanBound | None] | None = None,
    ):
        super().__init__(agents, obs_fns, cfg.n_action_steps, bounds)
        self.cfg = cfg
        self.heads = nn.ModuleList(heads)

    def agent_loss(self, i, batch, generator=None):
        if self.training and self.cfg.loss.state_noise > 0:
            batch = perturb_states(batch, self.agents, self.cfg.loss.state_noise, generator)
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
