"""Where a swap Fréchet-EMD comes from: per seed, and split by coordination mode.

    uv run python benchmarks/emd_breakdown.py --trajectories outputs/eval/paper50k/trajectories.npz
    uv run python benchmarks/emd_breakdown.py --official ours          # the official rollouts

For each array (one seed of 100 generated episodes) and each agent, the optimal transport plan
between the generated trajectories and the expert set (the 100 official swap demos, the same
reference as ``recipes/evaluate.py --reference official``) gives each generated trajectory the
cost it carries, so the EMD is the mean of those costs. The costs are pooled over the arrays and
split by the swap mode of the episode (``mimicd.modes``): the mode's share of the episodes, its
mean cost and its contribution to the EMD (share × mean cost; the contributions sum to the pooled
mean EMD). The expert set's own mode shares are printed for comparison.
"""

from __future__ import annotations

import argparse

import numpy as np
import ot

from mimicd.evaluation import load_arrays, official_reference
from mimicd.metrics import frechet_matrix
from mimicd.modes import swap_modes
from mimicd.reference import require_reference_dir


def transport_costs(generated: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Cost each generated trajectory ``(n, T, 2)`` carries in the exact EMD to ``reference``."""
    cost = frechet_matrix(generated, reference)
    n, m = cost.shape
    plan = ot.emd(np.full(n, 1.0 / n), np.full(m, 1.0 / m), cost)
    return (plan * cost).sum(1) * n


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--trajectories", help=".npz of (episodes, 2, T, 2) arrays (evaluate --out)")
    src.add_argument("--official", metavar="METHOD", help="official rollouts METHOD_seedN: ours, …")
    args = ap.parse_args()
    root = require_reference_dir()
    reference = official_reference("swap", root)
    path = root / "swap_sampled.npz" if args.official else args.trajectories
    try:
        runs = load_arrays(path, args.official)
    except ValueError as e:
        raise SystemExit(str(e)) from None

    costs = {0: [], 1: []}
    modes = []
    print(f"{'array':>22s}  EMD agent_0  agent_1")
    for method, seeds in runs.items():
        for seed, trajs in seeds:
            name = f"{method}, seed {seed}"
            trajs = np.asarray(trajs, dtype=np.float64)
            if trajs.ndim != 4 or trajs.shape[1] != 2 or trajs.shape[-1] != 2:
                raise SystemExit(f"{name}: expected (episodes, 2, T, 2) paths, got {trajs.shape}")
            for a in (0, 1):
                costs[a].append(transport_costs(trajs[:, a], reference[:, a]))
            modes.append(swap_modes(trajs[:, 0], trajs[:, 1]))
            print(f"{name:>22s}  {costs[0][-1].mean():11.4f}  {costs[1][-1].mean():7.4f}")
    emd = np.array([[c.mean() for c in costs[a]] for a in (0, 1)])
    spread = "  ".join(f"{e.mean():.4f} ± {e.std():.4f}" for e in emd)
    print(f"{'mean ± std':>22s}  {spread}")

    modes = np.concatenate(modes)
    ref_modes = swap_modes(reference[:, 0], reference[:, 1])
    ref_share = np.bincount(ref_modes, minlength=7)[1:] / len(reference)
    for a in (0, 1):
        c = np.concatenate(costs[a])
        print(f"\nagent_{a}: pooled EMD {c.mean():.4f}, split by mode")
        print("mode  expert share  share  mean cost  contribution")
        for m in range(1, 7):
            sel = modes == m
            mean = c[sel].mean() if sel.any() else float("nan")
            share, part = sel.mean(), c[sel].sum() / len(c)
            print(f"{m:4d}  {ref_share[m - 1]:12.2f}  {share:5.3f}  {mean:9.3f}  {part:12.3f}")


if __name__ == "__main__":
    main()
