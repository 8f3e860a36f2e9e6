"""Training-step time and planning latency of the paper-size MIMIC-D policy (2 agents).

    uv run python -m benchmarks.policy_speed                 # 2 threads
    uv run python -m benchmarks.policy_speed --threads 4 --repeats 30 --compile false
    uv run python -m benchmarks.policy_speed --width 128      # the main job's network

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

import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import draccus
import torch

from benchmarks.common import header, interleaved, make_data, paper_trainer
from mimicd.data import compute_stats
from mimicd.hardware import autocast


@dataclass
class Config:
    threads: int = 2
    repeats: int = 20
    compile: bool = True  # also time the torch.compile variant
    width: int = 256  # DiT width (paper: 256)


def main(cfg: Config):
    torch.set_num_threads(cfg.threads)
    header()
    with tempfile.TemporaryDirectory() as tmp:
        spec, data = make_data(Path(tmp) / "ds")
        stats = compute_stats(data)
        variants = {"fp32": ("none", False), "bf16": ("bf16", False)}
        if not (not cfg.compile):
            variants["bf16+compile"] = ("bf16", True)
        steps, policies = {}, {}
        for name, (amp, comp) in variants.items():
            trainer = paper_trainer(spec, data, stats, Path(tmp) / name, amp, comp, cfg.width)
            policy = trainer.policy
            t0 = time.perf_counter()
            trainer.train_step()
            print(f"{name}: first step (incl. compile) {time.perf_counter() - t0:.1f} s")
            steps[name], policies[name] = trainer.train_step, policy
        n = sum(p.numel() for p in policies["fp32"].heads[0].parameters())
        for name, t in interleaved(steps, cfg.repeats).items():
            print(
                f"train step  {name:13s} {t * 1e3:7.1f} ms  ({2 * 32 / t:5.0f} samples/s; "
                f"2 agents x batch 32; {n / 1e6:.2f} M params per agent; {cfg.threads} threads)"
            )
        eager = policies["fp32"].eval()
        compiled = policies["bf16"].eval()
        compiled.compile_planner()  # Inductor, frozen weights (compiles at the first plan)
        for b in (1, 100):
            obs = data[:b]
            plans = {}
            for name in ("fp32", "bf16", "fp32+compile", "bf16+compile"):
                ctx = autocast("bf16" if name.startswith("bf16") else "none")
                policy = compiled if name.endswith("compile") else eager

                def plan(obs=obs, ctx=ctx, policy=policy):
                    with ctx, torch.inference_mode():
                        policy.plan(0, obs, None)

                plans[name] = plan
            for name, t in interleaved(plans, cfg.repeats if b == 1 else 5).items():
                print(f"plan        {name:13s} {t * 1e3:7.1f} ms  (one agent, batch {b}, N = 10)")


if __name__ == "__main__":
    main(draccus.parse(Config))
