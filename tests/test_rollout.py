"""Decentralized receding-horizon rollouts of every method, and the evaluate recipe on a run."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import TINY, cli, recipe, run_recipe

from mimicd.config import EnvRolloutConfig, MultiAgentDiffusionConfig, MultiAgentPolicyConfig
from mimicd.data import compute_stats, load
from mimicd.envs import make_env
from mimicd.navigation_evaluation import evaluate_policy
from mimicd.policy import load_policy, make_policy
from mimicd.rollout import rollout

REPO = Path(__file__).resolve().parents[1]
SWAP = REPO / "datasets/swap_expert"
# eager planning: compiling the planner costs seconds per shape, and has its own test
QUIET = EnvRolloutConfig(n_episodes=6, compile="false", progress=False)


@pytest.fixture(scope="module")
def swap_data():
    data = load(SWAP)
    from mimicd.data import read_info

    return read_info(SWAP).spec, data, compute_stats(data)


@pytest.mark.parametrize(
    "method", ["diffusion", "centralized", "madiff", "latentom", "bc", "magail"]
)
def test_rollouts_of_every_method(swap_data, method):
    spec, data, stats = swap_data
    cfg = MultiAgentPolicyConfig(
        method=method, diffusion=MultiAgentDiffusionConfig(horizon=6, network=TINY)
    )
    policy = make_policy(cfg, spec, stats, data, seed=0)
    a, b = rollout(policy, "swap", 3, QUIET), rollout(policy, "swap", 3, QUIET)
    assert a["trajs"].shape == (6, 2, 100, 2) and np.isfinite(a["trajs"]).all()
    assert np.array_equal(a["trajs"], b["trajs"])  # same seed: same starts and noise
    starts = make_env("swap", 6, "paper", seed=3).reset()["agents", "observation", "state"]
    assert np.array_equal(a["trajs"][:, :, 0], starts.numpy())  # the paper's start convention
    other = rollout(policy, "swap", 4, QUIET)
    assert not np.array_equal(other["trajs"][:, :, 0], a["trajs"][:, :, 0])


def test_perfect_tracking_executes_the_planned_waypoint(swap_data):
    spec, data, stats = swap_data
    cfg = MultiAgentPolicyConfig(method="bc")
    torch.manual_seed(0)
    policy = make_policy(cfg, spec, stats, data).eval()
    fp32 = EnvRolloutConfig(n_episodes=4, amp="none", compile="false", progress=False)
    t = torch.as_tensor(rollout(policy, "swap", 0, fp32)["trajs"])  # [E, N, T, 2]
    from tensordict import TensorDict

    obs = TensorDict(
        {"agents": TensorDict({"observation": {"state": t[:, :, 10]}}, batch_size=[4, 2])},
        batch_size=[4],
    )
    policy.reset(seed=0)
    plan = policy.predict_action_chunk(obs)["agents", "action"][:, :, 0]  # BC is deterministic
    assert torch.allclose(plan, t[:, :, 11], atol=1e-5)
    limited = rollout(
        policy,
        "swap",
        0,
        EnvRolloutConfig(n_episodes=4, tracking="env", compile="false", progress=False),
    )
    steps = np.linalg.norm(np.diff(limited["trajs"], axis=2), axis=-1)
    assert steps.max() <= 0.51 + 1e-5


def test_evaluate_recipe_on_a_trained_run(tmp_path):
    import draccus

    from mimicd.config import TrainRunConfig

    run = tmp_path / "run"  # trained in process, through the train recipe's main
    args = ["--config_path=recipes/configs/smoke.yaml", f"--output_dir={run}", "--train.steps=10"]
    recipe("recipes/train.py")["main"](draccus.parse(TrainRunConfig, args=args))
    out = tmp_path / "eval"
    args = ["--checkpoint", run, "--seeds", "0,1", "--rollout.n_episodes", 5]
    args += ["--reference", SWAP, "--out", out, "--execution.num_inference_steps=4"]
    args += ["--rollout.compile", "false"]
    run_recipe("recipes/evaluate.py", *args)
    record = json.loads((out / "metrics.json").read_text())
    results = record["results"]["mimicd"]
    assert [r["seed"] for r in results] == [0, 1] and all(len(r["emd"]) == 2 for r in results)
    # the setting given replaces the run's; the others stay as trained
    assert record["execution"]["num_inference_steps"] == 4
    assert record["execution"]["n_action_steps"] == 1 and record["execution"]["sampler"] == "euler"
    trajs = np.load(out / "trajectories.npz")
    assert sorted(trajs.files) == ["mimicd_seed0", "mimicd_seed1"]
    assert trajs["mimicd_seed0"].shape == (5, 2, 100, 2)
    assert "± " in (out / "table.md").read_text()
    # in process: the same rollout, and execution settings change how it plans, not its weights
    policy, _ = load_policy(run, execution={"num_inference_steps": 4})
    five = EnvRolloutConfig(n_episodes=5, compile="false", progress=False)
    ev = evaluate_policy(policy, "swap", [0], five, None, "mimicd")
    assert np.array_equal(ev.runs["mimicd"][0][1], trajs["mimicd_seed0"])
    heun, cfg = load_policy(run, execution={"n_action_steps": 2, "sampler": "heun"})
    assert heun.n_action_steps == 2 and heun.cfg.execution.sampler == "heun"
    assert cfg.policy.diffusion.execution.num_inference_steps == 10  # as trained
    other = evaluate_policy(heun, "swap", [0], five, None, "mimicd")
    assert not np.array_equal(other.runs["mimicd"][0][1], trajs["mimicd_seed0"])
    assert load_policy(run)[0].state_dict().keys() == heun.state_dict().keys()
    with pytest.raises(ValueError, match="not execution settings: \\['horizon'\\]"):
        load_policy(run, execution={"horizon": 4})


def test_reproduce_recipe_smoke(tmp_path, capsys):
    """The reproduce recipe's command line, in process (its subprocess run is the Ctrl-C test)."""
    code, _, err = cli(
        "recipes/reproduce.py",
        "--env",
        "swap",
        "--datasets",
        SWAP,
        "--methods",
        "mimicd,bc",
        "--overrides",
        "--train.steps 20 --policy.diffusion.network.width 32 "
        "--policy.diffusion.network.obs_token_width 16 --train.compile false",
        "--seeds",
        0,
        "--n_episodes",
        3,
        "--out",
        tmp_path / "runs",
        "--progress",
        "false",
        capsys=capsys,
    )
    assert code == 0, err
    text = (tmp_path / "runs/swap/results.md").read_text()  # under --out unless --results
    assert "mimicd (swap_expert)" in text and "bc (swap_expert)" in text and "Fréchet-EMD" in text
    assert "plan frame relative, state noise 0.05" in text
    for name in ("trajectories.png", "trajectories.npz", "table.md", "metrics.json"):
        assert (tmp_path / "runs/swap/swap_expert-mimicd" / name).exists()
    # a run trained with other settings is never reused silently
    from mimicd.config import ReproduceConfig

    reproduce = recipe("recipes/reproduce.py")
    other = ReproduceConfig(
        datasets=str(SWAP),
        methods="mimicd",
        overrides="--train.steps 20 --policy.diffusion.network.width 32 "
        "--policy.diffusion.network.obs_token_width 16 --train.compile false "
        "--policy.diffusion.loss.state_noise 0.1",
        seeds="0",
        n_episodes=3,
        out=tmp_path / "runs",
        progress=False,
    )
    with pytest.raises(ValueError, match="other policy settings"):
        reproduce["main"](other)


