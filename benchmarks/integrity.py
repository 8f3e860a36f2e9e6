"""What the dataset seal catches, and what it costs.

    uv run python -m benchmarks.integrity                                  # shipped swap dataset
    uv run python -m benchmarks.integrity --dataset DIR --flips 300 --seed 0

Flips one random bit of the frame parquet file in ``--flips`` copies of the dataset and reads
each copy twice: with the seal (:func:`mimicd.data.verify`, what ``load()`` runs) and with the
seal ignored (the reader's structural checks alone, as for a dataset without checksums). Each
read is *refused* (an error), *same* (exactly the original frames) or *other* (different frames,
no error). Then times ``load()`` of the intact dataset with and without verification (median of
``--repeats``).
"""

from __future__ import annotations

import random
import shutil
import statistics
import tempfile
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from unittest import mock

import draccus
import torch

from benchmarks.common import header
from mimicd.data import DatasetError, integrity, load


@dataclass
class Config:
    dataset: Path = Path("datasets/swap_expert")
    flips: int = 300  # damaged copies
    seed: int = 0
    repeats: int = 20  # timed loads


def outcome(root: Path, original, sealed: bool) -> str:
    with mock.patch.object(integrity, "verify", integrity.verify if sealed else lambda r: False):
        try:
            td = load(root)
        except DatasetError:
            return "refused"
        except Exception as e:  # not a mimicd error: counted apart
            return f"crashed ({type(e).__name__})"
    keys = original.keys(True, True)
    return "same" if all(torch.equal(td[k], original[k]) for k in keys) else "other"


def main(cfg: Config) -> None:
    header()
    original = load(cfg.dataset)
    frames = sorted((cfg.dataset / "data").glob("chunk-*/file-*.parquet"))[0]
    rel = frames.relative_to(cfg.dataset)
    rng = random.Random(cfg.seed)
    counts = {True: Counter(), False: Counter()}
    with tempfile.TemporaryDirectory() as tmp:
        copy = Path(tmp) / "ds"
        for _ in range(cfg.flips):
            shutil.rmtree(copy, ignore_errors=True)
            shutil.copytree(cfg.dataset, copy)
            data = bytearray((copy / rel).read_bytes())
            data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
            (copy / rel).write_bytes(bytes(data))
            for sealed in (True, False):
                counts[sealed][outcome(copy, original, sealed)] += 1
    print(
        f"{cfg.dataset}: {cfg.flips} single-bit flips in {rel} ({len(data)} bytes), seed {cfg.seed}"
    )
    for sealed, c in counts.items():
        label = "with the seal   " if sealed else "structural only "
        print(f"  {label}: " + ", ".join(f"{k} {v}" for k, v in sorted(c.items())))

    def timed(sealed: bool) -> float:
        runs = []
        with mock.patch.object(integrity, "verify", integrity.verify if sealed else lambda r: 0):
            for _ in range(cfg.repeats):
                t0 = time.perf_counter()
                load(cfg.dataset)
                runs.append(time.perf_counter() - t0)
        return statistics.median(runs)

    load(cfg.dataset)  # warm the page cache
    with_seal, without = timed(True), timed(False)
    print(f"load(): {with_seal * 1e3:.1f} ms verified, {without * 1e3:.1f} ms unverified")


if __name__ == "__main__":
    main(draccus.parse(Config))
