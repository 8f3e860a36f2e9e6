"""Does bf16 autocast change training? The same run in fp32 and bf16, loss curves side by side.

    uv run python benchmarks/amp_loss_curve.py                       # official swap, 400 steps
    uv run python benchmarks/amp_loss_curve.py --dataset DIR --steps 1000

Paper-size MIMIC-D (2 × 3.9 M parameters), batch 32 per agent, independent draws, same seed and
data order; prints the mean joint loss per window of ``--window`` steps for each precision and
the wall time per step. The EDM loss is noisy (random σ per sample), so compare window means.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import torch

from mimicd.config import PolicyConfig, TrainConfig
from mimicd.data import compute_stats, load, read_info, resolve_dataset
from mimicd.factory import make_policy
from mimicd.trainer import Trainer


def curve(dataset: Path, amp: str, steps: int, window: int, out: Path):
    info, data = read_info(dataset), load(dataset)
    stats = compute_stats(data)
    pcfg = PolicyConfig()
    torch.manual_seed(0)
    policy = make_policy(pcfg, info.spec, stats, data)
    tcfg = TrainConfig(
        steps=steps,
        amp=amp,
        device="cpu",
        batching="independent",
        log_every=window,
        checkpoint_every=steps,
        progress=False,
    )
    t = Trainer(policy, data, pcfg.horizon, tcfg, out / amp, {}, info.spec, stats)
    t0 = time.perf_counter()
    t.fit()
    wall = (time.perf_counter() - t0) / steps
    records = [json.loads(x) for x in (out / amp / "metrics.jsonl").read_text().splitlines()]
    return [r["loss"] for r in records], wall


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--dataset", default="official:swap")
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--window", type=int, default=50)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    dataset = resolve_dataset(args.dataset)
    with tempfile.TemporaryDirectory() as tmp:
        res = {
            amp: curve(dataset, amp, args.steps, args.window, Path(tmp)) for amp in ("none", "bf16")
        }
    print(f"{'steps':>10s}  {'fp32 loss':>9s}  {'bf16 loss':>9s}")
    for k, (a, b) in enumerate(zip(res["none"][0], res["bf16"][0], strict=True)):
        print(f"{k * args.window:5d}-{(k + 1) * args.window:<4d}  {a:9.4f}  {b:9.4f}")
    for amp, (_, wall) in res.items():
        print(f"{amp}: {wall * 1e3:.0f} ms per step (incl. logging and the final checkpoint)")


if __name__ == "__main__":
    main()
