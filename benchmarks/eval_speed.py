"""One seed of the swap evaluation: 100 episodes x 99 replans x 2 agents (h = 1, N = 10 Euler),
paper-size MIMIC-D, in fp32 and in bf16 autocast; and what bf16 changes in the metrics.

    uv run python benchmarks/eval_speed.py --checkpoint outputs/train/swap_mimicd
    uv run python benchmarks/eval_speed.py            # untrained paper-size model (speed only)
    uv run python benchmarks/eval_speed.py --precisions bf16

Target: <= 60 s per seed on the 2-core CPU (the official loop: 8.2 s per episode, 13.7 min).
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from mimicd.checkpoint import load_policy
from mimicd.config import PolicyConfig
from mimicd.data import compute_stats, load, read_info
from mimicd.evaluation import dataset_reference, score
from mimicd.factory import make_policy
from mimicd.rollout import RolloutConfig, rollout


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--checkpoint", default=None)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--precisions", default="none,bf16", help="comma-separated: none, bf16")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    if args.checkpoint:
        policy, _ = load_policy(args.checkpoint)
    else:
        root = "datasets/swap_expert"
        data = load(root)
        policy = make_policy(PolicyConfig(), read_info(root).spec, compute_stats(data), data)
    reference = dataset_reference("datasets/swap_expert")
    scores = {}
    precisions = args.precisions.split(",")
    for amp in precisions:
        out = rollout(policy, RolloutConfig(n_episodes=args.episodes, amp=amp, progress=False))
        scores[amp] = score(out["trajs"], "swap", reference)
        print(
            f"{amp:5s}: {float(out['seconds']):6.1f} s for {args.episodes} episodes x 99 steps "
            f"x 2 agents; collisions {scores[amp]['collisions']}, EMD "
            f"{np.round(scores[amp]['emd'], 4).tolist()}"
        )
    if len(scores) == 2:
        d = np.abs(np.array(scores["bf16"]["emd"]) - np.array(scores["none"]["emd"]))
        dc = scores["bf16"]["collisions"]["total"] - scores["none"]["collisions"]["total"]
        print(f"bf16 - fp32: total collisions {dc:+d}, EMD |difference| {np.round(d, 4).tolist()}")


if __name__ == "__main__":
    main()
