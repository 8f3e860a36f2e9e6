"""Evaluation rollouts as datasets (``evaluate.py --save_rollouts DIR``): a LeRobot dataset of
the policy's training data's spec, holding exactly the rolled-out episodes."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from conftest import REPO, TINY, cli

SWAP = REPO / "datasets" / "swap_expert"


@pytest.fixture(scope="module")
def swap_run(tmp_path_factory):
    """A tiny MIMIC-D run on the shipped swap demos."""
    from mimicd import run
    from mimicd.config import (
        MultiAgentDiffusionConfig,
        MultiAgentPolicyConfig,
        TrainConfig,
        TrainRunConfig,
    )

    root = tmp_path_factory.mktemp("rollouts")
    policy = MultiAgentPolicyConfig(diffusion=MultiAgentDiffusionConfig(horizon=8, network=TINY))
    cfg = TrainRunConfig(
        dataset=str(SWAP),
        output_dir=str(root / "run"),
        policy=policy,
        train=TrainConfig(steps=4, batch_size=8, progress=False, compile="false"),
    )
    run.train(cfg, echo=lambda _: None)
    return root / "run"


def test_saved_rollouts_are_a_lerobot_dataset_of_the_episodes(swap_run, tmp_path, capsys):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from mimicd.data import load, read_info
    from mimicd.data.union import load_union

    saved = tmp_path / "rollouts"
    code, out, err = cli(
        "recipes/evaluate.py",
        *("--checkpoint", swap_run, "--seeds", "0,1", "--rollout.n_episodes", 3),
        *("--rollout.progress", "false", "--rollout.compile", "false", "--reference", "none"),
        *("--out", tmp_path / "eval", "--save_rollouts", saved),
        capsys=capsys,
    )
    assert code == 0, err
    assert f"rollouts: {saved}" in out
    trajs = np.load(tmp_path / "eval/trajectories.npz")  # (E, N, T, 2) per seed
    info = read_info(saved)
    steps = trajs["mimicd_seed0"].shape[2] - 1
    assert info.num_episodes == 6 and info.episode_lengths == (steps,) * 6
    assert info.tasks == ("mimicd rollout, seed 0", "mimicd rollout, seed 1")
    frames = load(saved)
    state = frames["agents", "observation", "state"].view(6, steps, 2, 2)
    action = frames["agents", "action"].view(6, steps, 2, 2)
    both = np.concatenate([trajs["mimicd_seed0"], trajs["mimicd_seed1"]])  # (6, N, T, 2)
    want = torch.from_numpy(both).transpose(1, 2)  # (6, T, N, 2)
    assert torch.equal(state, want[:, :steps])
    # perfect tracking: each commanded waypoint is reached (up to the integrator's rounding)
    assert torch.allclose(action, want[:, 1:], atol=1e-5) and not torch.equal(action, state)
    goals = frames["agents", "observation", "goal"].view(6, steps, 2, 2)
    assert torch.equal(goals[:, 0], goals[:, -1])  # one goal per agent and episode
    assert LeRobotDataset("local/rollouts", root=saved).num_frames == 6 * steps
    union, _, _ = load_union([saved, SWAP])  # the demos' spec: they go together
    assert union.num_episodes == 6 + read_info(SWAP).num_episodes


def test_save_rollouts_refuses_a_used_folder_before_anything_runs(swap_run, tmp_path, capsys):
    used = tmp_path / "used"
    used.mkdir()
    code, _, err = cli(
        "recipes/evaluate.py",
        *("--checkpoint", swap_run, "--save_rollouts", used, "--out", tmp_path / "eval"),
        capsys=capsys,
    )
    assert code == 2 and "already exists; choose a new folder" in err
    assert not (tmp_path / "eval").exists()  # nothing was rolled out
    code, _, err = cli(
        "recipes/evaluate.py",
        "--env",
        "swap",
        "--trajectories",
        "x.npz",
        "--save_rollouts",
        used,
        capsys=capsys,
    )
    assert code == 2 and "--save_rollouts writes a policy's rollouts" in err