def test_ctrl_c_in_reproduce_saves_the_run_and_evaluates_nothing_and_it_continues(tmp_path):
    """A Ctrl-C while reproduce.py trains stops the recipe (exit 130) once the step is saved,
    with nothing evaluated; the same command then continues that run and evaluates it."""
    import os
    import signal
    import threading
    import time

    from mimicd.config import ReproduceConfig

    reproduce = recipe("recipes/reproduce.py")
    cfg = ReproduceConfig(
        datasets=str(SWAP), methods="mimicd", seeds="0", n_episodes=2, out=tmp_path / "runs",
        overrides="--train.steps 160 --policy.diffusion.network.width 32 "
        "--policy.diffusion.network.obs_token_width 16 --train.compile false",
        progress=False,
    )  # fmt: skip
    run = tmp_path / "runs/swap/swap_expert-mimicd"

    def ctrl_c():
        deadline = time.monotonic() + 120
        metrics = run / "metrics.jsonl"  # its first line: the loop (and its handler) runs
        while not (metrics.exists() and metrics.read_text().strip()):
            if time.monotonic() > deadline:
                return
            time.sleep(0.005)
        os.kill(os.getpid(), signal.SIGINT)

    threading.Thread(target=ctrl_c, daemon=True).start()
    with pytest.raises(SystemExit) as stopped:
        reproduce["main"](cfg)
    assert stopped.value.code == 130
    steps = [json.loads(x)["step"] for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert steps[-1] < 160 and not (run / "table.md").exists()
    assert not (tmp_path / "runs/swap/results.md").exists()
    reproduce["main"](cfg)  # the same command: continued to the end, then evaluated
    steps = [json.loads(x)["step"] for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert steps[-1] == 160 and steps == sorted(set(steps))
    assert (run / "table.md").exists() and (tmp_path / "runs/swap/results.md").exists()
