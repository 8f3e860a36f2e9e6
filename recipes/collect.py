"""Collect scripted expert demonstrations (swap, road or the robosuite two-arm lift) into a
multi-agent LeRobot dataset.

    uv run python recipes/collect.py --env swap --n_episodes 300 --out datasets/swap_expert \
        --workers 2
    uv run python recipes/collect.py --env road --n_episodes 400 --out datasets/road_expert \
        --workers 2
    uv run python recipes/collect.py --env lift --n_episodes 100 --out datasets/lift_expert \
        --workers 2
    # the same demos with a camera stream (a LeRobot video feature; ~35 s more per demo)
    uv run python recipes/collect.py --env lift --n_episodes 100 --out outputs/lift_expert_video \
        --workers 2 --camera frontview
    # demos with a leader's cue of the side (agent_0 leans first), 800 states (40 s) each
    uv run python recipes/collect.py --env lift --n_episodes 100 --out outputs/lift_lead \
        --workers 2 --lead_nudge 0.05 --episode_steps 800
    # demos in which agent_0 grasps its handle 2.5 cm off centre, one way or the other by the
    # side it will take: a cue both arms see from the grasp on
    uv run python recipes/collect.py --env lift --n_episodes 100 --out outputs/lift_grasp_cue \
        --workers 2 --grasp_cue 0.025
    # the same, with every pot placement demonstrated once on each side (50 placements x 2),
    # as in the official lift demos: a start then says nothing of the side
    uv run python recipes/collect.py --env lift --n_episodes 100 --out outputs/lift_paired \
        --workers 2 --grasp_cue 0.025 --paired_starts true
    # a cue the planner can resolve: agent_0 reaches through a point 10 cm to the side first
    uv run python recipes/collect.py --env lift --n_episodes 100 --out outputs/lift_reach_cue \
        --workers 2 --grasp_cue 0.025 --reach_cue 0.10 --episode_steps 800 --paired_starts true
    # the same after both arms hold still for 1 s at the reset, alike on either side, so the
    # side is chosen from 20 start states of each demo rather than from one
    uv run python recipes/collect.py --env lift --n_episodes 100 --out outputs/lift_hold \
        --workers 2 --grasp_cue 0.025 --reach_cue 0.10 --start_hold 20 --episode_steps 820 \
        --paired_starts true
    # the same with agent_0's side's swing widened to the margin of agent_1's (the shipped
    # datasets/lift_wide)
    uv run python recipes/collect.py --env lift --n_episodes 100 --out outputs/lift_wide \
        --workers 2 --grasp_cue 0.025 --reach_cue 0.10 --start_hold 20 --episode_steps 880 \
        --paired_starts true --pass_shift_near_agent_0 0.28
    # the same with a signal of the side during the hold: agent_0 closes its empty gripper on
    # one side and keeps it open on the other
    uv run python recipes/collect.py --env lift --n_episodes 100 --out outputs/lift_signal \
        --workers 2 --grasp_cue 0.025 --reach_cue 0.10 --start_hold 20 --start_signal true \
        --episode_steps 820 --paired_starts true
    # after an interruption: the same command with --resume true continues where it stopped
    uv run python recipes/collect.py --env swap --n_episodes 300 --out DIR --resume true
    # K processes (one machine or several: README "More than one machine"), each collecting a
    # block of the episodes into its own shard; rank 0 merges the shards into --out
    uv run torchrun --standalone --nproc_per_node=2 recipes/collect.py --env lift \
        --n_episodes 100 --out DIR

Episode i's seeds depend only on --seed and i (and --paired_starts), so any number of workers
and any number of interruptions give the same dataset. Prints a summary (episodes, failed
attempts retried, the task/mode histogram, wall time); the dataset card holds the same facts.
"""

from __future__ import annotations

import shlex
import sys
from dataclasses import dataclass
from pathlib import Path

