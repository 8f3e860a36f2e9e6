"""What the benchmarks share: synthetic data, the paper-size trainer, interleaved timing.

Benchmarks run as modules from the repository root (``uv run python -m benchmarks.<name>``), so
this is an ordinary package import.
"""

from __future__ import annotations

import dataclasses
import statistics
import time
from pathlib import Path

import numpy as np

from mimicd.config import MultiAgentPolicyConfig, TrainConfig, TrainRunConfig
from mimicd.data import AgentSpec, DatasetSpec, MultiAgentDatasetWriter, load
from mimicd.hardware import busy_warning, describe
from mimicd.policy import make_policy
from mimicd.run import TrainingData, make_trainer
from mimicd.runtime import Runtime
from mimicd.trainer import Trainer


def make_data(root: Path, n_agents: int = 2):
    """100 synthetic episodes of 100 frames, random walks of ``n_agents`` planar agents."""
    xy = ("x", "y")
    spec = DatasetSpec(tuple(AgentSpec(f"agent_{k}", xy, xy) for k in range(n_agents)), fps=10)
    rng = np.random.default_rng(0)
    with MultiAgentDatasetWriter.create(root, spec, tasks=["t"]) as w:
        for _ in range(100):
            path = np.cumsum(rng.standard_normal((n_agents, 101, 2)).astype(np.float32) * 0.2, 1)
            w.add_episode(
                {f"agent_{k}": path[k, :-1] for k in range(n_agents)},
                {f"agent_{k}": path[k, 1:] for k in range(n_agents)},
                task="t",
            )
    return spec, load(root)


def header() -> None:
    """Print the machine every benchmark's numbers come from (CPU, bf16 support, threads, torch)."""
    print(describe())
    if warning := busy_warning():
        print(warning)


def paper_trainer(
    spec, data, stats, out: Path, amp: str, compile: bool, width: int = 256
) -> Trainer:
    """A trainer of the paper-size MIMIC-D policy (seed 0; or another DiT ``width``) on
    ``data``: batch 32 per agent, independent draws, on the CPU, writing only under ``out``."""
    policy = MultiAgentPolicyConfig()  # paper size
    if width != 256:
        network = dataclasses.replace(
            policy.diffusion.network, width=width, obs_token_width=width // 2
        )
        policy.diffusion = dataclasses.replace(policy.diffusion, network=network)
    cfg = TrainRunConfig(
        policy=policy,
        train=TrainConfig(steps=10**6, amp=amp, compile=compile, device="cpu", progress=False),
    )
    policy = make_policy(cfg.policy, spec, stats, data, seed=0)
    training = TrainingData(out, spec, data, stats, num_episodes=100)
    return make_trainer(cfg, policy, training, out, Runtime.for_training(cfg.train), lambda _: None)


def interleaved(fns: dict, repeats: int, warmup: int = 3) -> dict[str, float]:
    """Median seconds of each callable, timed in turn within every repeat."""
    for fn in fns.values():
        for _ in range(warmup):
            fn()
    times = {k: [] for k in fns}
    for _ in range(repeats):
        for k, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[k].append(time.perf_counter() - t0)
    return {k: statistics.median(v) for k, v in times.items()}
