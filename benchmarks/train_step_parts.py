"""Where a paper-size training step's time goes: the parts of one joint step, timed alone.

    uv run python -m benchmarks.train_step_parts                  # bf16 + torch.compile, 2 threads
    uv run python -m benchmarks.train_step_parts --compile false --agents 3
    uv run python -m benchmarks.train_step_parts --profile true        # + time per kind of op

The step is :meth:`mimicd.trainer.Trainer.train_step` on the paper-size MIMIC-D policy (width 256,
depth 3, batch 32 per agent, independent draws). Its parts, each timed on its own with the same
trainer: drawing the windows, the joint forward pass (every agent's EDM loss), forward +
backward, the global gradient-norm clip, the fused AdamW step and the EMA update; then the whole
step. One head's DiT alone (forward, forward + backward on a batch of 32) is timed too. Parts
are timed in turn within each repeat and the medians printed (these machines are noisy).
``--profile`` then runs whole steps under ``torch.profiler`` and prints the self time per kind
of op, the matmuls' share first. Data: ``policy_speed.make_data``'s synthetic episodes (speed
does not depend on the values).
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
    agents: int = 2
    threads: int = 2
    repeats: int = 15
    compile: bool = True  # torch.compile the networks (False: bf16 eager)
    profile: bool = False  # also profile whole steps: time per kind of op


def main(cfg: Config):
    torch.set_num_threads(cfg.threads)
    header()
    with tempfile.TemporaryDirectory() as tmp:
        spec, data = make_data(Path(tmp) / "ds", cfg.agents)
        stats = compute_stats(data)
        tr = paper_trainer(spec, data, stats, Path(tmp) / "run", "bf16", not (not cfg.compile))
        t0 = time.perf_counter()
        tr.train_step()
        print(f"first step (with any compiling) {time.perf_counter() - t0:.1f} s")
        batch = tr.next_batch()

        def forward():
            with autocast("bf16"):
                return tr.policy(batch, generator=tr.noise_gen)

        def forward_backward():
            out = forward()
            tr.optimizer.zero_grad(set_to_none=True)
            out["loss"].backward()

        net = tr.policy.heads[0].net
        x = torch.randn(32, net.cfg.horizon, 2)  # one head's inputs: plans, noise levels, obs
        c, o = torch.randn(32), torch.randn(32, net.cfg.obs_dim)

        def dit_forward():
            with autocast("bf16"):
                return net(x, c, o)

        def dit_forward_backward():
            net.zero_grad(set_to_none=True)
            dit_forward().float().square().sum().backward()

        forward_backward()
        parts = {
            "draw windows": tr.next_batch,
            "forward (all agents)": forward,
            "forward + backward": forward_backward,
            "clip grad norm": lambda: torch.nn.utils.clip_grad_norm_(tr.params, 1.0),
            "AdamW step (fused)": tr.optimizer.step,
            "EMA update": lambda: tr.ema.update_parameters(tr.policy),
            "whole train_step": tr.train_step,
            "one DiT, forward": dit_forward,
            "one DiT, forward + backward": dit_forward_backward,
        }
        n = sum(p.numel() for p in tr.params)
        mode = "bf16 eager" if (not cfg.compile) else "bf16 + compile"
        print(f"{cfg.agents} agents x batch 32, {n / 1e6:.2f} M parameters, {mode}")
        for name, t in interleaved(parts, cfg.repeats).items():
            print(f"{name:28s} {t * 1e3:7.1f} ms")
        if cfg.profile:
            profile_steps(tr.train_step, cfg.repeats)


MATMULS = ("aten::mm", "aten::addmm", "aten::bmm", "aten::baddbmm")


def profile_steps(step, n: int) -> None:
    """Self CPU time per op over ``n`` whole steps, per step: the matmuls' share first."""
    with torch.profiler.profile(activities=[torch.profiler.ProfilerActivity.CPU]) as prof:
        for _ in range(n):
            step()
    events = prof.key_averages()
    total = sum(e.self_cpu_time_total for e in events) / n / 1e3
    matmul = sum(e.self_cpu_time_total for e in events if e.key in MATMULS) / n / 1e3
    print(f"profiled, per step: {total:.1f} ms of self CPU time, matmuls {matmul:.1f} ms")
    for e in sorted(events, key=lambda e: -e.self_cpu_time_total)[:12]:
        per_step = e.self_cpu_time_total / n / 1e3
        print(f"  {e.key[:48]:48s} {per_step:6.1f} ms  {e.count // n:4d} calls")


if __name__ == "__main__":
    main(draccus.parse(Config))
