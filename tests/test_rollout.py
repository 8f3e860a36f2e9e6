"""Decentralized receding-horizon rollouts of every method, and the evaluate recipe on a run."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import run_recipe

from mimicd.checkpoint import load_policy
from mimicd.config import DenoiserConfig, DiffusionConfig, PolicyConfig
from mimicd.data import compute_stats, load
from mimicd.envs import make_env
from mimicd.factory import make_policy
from mimicd.rollout import RolloutConfig, rollout

REPO = Path(__file__).resolve().parents[1]
SWAP = REPO / "datasets/swap_expert"
TINY = DenoiserConfig(width=32, depth=1, heads=2, obs_token_width=16)


@pytest.fixture(scope="module")
def swap_data():
    data = load(SWAP)
    from mimicd.data import read_info

    return read_info(SWAP).spec, data, compute_stats(data)


@pytest.mark.parametrize("method", ["diffusion", "centralized", "bc", "magail"])
def test_rollouts_of_every_method(swap_data, method):
    spec, data, stats = swap_data
    cfg = PolicyConfig(method=method, diffusion=DiffusionConfig(horizon=6, denoiser=TINY))
    torch.manual_seed(0)
    policy = make_policy(cfg, spec, stats, data)
    rc = RolloutConfig(n_episodes=6, seed=3, progress=False)
    a, b = rollout(policy, rc), rollout(policy, rc)
    assert a["trajs"].shape == (6, 2, 100, 2) and np.isfinite(a["trajs"]).all()
    assert np.array_equal(a["trajs"], b["trajs"])  # same seed: same starts and noise
    starts = make_env("swap", 6, "paper", seed=3).reset()["agents", "observation", "state"]
    assert np.array_equal(a["trajs"][:, :, 0], starts.numpy())  # the paper's start convention
    other = rollout(policy, RolloutConfig(n_episodes=6, seed=4, progress=False))
    assert not np.array_equal(other["trajs"][:, :, 0], a["trajs"][:, :, 0])


def test_perfect_tracking_executes_the_planned_waypoint(swap_data):
    spec, data, stats = swap_data
    cfg = PolicyConfig(method="bc")
    torch.manual_seed(0)
    policy = make_policy(cfg, spec, stats, data).eval()
    out = rollout(policy, RolloutConfig(n_episodes=4, seed=0, progress=False))
    t = torch.as_tensor(out["trajs"])  # [E, N, T, 2]
    from tensordict import TensorDict

    obs = TensorDict(
        {"agents": TensorDict({"observation": {"state": t[:, :, 10]}}, batch_size=[4, 2])},
        batch_size=[4],
    )
    policy.reset(seed=0)
    plan = policy.predict_action_chunk(obs)["agents", "action"][:, :, 0]  # BC is deterministic
    assert torch.allclose(plan, t[:, :, 11], atol=1e-5)
    limited = rollout(policy, RolloutConfig(n_episodes=4, seed=0, tracking="env", progress=False))
    steps = np.linalg.norm(np.diff(limited["trajs"], axis=2), axis=-1)
    assert steps.max() <= 0.51 + 1e-5


def test_evaluate_recipe_on_a_trained_run(tmp_path):
    run = tmp_path / "run"
    run_recipe(
        "recipes/train.py",
        "--config_path=recipes/configs/smoke.yaml",
        f"--output_dir={run}",
        "--train.steps=10",
    )
    out = tmp_path / "eval"
    run_recipe(
        "recipes/evaluate.py",
        "--checkpoint",
        run,
        "--seeds",
        "0,1",
        "--n_episodes",
        5,
        "--reference",
        SWAP,
        "--out",
        out,
    )
    results = json.loads((out / "metrics.json").read_text())["results"]["diffusion"]
    assert [r["seed"] for r in results] == [0, 1] and all(len(r["emd"]) == 2 for r in results)
    trajs = np.load(out / "trajectories.npz")
    assert sorted(trajs.files) == ["diffusion_seed0", "diffusion_seed1"]
    assert trajs["diffusion_seed0"].shape == (5, 2, 100, 2)
    assert "± " in (out / "table.md").read_text()
    # execution settings change how the trained policy plans, never what it learned
    warm = tmp_path / "warm"
    run_recipe(
        "recipes/evaluate.py",
        f"--checkpoint={run}",
        "--n_episodes=5",
        "--reference=none",
        "--warm_start_sigma=0.5",
        "--num_inference_steps=4",
        "--threads=1",
        f"--out={warm}",
    )
    record = json.loads((warm / "metrics.json").read_text())
    assert record["execution"] == {"num_inference_steps": 4, "warm_start_sigma": 0.5}
    warm_trajs = np.load(warm / "trajectories.npz")["diffusion_seed0"]
    assert warm_trajs.shape == (5, 2, 100, 2)
    assert not np.array_equal(warm_trajs, trajs["diffusion_seed0"])
    policy, cfg = load_policy(run, execution={"n_action_steps": 2, "sampler": "heun"})
    assert policy.n_action_steps == 2 and policy.cfg.sampler == "heun"
    assert cfg.policy.diffusion.sampler == "heun"
    with pytest.raises(ValueError, match="not execution settings: \\['horizon'\\]"):
        load_policy(run, execution={"horizon": 4})


def test_reproduce_recipe_smoke(tmp_path):
    results = tmp_path / "swap.md"
    run_recipe(
        "recipes/reproduce.py",
        "--env",
        "swap",
        "--datasets",
        SWAP,
        "--methods",
        "mimicd,bc",
        "--steps",
        20,
        "--width",
        32,
        "--seeds",
        0,
        "--n_episodes",
        3,
        "--out",
        tmp_path / "runs",
        "--results",
        results,
    )
    text = results.read_text()
    assert "mimicd (swap_expert)" in text and "bc (swap_expert)" in text and "Fréchet-EMD" in text
    assert "plan frame relative, state noise 0.05" in text
    assert (tmp_path / "runs/swap/swap_expert-mimicd/trajectories.png").exists()
    # a run trained with other settings is never reused silently
    args = ["--env", "swap", "--datasets", SWAP, "--methods", "mimicd", "--steps", 20]
    args += ["--width", 32, "--seeds", 0, "--n_episodes", 3, "--out", tmp_path / "runs"]
    proc = run_recipe("recipes/reproduce.py", *args, "--state_noise", 0.1, check=False)
    assert proc.returncode != 0 and "other policy settings" in proc.stderr
