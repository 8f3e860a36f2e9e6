"""Configuration dataclasses: one source of truth for policies, training, rollouts and recipes.

By concern: :mod:`mimicd.config.policy` (methods, observation, the diffusion groups),
:mod:`mimicd.config.train` (the loop and the train run), :mod:`mimicd.config.evaluation`
(rollouts and the evaluation recipes), :mod:`mimicd.config.hub` (push and pull),
:mod:`mimicd.config.lift` (the lift's scene and expert), :mod:`mimicd.config.collect` (the
collection recipe),
:mod:`mimicd.config.checks` (validation, JSON). Every
name is importable from ``mimicd.config``.

Defaults are the paper's / the official implementation's values (DESIGN.md §1); where one is
not, its comment says so and why. Every config validates itself in ``__post_init__`` with a
message naming the field and the value. Recipes parse these with draccus
(``--policy.diffusion.network.width=128``, ``--config_path=preset.yaml``); the library never
imports the parser: :func:`to_dict` / :func:`from_dict` convert to and from the JSON saved next to
every checkpoint.
"""

from mimicd.config.checks import flatten, from_dict, json_ready, rename, renamed_fields, to_dict
from mimicd.config.collect import CollectConfig
from mimicd.config.evaluation import (
    DIAGNOSTICS,
    ENVS,
    ROLLOUT_ENVS,
    DiagnoseConfig,
    EnvRolloutConfig,
    EvaluateConfig,
    ExecutionOverrides,
    LiftEvalConfig,
    ReproduceConfig,
    parse_seeds,
)
from mimicd.config.hub import PullConfig, PushConfig
from mimicd.config.lift import ExpertConfig, LiftConfig
from mimicd.config.policy import (
    DIFFUSION_METHODS,
    EXECUTION_SETTINGS,
    LABELS,
    METHODS,
    PLAN_FRAMES,
    SAMPLERS,
    AgentObservationConfig,
    BCConfig,
    DiffusionLossConfig,
    DiTConfig,
    EDMConfig,
    ExecutionConfig,
    GAILConfig,
    LatentToMConfig,
    MultiAgentDiffusionConfig,
    MultiAgentPolicyConfig,
    with_execution,
)
from mimicd.config.train import (
    ExportConfig,
    TrainConfig,
    TrainRunConfig,
    WandbConfig,
    dataset_names,
)

__all__ = [
    "DIAGNOSTICS",
    "DIFFUSION_METHODS",
    "ENVS",
    "EXECUTION_SETTINGS",
    "LABELS",
    "METHODS",
    "PLAN_FRAMES",
    "ROLLOUT_ENVS",
    "SAMPLERS",
    "AgentObservationConfig",
    "BCConfig",
    "CollectConfig",
    "DiTConfig",
    "DiagnoseConfig",
    "DiffusionLossConfig",
    "EDMConfig",
    "EnvRolloutConfig",
    "EvaluateConfig",
    "ExecutionConfig",
    "ExecutionOverrides",
    "ExpertConfig",
    "ExportConfig",
    "GAILConfig",
    "LatentToMConfig",
    "LiftConfig",
    "LiftEvalConfig",
    "MultiAgentDiffusionConfig",
    "MultiAgentPolicyConfig",
    "PullConfig",
    "PushConfig",
    "ReproduceConfig",
    "TrainConfig",
    "TrainRunConfig",
    "WandbConfig",
    "dataset_names",
    "flatten",
    "from_dict",
    "json_ready",
    "parse_seeds",
    "rename",
    "renamed_fields",
    "to_dict",
    "with_execution",
]
