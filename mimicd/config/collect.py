"""The collection recipe's settings: what to collect, how, and (the lift) the scene and the
expert, nested as the dataset card records them (``lift.*``, ``expert.*``)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

from mimicd.config.evaluation import ROLLOUT_ENVS as EXPERTS  # every scene has a scripted expert
from mimicd.config.lift import ExpertConfig, LiftConfig


@dataclass
class CollectConfig:
    env: str = "swap"  # swap | road | lift (robosuite; ~12 s per demo and worker)
    n_episodes: int = 300  # episodes the dataset should hold at the end
    out: Path = Path("outputs/swap_expert")  # the dataset folder (new, or existing with --resume)
    workers: int = 1  # expert processes
    seed: int = 0  # base seed: episode i, attempt a uses episode_seed(seed, i, a)
    resume: bool = False  # continue an existing (possibly interrupted) collection
    max_attempts: int = 50  # per episode, before giving up
    progress: bool = True
    # swap, lift: demonstrate every start in each of the expert's modes (episodes i*M .. i*M+M-1
    # share their start seeds, M modes: lift 2, swap 6), so the start carries no mode
    paired_starts: bool = False
    # lift: the scene (--lift.steps: states per episode at 20 Hz; --lift.camera frontview also
    # records that robosuite camera as video, --lift.image_size pixels square)
    lift: LiftConfig = field(default_factory=LiftConfig)
    # lift: the scripted expert (--expert.grasp_cue, --expert.reach_cue, --expert.start_hold,
    # --expert.pass_shift_near_agent_0, ...: agent_0's cues of the side and the swing, in m)
    expert: ExpertConfig = field(default_factory=ExpertConfig)
    # the flat flags of older commands (dataset cards hold them) -> the settings now
    RENAMED: ClassVar[dict[str, str]] = {
        "episode_steps": "lift.steps",
        "camera": "lift.camera",
        "image_size": "lift.image_size",
        **{
            k: f"expert.{k}"
            for k in (
                "lead_nudge",
                "grasp_cue",
                "reach_cue",
                "start_hold",
                "start_signal",
                "pass_shift_near_agent_0",
            )
        },
    }

    def __post_init__(self):
        if self.env not in EXPERTS:
            raise ValueError(f"--env must be one of {EXPERTS}, got {self.env!r}")
        if self.n_episodes < 1 or self.workers < 1 or self.max_attempts < 1:
            raise ValueError("--n_episodes, --workers and --max_attempts must be >= 1")
        if self.env != "lift" and (given := self.lift_settings_given()):
            raise ValueError(f"{', '.join(given)}: lift settings, not {self.env!r}'s")

    def lift_settings_given(self) -> list[str]:
        """The ``--lift.*`` and ``--expert.*`` settings that differ from their defaults."""
        return [
            f"--{name}.{f.name}"
            for name, cfg in (("lift", self.lift), ("expert", self.expert))
            for f in dataclasses.fields(cfg)
            if getattr(cfg, f.name) != getattr(type(cfg)(), f.name)
        ]
