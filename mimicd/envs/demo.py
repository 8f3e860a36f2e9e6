"""What a scripted expert hands the collector: one demonstration, or the failure to make one.

Every expert (:mod:`mimicd.envs.experts` for the planar scenes, :mod:`mimicd.envs.lift_expert`
for the lift) returns these, so they live below all of them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


class ExpertFailure(RuntimeError):
    """The expert could not produce a valid demonstration for this seed."""


@dataclass
class Demo:
    paths: np.ndarray | None  # [N, T, 2] positions (navigation), or None with ``arrays``
    task: str  # the episode's task text (its mode)
    info: dict = field(default_factory=dict)  # solver statistics, etc.
    # the episode as MultiAgentDatasetWriter.add_episode takes it (state, action, goal,
    # environment_state); None: derived from ``paths`` (mimicd.data.official.position_episode)
    arrays: dict | None = None
