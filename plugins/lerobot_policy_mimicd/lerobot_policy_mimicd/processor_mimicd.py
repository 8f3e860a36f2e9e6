"""The pre/post-processor pipelines of a mimicd agent, found by LeRobot's
``make_pre_post_processors`` by naming convention (``make_mimicd_pre_post_processors``)."""

from __future__ import annotations

from typing import Any

import torch
from lerobot.processor import (
    PolicyAction,
    PolicyProcessorPipeline,
    make_default_pre_post_processors,
)

from lerobot_policy_mimicd.configuration_mimicd import MimicdConfig


def make_mimicd_pre_post_processors(
    config: MimicdConfig, dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """LeRobot's default pipelines (rename, batch, device, normalise; unnormalise, to CPU),
    with the config's IDENTITY normalisation: the agent's network normalises with its own
    statistics, since its plans are inpainted with and made relative to the raw state."""
    return make_default_pre_post_processors(config, dataset_stats)