from mimicd.config import ROLLOUT_ENVS as EXPERTS  # every scene has a scripted expert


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
    camera: str | None = None  # lift: also record this robosuite camera (e.g. frontview) as video
    image_size: int = 128  # lift: camera frame size (pixels, square)
    episode_steps: int | None = None  # lift: states per episode at 20 Hz (default 700: 35 s)
    # lift: the leader's cue of the side (m): while the pot rises, agent_0 alone leans this far
    # the way the mode swings, so agent_1 can read the side before it moves (0: no cue)
    lead_nudge: float = 0.0
    # lift: a cue of the side held from the grasp on (m): agent_0 grasps its handle this far off
    # the bar's centre, one way or the other by the side, and keeps that grasp (0: no cue)
    grasp_cue: float = 0.0
    # lift: a cue of the side in the reach (m): agent_0 first goes this far along its handle's
    # bar, one way or the other by the side, 6 cm short of the handle, then in to the grasp
    # (it reaches about 4 s later: give it --episode_steps 800). 0: no cue
    reach_cue: float = 0.0
    # lift: steps both arms first hold still at their reset poses, the same in either mode, so
    # the demos show the side chosen from many start states, not one (lengthen --episode_steps
    # by as much). 0: no hold
    start_hold: int = 0
    # lift: during the start hold, agent_0 closes its empty gripper on one side and keeps it
    # open on the other (it opens on the way to the handle): a signal of the side that is two
    # units apart on the gripper's scale. Needs --start_hold
    start_signal: bool = False
    # swap, lift: demonstrate every start in each of the expert's modes (episodes i*M .. i*M+M-1
    # share their start seeds, M modes: lift 2, swap 6), so the start carries no mode
    paired_starts: bool = False
    # lift: the swing (m) of "pass near agent_0" alone (default: the 0.20 of both modes, which
    # passes the box 2 mm off on that side, median; 0.28: 75 mm, agent_1's side 41 mm). The
    # wider swing takes about 3 s longer: lengthen --episode_steps by 60
    pass_shift_near_agent_0: float | None = None

    def __post_init__(self):
        if self.env not in EXPERTS:
            raise ValueError(f"--env must be one of {EXPERTS}, got {self.env!r}")
        if self.n_episodes < 1 or self.workers < 1 or self.max_attempts < 1:
            raise ValueError("--n_episodes, --workers and --max_attempts must be >= 1")
        if self.lead_nudge < 0:
            raise ValueError(f"--lead_nudge must be >= 0 (m), got {self.lead_nudge}")
        if not 0 <= self.grasp_cue < 0.04:
            raise ValueError(
                f"--grasp_cue must be in [0, 0.04) m (the handle bar is 0.09 m long), got "
                f"{self.grasp_cue}"
            )
        if not 0 <= self.reach_cue <= 0.2:
            raise ValueError(f"--reach_cue must be in [0, 0.2] m, got {self.reach_cue}")
        if self.start_hold < 0:
            raise ValueError(f"--start_hold must be >= 0 (steps), got {self.start_hold}")
        if self.start_signal and not self.start_hold:
            raise ValueError("--start_signal is given during the start hold: set --start_hold")
        shift = self.pass_shift_near_agent_0
        if shift is not None and not 0 < shift <= 0.4:
            raise ValueError(f"--pass_shift_near_agent_0 must be in (0, 0.4] m, got {shift}")


def main(cfg: CollectConfig):
    from mimicd import distributed  # torch, MuJoCo: imported where the work starts
    from mimicd.collect import collect

    command = "uv run python recipes/collect.py " + shlex.join(sys.argv[1:])
    world = distributed.init()  # under torchrun: a shard per process, merged at the end
    summary = collect(
        cfg.env,
        cfg.n_episodes,
        cfg.out,
        workers=cfg.workers,
        seed=cfg.seed,
        resume=cfg.resume,
        max_attempts=cfg.max_attempts,
        progress=cfg.progress,
        command=command,
        camera=cfg.camera,
        image_size=cfg.image_size,
        world=world,
        episode_steps=cfg.episode_steps,
        lead_nudge=cfg.lead_nudge,
        grasp_cue=cfg.grasp_cue,
        paired_starts=cfg.paired_starts,
        reach_cue=cfg.reach_cue,
        start_hold=cfg.start_hold,
        start_signal=cfg.start_signal,
        pass_shift_near_agent_0=cfg.pass_shift_near_agent_0,
    )
    if world.main:
        print(summary)
    return summary


if __name__ == "__main__":
    from _cli import run  # recipes/_cli.py: one error line, exit status 2

    run(main, CollectConfig, also=(RuntimeError,))  # an expert that finds no valid demo
