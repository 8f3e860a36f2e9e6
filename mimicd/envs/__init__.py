"""Multi-agent navigation environments (TorchRL ``EnvBase``) and their scripted experts."""

from mimicd.envs.navigation import NavigationConfig, NavigationEnv, pair_distances
from mimicd.envs.tasks import ROAD, SWAP, make_env, task_config

__all__ = [
    "ROAD",
    "SWAP",
    "NavigationConfig",
    "NavigationEnv",
    "make_env",
    "pair_distances",
    "task_config",
]
