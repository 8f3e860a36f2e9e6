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
        --workers 2 --lift.camera frontview
    # demos with a leader's cue of the side (agent_0 leans first), 800 states (40 s) each
    uv run python recipes/collect.py --env lift --n_episodes 100 --out outputs/lift_lead \
        --workers 2 --expert.lead_nudge 0.05 --lift.steps 800
    # demos in which agent_0 grasps its handle 2.5 cm off centre, one way or the other by the
    # side it will take: a cue both arms see from the grasp on
    uv run python recipes/collect.py --env lift --n_episodes 100 --out outputs/lift_grasp_cue \
        --workers 2 --expert.grasp_cue 0.025
    # the same, with every pot placement demonstrated once on each side (50 placements x 2),
    # as in the official lift demos: a start then says nothing of the side
    uv run python recipes/collect.py --env lift --n_episodes 100 --out outputs/lift_paired \
        --workers 2 --expert.grasp_cue 0.025 --paired_starts true
    # a cue the planner can resolve: agent_0 reaches through a point 10 cm to the side first
    uv run python recipes/collect.py --env lift --n_episodes 100 --out outputs/lift_reach_cue \
        --workers 2 --expert.grasp_cue 0.025 --expert.reach_cue 0.10 --lift.steps 800 \
        --paired_starts true
    # the same after both arms hold still for 1 s at the reset, alike on either side, so the
    # side is chosen from 20 start states of each demo rather than from one
    uv run python recipes/collect.py --env lift --n_episodes 100 --out outputs/lift_hold \
        --workers 2 --expert.grasp_cue 0.025 --expert.reach_cue 0.10 --expert.start_hold 20 \
        --lift.steps 820 --paired_starts true
    # the same with agent_0's side's swing widened to the margin of agent_1's (the shipped
    # datasets/lift_wide)
    uv run python recipes/collect.py --env lift --n_episodes 100 --out outputs/lift_wide \
        --workers 2 --expert.grasp_cue 0.025 --expert.reach_cue 0.10 --expert.start_hold 20 \
        --lift.steps 880 --paired_starts true --expert.pass_shift_near_agent_0 0.28
    # the same with a signal of the side during the hold: agent_0 closes its empty gripper on
    # one side and keeps it open on the other
    uv run python recipes/collect.py --env lift --n_episodes 100 --out outputs/lift_signal \
        --workers 2 --expert.grasp_cue 0.025 --expert.reach_cue 0.10 --expert.start_hold 20 \
        --expert.start_signal true --lift.steps 820 --paired_starts true
    # after an interruption: the same command with --resume true continues where it stopped
    uv run python recipes/collect.py --env swap --n_episodes 300 --out DIR --resume true
    # K processes (one machine or several: README "More than one machine"), each collecting a
    # block of the episodes into its own shard; rank 0 merges the shards into --out
    uv run torchrun --standalone --nproc_per_node=2 recipes/collect.py --env lift \
        --n_episodes 100 --out DIR

Episode i's seeds depend only on --seed and i (and --paired_starts), so any number of workers
and any number of interruptions give the same dataset. The lift's scene and scripted expert are
``--lift.*`` and ``--expert.*`` (every field of ``mimicd.config.LiftConfig`` and
``ExpertConfig``; ``--help`` lists them); the flat flags of older commands (``--grasp_cue``,
``--episode_steps``, ...) still work and say the new name. Prints a summary (episodes, failed
attempts retried, the task/mode histogram, wall time); the dataset card holds the same facts.
"""

from __future__ import annotations

import shlex
import sys

from mimicd.config import CollectConfig  # the lift's scene and expert: --lift.*, --expert.*


def main(cfg: CollectConfig):
    from mimicd import distributed  # torch, MuJoCo: imported where the work starts
    from mimicd.collect import collect

    command = "uv run python recipes/collect.py " + shlex.join(sys.argv[1:])
    world = distributed.init()  # under torchrun: a shard per process, merged at the end
    summary = collect(cfg, command, world)
    if world.main:
        print(summary)
    return summary


if __name__ == "__main__":
    from _cli import run  # recipes/_cli.py: one error line, exit status 2

    run(main, CollectConfig, also=(RuntimeError,))  # an expert that finds no valid demo
