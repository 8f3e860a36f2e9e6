"""Replay one episode of a dataset and write it as an MP4.

    uv run python recipes/replay.py --dataset datasets/lift_expert --episode 3 \
        --out outputs/replay/lift_3.mp4
    uv run python recipes/replay.py --dataset datasets/swap_expert --episode 0 \
        --out outputs/replay/swap_0.mp4

Lift: the episode's recorded actions are executed in robosuite from the pot placement of its
recorded seed (``meta/mimicd_collect.jsonl``), filmed by an offscreen camera (OSMesa on a CPU
machine; about 50 ms a frame, so ``--fps`` films every k-th state). The simulation is
deterministic, so the replay must reproduce the recorded states: the
largest state difference is printed, with the episode's lift/overall success as scored on the
replay. ``--frames N`` replays only the first N frames: a quick check of a record, scored on
that prefix. Swap and road: the recorded paths are animated.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass
class ReplayConfig:
    dataset: str = "datasets/lift_expert"  # a dataset folder, official:<env> or hf:USER/NAME
    episode: int = 0  # episode index
    out: Path = Path("outputs/replay/episode.mp4")
    camera: str = "frontview"  # lift: a robosuite camera (frontview, birdview, agentview, ...)
    size: int = 256  # lift: square frame size (pixels)
    fps: float = 10.0  # lift: video frame rate (the demos run at 20 Hz; every k-th state)
    frames: int | None = None  # lift: replay only the episode's first FRAMES frames (default all)

    def __post_init__(self):
        if self.episode < 0 or self.size < 16 or self.fps <= 0:
            raise ValueError("--episode must be >= 0, --size >= 16 and --fps > 0")
        if self.frames is not None and self.frames < 2:
            raise ValueError(f"--frames {self.frames}: a replay needs at least 2 frames")


def _episode(td, episode: int, num_episodes: int):
    if episode >= num_episodes:
        raise ValueError(f"--episode {episode}: the dataset has episodes 0..{num_episodes - 1}")
    return td[td["episode"] == episode]


def _seed(root: Path, episode: int) -> int:
    path = root / "meta/mimicd_collect.jsonl"
    if not path.exists():
        raise ValueError(
            f"{root}: no meta/mimicd_collect.jsonl, so the pot placements are unknown (an "
            "imported dataset?); only datasets collected by mimicd can be replayed"
        )
    for line in path.read_text().splitlines():
        rec = json.loads(line)
        if rec["episode"] == episode:
            return int(rec["seed"])
    raise ValueError(f"{path}: no seed recorded for episode {episode}")


def main(cfg: ReplayConfig):
    from mimicd.data import load, read_info
    from mimicd.data.schema import DatasetSpec
    from mimicd.sources import resolve_dataset

    root = resolve_dataset(cfg.dataset)
    info = read_info(root)
    spec = DatasetSpec.read(root)
    ep = _episode(load(root, group="per_agent"), cfg.episode, info.num_episodes)
    names = spec.agent_names
    if spec.scene.env != "lift":
        from mimicd.envs.render import render_mp4

        paths = np.stack([ep[a, "observation", "state"][:, :2].numpy() for a in names])
        render_mp4(paths, spec.scene, cfg.out, fps=spec.fps)
        print(f"{cfg.out}: episode {cfg.episode} of {root}, {paths.shape[1]} frames")
        return cfg.out

    from mimicd.envs.lift import LiftEnv, collected_config, rollout_states
    from mimicd.envs.render import write_mp4
    from mimicd.metrics import lift_success

    actions = np.stack([ep[a, "action"].numpy() for a in names], 1)  # [T, N, D]
    states = np.stack([ep[a, "observation", "state"].numpy() for a in names], 1)
    if cfg.frames is not None:  # a prefix: the simulation is deterministic step by step
        actions, states = actions[: cfg.frames], states[: cfg.frames]
    every = max(1, round(spec.fps / cfg.fps))
    # frames: every `every` steps
    env = LiftEnv(collected_config(root, steps=len(actions)), offscreen=True)
    try:
        rollout, frames = env.replay(
            _seed(root, cfg.episode), actions[:-1], film=(cfg.camera, cfg.size, every)
        )
        replayed = rollout_states(rollout, ("agents", "observation", "state"))
        result = lift_success(env.episode_record(rollout))
    finally:
        env.close()
    write_mp4(frames, cfg.out, fps=spec.fps / every)
    gap = float(np.abs(replayed - states).max())
    print(
        f"{cfg.out}: episode {cfg.episode} of {root} ({ep['task'][0].item()} task index), "
        f"{len(states)} states, {len(frames)} filmed; largest state difference from the "
        f"record {gap:.2e}; "
        f"lift {result['lift']}, overall {result['overall']}, side {result['side']}"
    )
    return cfg.out


if __name__ == "__main__":
    from _cli import run  # recipes/_cli.py: one error line, exit status 2

    run(main, ReplayConfig)
