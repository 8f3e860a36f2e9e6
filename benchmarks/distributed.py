"""Two processes against one on the same cores: torchrun training and evaluation throughput.

    uv run python -m benchmarks.distributed                     # both parts
    uv run python -m benchmarks.distributed --part train --steps 80

Training: the paper-size swap MIMIC-D (2 agents, global batch 32 windows per agent) on 100
synthetic episodes, through ``recipes/train.py`` itself: one process with 2 threads, then
``torchrun --nproc_per_node=2`` with 1 thread per process (gloo), alternated ``repeats`` times.
Samples/s = 2 agents × 32 windows × the steps/s rank 0 logs, over the steps after the first
log window (start-up excluded). Evaluation: ``recipes/evaluate.py`` on ``models/swap_mimicd``
over 2 seeds (100 episodes each), one process with 2 threads against 2 ranks with 1 thread;
the wall time of the rollouts each reports. Both under the same amp / compile settings.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import draccus

from benchmarks.common import header, make_data

REPO = Path(__file__).resolve().parents[1]
TORCHRUN = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2"]


@dataclass
class Config:
    part: str = "all"  # all | train | evaluate
    steps: int = 60  # per training run
    log_every: int = 20
    repeats: int = 2  # training runs of each kind, alternated
    amp: str = "auto"  # training and planning precision (auto: bf16 where native)
    seeds: str = "0,10"  # evaluation seeds (one per rank)
    checkpoint: str = "models/swap_mimicd"


def _run(cmd: list[str]) -> tuple[str, float]:
    t0 = time.perf_counter()
    env = {**os.environ, "OMP_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1", "WANDB_MODE": "disabled"}
    proc = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    return proc.stdout + proc.stderr, time.perf_counter() - t0


def train(cfg: Config, tmp: Path) -> None:
    make_data(tmp / "ds")
    common = [
        "recipes/train.py",
        "--config_path=recipes/configs/swap_mimicd.yaml",
        f"--dataset={tmp / 'ds'}",
        f"--train.steps={cfg.steps}",
        f"--train.log_every={cfg.log_every}",
        f"--train.checkpoint_every={cfg.steps}",
        f"--train.amp={cfg.amp}",
        "--train.compile=false",
        "--train.progress=false",
    ]
    kinds = {
        "1 process x 2 threads": [sys.executable, *common, "--train.threads=2"],
        "2 processes x 1 thread": [*TORCHRUN, *common, "--train.threads=1"],
    }
    rates: dict[str, list[float]] = {k: [] for k in kinds}
    for r in range(cfg.repeats):
        for kind, cmd in kinds.items():
            out = tmp / f"run_{len(rates[kind])}_{kind[0]}"
            _run([*cmd, f"--output_dir={out}"])
            records = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()]
            rate = sum(x["steps_per_s"] for x in records[1:]) / len(records[1:])
            rates[kind].append(rate)
            print(f"repeat {r}: {kind}: {rate:.2f} steps/s = {rate * 64:.0f} samples/s", flush=True)
    for kind, values in rates.items():
        best = max(values)
        print(f"train {kind}: best {best:.2f} steps/s = {best * 64:.0f} samples/s (all {values})")


def evaluate(cfg: Config, tmp: Path) -> None:
    common = ["recipes/evaluate.py", f"--checkpoint={cfg.checkpoint}", f"--seeds={cfg.seeds}"]
    common += [f"--rollout.amp={cfg.amp}", "--rollout.compile=false", "--rollout.progress=false"]
    kinds = {
        "1 process x 2 threads": [sys.executable, *common, "--threads=2"],
        "2 processes x 1 thread": [*TORCHRUN, *common, "--threads=1"],
    }
    walls = {}
    for kind, cmd in kinds.items():
        text, wall = _run([*cmd, f"--out={tmp / ('eval_' + kind[0])}"])
        m = re.search(r"in ([\d.]+) s \(([\d.]+) s of rollouts\)", text)
        walls[kind] = float(m.group(1))
        print(f"evaluate {kind}: {m.group(1)} s in main ({wall:.1f} s with start-up)", flush=True)
    one, two = walls.values()
    print(f"evaluation speed-up with 2 ranks: {one / two:.2f}x")


def main(cfg: Config):
    header()
    with tempfile.TemporaryDirectory() as tmp:
        if cfg.part in ("all", "train"):
            train(cfg, Path(tmp))
        if cfg.part in ("all", "evaluate"):
            evaluate(cfg, Path(tmp))


if __name__ == "__main__":
    main(draccus.parse(Config))
