"""One seed of the swap evaluation: 100 episodes x 99 replans x 2 agents (h = 1, N = 10 Euler),
paper-size MIMIC-D, in fp32, in bf16 autocast and with a compiled planner (bf16); and what each
changes in the metrics against fp32.

    uv run python -m benchmarks.eval_speed --checkpoint outputs/train/swap_mimicd
    uv run python -m benchmarks.eval_speed            # untrained paper-size model (speed only)
    uv run python -m benchmarks.eval_speed --precisions bf16
    uv run python -m benchmarks.eval_speed --width 128 --plan_frame relative   # main-job size

Target: <= 60 s per seed on the 2-core CPU (the official loop: 8.2 s per episode, 13.7 min).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import draccus
import numpy as np
import torch

from benchmarks.common import header
from mimicd.config import EnvRolloutConfig, MultiAgentPolicyConfig
from mimicd.data import compute_stats, load, read_info
from mimicd.hardware import autocast
from mimicd.navigation_evaluation import dataset_reference, score
from mimicd.policy import load_policy, make_policy
from mimicd.rollout import make_eval_env, rollout


@dataclass
class Config:
    checkpoint: str | None = None  # a trained run (default: a fresh paper-size policy)
    threads: int = 2
    episodes: int = 100
    # comma-separated: none, bf16, none+compile, bf16+compile (compiled planners are warmed up
    # before timing; the compile time is printed apart)
    precisions: str = "none,bf16,bf16+compile"
    repeats: int = 1  # runs per variant (median printed)
    width: int = 256  # DiT width of the fresh policy (paper: 256)
    plan_frame: str = "absolute"  # of the fresh policy: absolute (official) | relative


def main(cfg: Config):
    torch.set_num_threads(cfg.threads)
    header()
    if cfg.checkpoint:
        policy, _ = load_policy(cfg.checkpoint)
    else:
        root = "datasets/swap_expert"
        data = load(root)
        pc = MultiAgentPolicyConfig()
        network = dataclasses.replace(
            pc.diffusion.network, width=cfg.width, obs_token_width=cfg.width // 2
        )
        pc.diffusion = dataclasses.replace(pc.diffusion, network=network, plan_frame=cfg.plan_frame)
        policy = make_policy(pc, read_info(root).spec, compute_stats(data), data)
    reference = dataset_reference("datasets/swap_expert")
    scores, seconds = {}, {}
    precisions = cfg.precisions.split(",")
    for _ in range(cfg.repeats):  # variants in turn within each repeat: the machine is noisy
        for variant in precisions:
            amp, _, compiled = variant.partition("+")
            compile_ = "true" if compiled else "false"
            rc = EnvRolloutConfig(
                n_episodes=cfg.episodes, amp=amp, compile=compile_, progress=False
            )
            if compiled:
                print(f"{variant}: compiled in {warm_up(policy, rc):.1f} s")
            out = rollout(policy, "swap", 0, rc)
            scores[variant] = score(out["trajs"], "swap", reference)
            seconds.setdefault(variant, []).append(float(out["seconds"]))
            print(
                f"{variant:12s}: {seconds[variant][-1]:6.1f} s for {cfg.episodes} episodes x 99 "
                f"steps x 2 agents; collisions {scores[variant]['collisions']}, EMD "
                f"{np.round(scores[variant]['emd'], 4).tolist()}"
            )
    if cfg.repeats > 1:
        for variant, ts in seconds.items():
            print(f"{variant:12s}: median {np.median(ts):6.1f} s over {len(ts)} runs")
    if "none" in scores:
        for variant in scores:
            if variant == "none":
                continue
            d = np.abs(np.array(scores[variant]["emd"]) - np.array(scores["none"]["emd"]))
            dc = scores[variant]["collisions"]["total"] - scores["none"]["collisions"]["total"]
            print(
                f"{variant} - fp32: total collisions {dc:+d}, EMD |difference| "
                f"{np.round(d, 4).tolist()}"
            )


def warm_up(policy, cfg: EnvRolloutConfig) -> float:
    """Compile the planner for this batch size and precision; returns the seconds it took."""
    t0 = time.perf_counter()
    policy.eval()
    policy.compile_planner()
    policy.reset(seed=0)
    obs = make_eval_env("swap", 0, cfg).reset()
    amp = autocast(cfg.amp)
    with amp:
        policy.predict_action_chunk(obs)
    return time.perf_counter() - t0


if __name__ == "__main__":
    main(draccus.parse(Config))
