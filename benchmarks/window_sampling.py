"""Window sampling rate: batches/s of B windows × H steps from a loaded dataset.

    uv run python benchmarks/window_sampling.py                       # official swap, 256 × 25
    uv run python benchmarks/window_sampling.py --dataset DIR --batch 256 --horizon 25

Compares mimicd's index-gathering WindowSampler with TorchRL's SliceSampler + ReplayBuffer over
the same in-memory TensorDict (SliceSampler draws whole in-episode slices; it cannot end-pad, so
it is timed with strict_length=False, the closest equivalent). Medians over repeats, 2 threads.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import torch


def rate(fn, n: int, repeats: int) -> float:
    for _ in range(50):
        fn()  # warm-up
    runs = []
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(n):
            fn()
        runs.append(n / (time.perf_counter() - t))
    return statistics.median(runs)


def main() -> None:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument(
        "--dataset", type=Path, help="dataset folder (default: import the official swap data)"
    )
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--horizon", type=int, default=25)
    p.add_argument("--batches", type=int, default=1000, help="batches per repeat")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--threads", type=int, default=2)
    args = p.parse_args()
    torch.set_num_threads(args.threads)

    from torchrl.data import LazyTensorStorage, ReplayBuffer, SliceSampler

    from mimicd import keys
    from mimicd.data import WindowSampler, import_official, load
    from mimicd.reference import require_reference_dir

    with tempfile.TemporaryDirectory() as tmp:
        dataset = args.dataset or import_official(
            "swap", require_reference_dir() / "swap", Path(tmp) / "swap"
        )
        td = load(dataset)
    sampler = WindowSampler(
        td, horizon=args.horizon, batch_size=args.batch, generator=torch.Generator().manual_seed(0)
    )
    ours = rate(sampler.sample, args.batches, args.repeats)

    rb = ReplayBuffer(
        storage=LazyTensorStorage(td.shape[0]),
        sampler=SliceSampler(slice_len=args.horizon, traj_key=keys.EPISODE, strict_length=False),
        batch_size=args.batch * args.horizon,
    )
    rb.extend(td)
    theirs = rate(rb.sample, max(args.batches // 10, 20), args.repeats)

    print(f"dataset {dataset}: {td.shape[0]} frames, {td[keys.AGENTS].shape[1]} agents")
    print(
        f"WindowSampler (index gathering)   {ours:10.0f} batches/s of {args.batch} x {args.horizon}"
    )
    print(
        f"TorchRL SliceSampler+ReplayBuffer {theirs:10.0f} batches/s of {args.batch} x "
        f"{args.horizon}"
    )
    print(
        f"ratio {ours / theirs:.1f}x   target >= 1000 batches/s: "
        f"{'met' if ours >= 1000 else 'MISSED'}"
    )


if __name__ == "__main__":
    main()
