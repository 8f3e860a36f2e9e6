"""The paper's navigation tasks: two-agent swap and three-agent road crossing.

Geometry and conventions follow the official MIMIC-D data (reference README §5–6):

* **swap**: agent 0 (0, 0) → (20, 0), agent 1 (20, 0) → (0, 0), one disc obstacle at (10, 0)
  of radius 4, |y| ≤ 7, 100 states. The demos perturb starts and goals by U(−1, 1)²
  (``convention="data"``); the paper evaluates from nominal + 0.4·N(0, I) (``"paper"``).
* **road**: agent 0 (0, 2) → (2, 0), agent 1 (0.5, −2) → (0.5, 2), agent 2 (−0.25, 0.75) →
  (1.75, 0.75), no obstacles, 100 states, unicycle headings −π/2, π/2, 0. Starts and goals are
  perturbed by U(−0.6, 0.6)² with starts redrawn until every pair is > 0.75 apart; the paper's
  evaluation moves agent 1's nominal x to 0.75.

The speed limits are the demos' largest steps (swap 0.508, road 0.114 per step).
"""

from __future__ import annotations

import math
from dataclasses import replace

from mimicd.envs.navigation import NavigationConfig, NavigationEnv

SWAP = NavigationConfig(
    name="swap",
    starts=((0.0, 0.0), (20.0, 0.0)),
    goals=((20.0, 0.0), (0.0, 0.0)),
    obstacles=((10.0, 0.0, 4.0),),
    max_step=0.51,
    start_noise="uniform",
    start_noise_scale=1.0,
    goal_noise="uniform",
    goal_noise_scale=1.0,
    xlim=(-1.0, 21.0),
    ylim=(-7.0, 7.0),
)
SWAP_Y_LIMIT = 7.0
SWAP_OBSTACLE_CLEARANCE = 4.0
SWAP_PAIR_CLEARANCE = 3.0

ROAD = NavigationConfig(
    name="road",
    starts=((0.0, 2.0), (0.5, -2.0), (-0.25, 0.75)),
    goals=((2.0, 0.0), (0.5, 2.0), (1.75, 0.75)),
    max_step=0.114,
    start_noise="uniform",
    start_noise_scale=0.6,
    goal_noise="uniform",
    goal_noise_scale=0.6,
    min_start_separation=0.75,
    headings=(-math.pi / 2, math.pi / 2, 0.0),
    xlim=(-1.0, 3.0),
    ylim=(-2.8, 2.8),
)
ROAD_PAIR_CLEARANCE = 0.75

TASKS = {"swap": SWAP, "road": ROAD}
CONVENTIONS = ("data", "paper")


def task_config(env: str, convention: str = "data", **overrides) -> NavigationConfig:
    """The config of ``env`` under a start convention, with field overrides."""
    if env not in TASKS:
        raise ValueError(f"env must be one of {sorted(TASKS)}, got {env!r}")
    if convention not in CONVENTIONS:
        raise ValueError(f"convention must be one of {CONVENTIONS}, got {convention!r}")
    cfg = TASKS[env]
    if convention == "paper":
        if env == "swap":
            cfg = replace(cfg, start_noise="gaussian", start_noise_scale=0.4, goal_noise="none")
        else:
            starts = list(cfg.starts)
            starts[1] = (0.75, -2.0)
            goals = list(cfg.goals)
            goals[1] = (0.75, 2.0)
            cfg = replace(cfg, starts=tuple(starts), goals=tuple(goals), goal_noise="none")
    return replace(cfg, **overrides)


def make_env(
    env: str, num_envs: int = 1, convention: str = "data", device="cpu", seed: int = 0, **overrides
) -> NavigationEnv:
    """A batched swap or road environment, e.g. ``make_env("swap", 100, "paper")``."""
    return NavigationEnv(task_config(env, convention, **overrides), num_envs, device, seed)
