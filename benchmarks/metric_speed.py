"""Speed of the discrete-Fréchet matrix and its EMD: 100 × 100 pairs of 100-step 2-D paths.

    uv run python -m benchmarks.metric_speed            # 2 threads, target <= 0.5 s

Uses the official swap demos against the official MIMIC-D seed-0 rollouts when the reference
data is present, random walks otherwise (speed does not depend on the values). The first call
compiles (numba, cached on disk afterwards); the median of the following calls is reported.
"""

from __future__ import annotations

import statistics
import time
from dataclasses import dataclass

import draccus
import numba
import numpy as np

from benchmarks.common import header
from mimicd.metrics import frechet_emd, frechet_matrix
from mimicd.reference import reference_dir


@dataclass
class Config:
    threads: int = 2
    repeats: int = 10


def main(cfg: Config):
    numba.set_num_threads(cfg.threads)
    header()
    ref = reference_dir()
    if ref is not None:
        a = np.load(ref / "swap/expert_data1_100_traj.npy")
        b = np.load(ref / "swap_sampled.npz")["ours_seed0"][:, 0].astype(np.float64)
        source = "official swap demos vs ours_seed0 (agent 1)"
    else:
        rng = np.random.default_rng(0)
        a, b = np.cumsum(rng.standard_normal((2, 100, 100, 2)), axis=2)
        source = "random walks"
    t0 = time.perf_counter()
    frechet_matrix(a, b)
    first = time.perf_counter() - t0
    times = {"frechet_matrix": [], "frechet_emd": []}
    for _ in range(cfg.repeats):
        for name, fn in (("frechet_matrix", frechet_matrix), ("frechet_emd", frechet_emd)):
            t0 = time.perf_counter()
            fn(a, b)
            times[name].append(time.perf_counter() - t0)
    print(f"{source}; {cfg.threads} threads; first call (compile or load cache) {first:.2f} s")
    for name, t in times.items():
        print(f"{name:15s} median {statistics.median(t) * 1e3:7.1f} ms  (100 x 100 pairs, T = 100)")


if __name__ == "__main__":
    main(draccus.parse(Config))
