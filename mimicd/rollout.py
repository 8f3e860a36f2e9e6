"""Decentralized receding-horizon execution of any method, batched over E episodes.

At every step each agent builds its own observation from the environment's state (its
observation function), and, when its action queue is empty, samples a plan from its own head
with its own noise generator and queues the first h actions (``policy.select_action``). One call
plans for all E episodes at once, per agent. The same executor runs MIMIC-D, Vanilla, BC,
MA-GAIL and the centralized reference; only the centralized one shares anything (by design).
:class:`Actor` is that executor as TorchRL's ``EnvBase.rollout`` calls it, in every environment
(the two-arm lift's episodes too, :mod:`mimicd.lift_evaluation`).

``tracking="env"`` executes each waypoint with the environment's dynamics (speed-limited single
integrator, or unicycle); ``"perfect"`` moves the agent exactly to its waypoint, as the official
evaluation does (it has no simulator).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase
from tqdm.auto import tqdm

from mimicd import keys
from mimicd.config import EnvRolloutConfig
from mimicd.envs.navigation import NavigationEnv
from mimicd.envs.tasks import make_env, task_config
from mimicd.hardware import autocast, resolve_amp, resolve_compile
from mimicd.policy import MultiAgentPolicy


def make_eval_env(env: str, seed: int, cfg: EnvRolloutConfig, device="cpu") -> NavigationEnv:
    """The batched environment ``env`` of ``cfg.n_episodes`` episodes, starts drawn by ``seed``."""
    perfect = {"max_step": 1e9, "dynamics": "integrator"} if cfg.tracking == "perfect" else {}
    return make_env(env, cfg.n_episodes, cfg.convention, device, seed, **perfect)


def rollout_bytes(policy: MultiAgentPolicy, env_name: str, n_episodes: int) -> int:
    """A generous estimate of a rollout's peak memory: every step's states kept for the
    trajectories, and the planner's activations at batch ``n_episodes`` (its widest layer,
    over its horizon, a few times over)."""
    steps = task_config(env_name).steps
    widest = max((max(p.shape) for p in policy.parameters() if p.ndim == 2), default=1)
    horizon = getattr(getattr(policy, "cfg", None), "horizon", 32)
    per_agent = steps * 2 * 4 * 3 + horizon * widest * 4 * 8
    return n_episodes * len(policy.agents) * per_agent


def check_rollout_memory(policy, env_name: str, n_episodes: int) -> None:
    """Refuse, before anything is allocated, a rollout that would need more than half of this
    machine's memory: the episodes of one seed run at once."""
    need = rollout_bytes(policy, env_name, n_episodes)
    have = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    if need > have // 2:
        fits = max(n_episodes * (have // 2) // need, 1)
        raise ValueError(
            f"--rollout.n_episodes {n_episodes}: one seed's episodes run at once, and would need "
            f"about {need / 2**30:.1f} GiB of this machine's {have / 2**30:.0f} GiB; run at most "
            f"about {fits} episodes per seed, and more seeds"
        )


class Actor:
    """A multi-agent policy as TorchRL's ``EnvBase.rollout`` calls it: the one executor of every
    environment. Each call, every agent acts from its own observation
    (:meth:`~mimicd.policy.MultiAgentPolicy.select_action`) in the resolved precision ``amp``,
    and the actions go into the environment's action keys. An environment without a batch (the
    lift: one episode) is planned as a batch of one. ``seconds`` sums the planning time;
    ``on_step(td)`` runs after each call (a progress bar)."""

    def __init__(self, policy: MultiAgentPolicy, env: EnvBase, amp: str, on_step=None):
        self.policy, self.action_keys, self.on_step = policy, list(env.action_keys), on_step
        self.precision = autocast(amp, policy.device)
        self.seconds = 0.0

    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        t = time.perf_counter()
        with self.precision:
            out = self.policy.select_action(td if td.batch_dims else td.unsqueeze(0))
        self.seconds += time.perf_counter() - t
        for key in self.action_keys:
            action = out[key].float()
            td[key] = action if td.batch_dims else action[0]
        if self.on_step is not None:
            self.on_step(td)
        return td


@torch.no_grad()
def rollout(
    policy: MultiAgentPolicy, env_name: str, seed: int, cfg: EnvRolloutConfig
) -> dict[str, np.ndarray]:
    """Run ``policy`` decentralized in ``env_name`` (swap | road) with starts and every agent's
    noise drawn from ``seed``; returns ``trajs`` ``(E, N, T, 2)``, the ``goals`` ``(E, N, 2)``,
    the ``actions`` each agent commanded ``(E, N, T - 1, D)`` and ``seconds`` (wall time of the
    loop)."""
    device = policy.device
    check_rollout_memory(policy, env_name, cfg.n_episodes)
    env = make_eval_env(env_name, seed, cfg, device)
    policy.eval()
    policy.compile_planner(resolve_compile(cfg.compile, device, "plan"))
    policy.reset(seed=seed)
    td = env.reset()
    steps = env.cfg.steps
    bar = tqdm(total=steps - 1, disable=not cfg.progress, desc=f"rollout {env_name} seed {seed}")
    actor = Actor(policy, env, resolve_amp(cfg.amp, device), on_step=lambda _: bar.update())
    t0 = time.perf_counter()
    with bar:
        out = env.rollout(
            steps - 1, actor, auto_reset=False, tensordict=td, break_when_any_done=False
        )
    seconds = time.perf_counter() - t0
    state = (keys.AGENTS, keys.OBSERVATION, keys.STATE)
    trajs = torch.cat([out[state][:, :1], out[("next", *state)]], dim=1)  # [E, T, N, 2]
    actions = out[keys.AGENTS, keys.ACTION]  # [E, T - 1, N, D]: what each agent commanded
    return {
        "trajs": trajs.transpose(1, 2).contiguous().cpu().numpy(),  # [E, N, T, 2]
        "goals": out["next", keys.AGENTS, keys.OBSERVATION, keys.GOAL][:, -1].cpu().numpy(),
        "actions": actions.transpose(1, 2).contiguous().cpu().numpy(),  # [E, N, T - 1, D]
        "seconds": np.array(seconds),
    }


def save_trajectories(path: str | Path, arrays: dict[str, np.ndarray]) -> Path:
    """Write ``{name: (E, N, T, 2)}`` as ``.npz`` in the reference package's layout."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, **{k: v.astype(np.float32) for k, v in arrays.items()})
    return path
