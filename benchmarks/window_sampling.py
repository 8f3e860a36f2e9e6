"""Window sampling rate: batches/s of B windows × H steps from a loaded dataset.

    uv run python -m benchmarks.window_sampling                       # official swap, 256 × 25
    uv run python -m benchmarks.window_sampling --dataset DIR --batch 256 --horizon 25

Compares mimicd's index-gathering WindowSampler with TorchRL's SliceSampler + ReplayBuffer over
the same in-memory TensorDict (SliceSampler draws whole in-episode slices; it cannot end-pad, so
it is timed with strict_length=False, the closest equivalent). Medians over repeats, 2 threads.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import draccus
import torch

from benchmarks.common import header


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


@dataclass
class Config:
    dataset: Path | None = None  # dataset folder (default: import the official swap data)
    batch: int = 256  # windows per batch
    horizon: int = 25
    batches: int = 1000  # batches per repeat
    repeats: int = 5
    threads: int = 2


def main(cfg: Config):
    torch.set_num_threads(cfg.threads)
    header()

    from torchrl.data import LazyTensorStorage, ReplayBuffer, SliceSampler

    from mimicd import keys
    from mimicd.data import WindowSampler, import_official, load
    from mimicd.reference import require_reference_dir

    with tempfile.TemporaryDirectory() as tmp:
        dataset = cfg.dataset or import_official(
            "swap", require_reference_dir() / "swap", Path(tmp) / "swap"
        )
        td = load(dataset)
    sampler = WindowSampler(
        td, horizon=cfg.horizon, batch_size=cfg.batch, generator=torch.Generator().manual_seed(0)
    )
    ours = rate(sampler.sample, cfg.batches, cfg.repeats)

    rb = ReplayBuffer(
        storage=LazyTensorStorage(td.shape[0]),
        sampler=SliceSampler(slice_len=cfg.horizon, traj_key=keys.EPISODE, strict_length=False),
        batch_size=cfg.batch * cfg.horizon,
    )
    rb.extend(td)
    theirs = rate(rb.sample, max(cfg.batches // 10, 20), cfg.repeats)

    print(f"dataset {dataset}: {td.shape[0]} frames, {td[keys.AGENTS].shape[1]} agents")
    print(
        f"WindowSampler (index gathering)   {ours:10.0f} batches/s of {cfg.batch} x {cfg.horizon}"
    )
    print(
        f"TorchRL SliceSampler+ReplayBuffer {theirs:10.0f} batches/s of {cfg.batch} x {cfg.horizon}"
    )
    print(
        f"ratio {ours / theirs:.1f}x   target >= 1000 batches/s: "
        f"{'met' if ours >= 1000 else 'MISSED'}"
    )


if __name__ == "__main__":
    main(draccus.parse(Config))
