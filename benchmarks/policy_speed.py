"""Training-step time and planning latency of the paper-size MIMIC-D policy (2 agents).

    uv run python benchmarks/policy_speed.py                 # 2 threads
    uv run python benchmarks/policy_speed.py --threads 4 --repeats 30 --no-compile

Training: one joint step (both heads on 32 windows each, independent draws, backward, grad clip,
fused AdamW, EMA) through :class:`mimicd.trainer.Trainer`, in fp32, with bf16 autocast, and with
bf16 + ``torch.compile``. Planning: one plan of one agent (N = 10 Euler steps, inpainting) at
batch 1 and at batch 100, fp32 and bf16 autocast, eager and through the compiled planner
(``policy.compile_planner()``: Inductor with frozen weights; compiled during warm-up). The
variants are timed in turn within each repeat (these machines are noisy) and the medians
printed. Data: 100 synthetic 2-agent episodes of 100 frames (speed does not depend on the
values).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from contextlib import nullcontext
from pathlib import Path

import numpy as np
import torch

from mimicd.config import PolicyConfig, TrainConfig
from mimicd.data import AgentSpec, DatasetSpec, MultiAgentDatasetWriter, compute_stats, load
from mimicd.factory import make_policy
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


def paper_trainer(spec, data, stats, out: Path, amp: str, compile: bool) -> Trainer:
    """A trainer of the paper-size MIMIC-D policy (seed 0) on ``data``: batch 32 per agent,
    independent draws, on the CPU, writing only under ``out``."""
    pcfg = PolicyConfig()  # paper size
    torch.manual_seed(0)
    policy = make_policy(pcfg, spec, stats, data)
    tcfg = TrainConfig(
        steps=10**6, amp=amp, compile=compile, device="cpu", progress=False, batching="independent"
    )
    return Trainer(policy, data, pcfg.horizon, tcfg, out, {}, spec, stats)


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


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--no-compile", action="store_true", help="skip the torch.compile variant")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    with tempfile.TemporaryDirectory() as tmp:
        spec, data = make_data(Path(tmp) / "ds")
        stats = compute_stats(data)
        variants = {"fp32": ("none", False), "bf16": ("bf16", False)}
        if not args.no_compile:
            variants["bf16+compile"] = ("bf16", True)
        steps, policies = {}, {}
        for name, (amp, comp) in variants.items():
            trainer = paper_trainer(spec, data, stats, Path(tmp) / name, amp, comp)
            policy = trainer.policy
            t0 = time.perf_counter()
            trainer.train_step()
            print(f"{name}: first step (incl. compile) {time.perf_counter() - t0:.1f} s")
            steps[name], policies[name] = trainer.train_step, policy
        n = sum(p.numel() for p in policies["fp32"].heads[0].parameters())
        for name, t in interleaved(steps, args.repeats).items():
            print(
                f"train step  {name:13s} {t * 1e3:7.1f} ms  ({2 * 32 / t:5.0f} samples/s; "
                f"2 agents x batch 32; {n / 1e6:.2f} M params per agent; {args.threads} threads)"
            )
        eager = policies["fp32"].eval()
        compiled = policies["bf16"].eval()
        compiled.compile_planner()  # Inductor, frozen weights (compiles at the first plan)
        for b in (1, 100):
            obs = data[:b]
            plans = {}
            for name in ("fp32", "bf16", "fp32+compile", "bf16+compile"):
                ctx = (
                    torch.autocast("cpu", dtype=torch.bfloat16)
                    if name.startswith("bf16")
                    else nullcontext()
                )
                policy = compiled if name.endswith("compile") else eager

                def plan(obs=obs, ctx=ctx, policy=policy):
                    with ctx, torch.inference_mode():
                        policy.plan(0, obs, None)

                plans[name] = plan
            for name, t in interleaved(plans, args.repeats if b == 1 else 5).items():
                print(f"plan        {name:13s} {t * 1e3:7.1f} ms  (one agent, batch {b}, N = 10)")


if __name__ == "__main__":
    main()
