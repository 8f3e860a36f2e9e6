"""Planning and evaluation time of the lift: one episode's plans, and a 20-episode evaluation.

    uv run python -m benchmarks.lift_eval                          # lift_mimicd.yaml's size
    uv run python -m benchmarks.lift_eval --width 256               # the paper's DiT width
    uv run python -m benchmarks.lift_eval --checkpoint models/lift_mimicd

Targets: the planning of one episode (both arms, N = 10 sampler steps, h = 10) takes at most
20 s, and an evaluation of 20 episodes (``evaluate.py --env lift`` with its defaults: two
worker processes, two episodes filmed) at most 12 minutes on 2 cores.

Without ``--checkpoint`` the policy is ``recipes/configs/lift_mimicd.yaml`` trained for one
step on the shipped demos: the time does not depend on the weights (every episode runs its
700 control steps, success or not), only on the network's size. Per episode the evaluation
records the seconds spent in ``select_action`` (``plan_seconds``) and in all; both are
reported as medians, with the wall time of the whole evaluation.
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import draccus

from benchmarks.common import header
from mimicd.config import EnvRolloutConfig, LiftEvalConfig
from mimicd.lift_evaluation import evaluate_lift

REPO = Path(__file__).resolve().parents[1]


@dataclass
class Config:
    checkpoint: str | None = None  # a trained lift policy (default: the preset, one step)
    width: int = 128  # DiT width of the untrained preset policy
    placements: int = 20
    workers: int = 2
    videos: int = 2  # episodes filmed, as evaluate.py does by default
    amp: str = "auto"


def preset_run(root: Path, width: int) -> Path:
    """``lift_mimicd.yaml`` at ``width``, trained for one step into ``root``."""
    out = root / "run"
    cmd = [sys.executable, "recipes/train.py", "--config_path", "recipes/configs/lift_mimicd.yaml"]
    cmd += ["--policy.diffusion.network.width", str(width), "--train.steps", "1"]
    cmd += ["--train.compile", "false", "--train.progress", "false", "--output_dir", str(out)]
    subprocess.run(cmd, cwd=REPO, check=True, capture_output=True)
    return out


def main(cfg: Config) -> None:
    header()
    with tempfile.TemporaryDirectory() as tmp:
        checkpoint = cfg.checkpoint or str(preset_run(Path(tmp), cfg.width))
        lift = LiftEvalConfig(placements=cfg.placements, workers=cfg.workers, videos=cfg.videos)
        t = time.perf_counter()
        ev = evaluate_lift(
            checkpoint,
            [0],
            lift,
            EnvRolloutConfig(amp=cfg.amp, progress=False),
            out=Path(tmp) / "eval",
        )
        wall = time.perf_counter() - t
    plans = [e["plan_seconds"] for e in ev.episodes]
    episodes = [e["seconds"] for e in ev.episodes]
    what = cfg.checkpoint or f"lift_mimicd.yaml at width {cfg.width} (untrained)"
    print(f"policy: {what}; planning amp {ev.info['rollout']['amp']}")
    print(
        f"planning per episode (both arms, {ev.info['frame_stride']}x subsampled): median "
        f"{statistics.median(plans):.2f} s, max {max(plans):.2f} s   (target <= 20 s)"
    )
    print(
        f"episode (simulation + planning, {cfg.videos} of them filmed): median "
        f"{statistics.median(episodes):.1f} s, max {max(episodes):.1f} s"
    )
    print(
        f"evaluation of {len(episodes)} episodes on {cfg.workers} workers: {wall:.0f} s "
        f"({wall / 60:.1f} min; target <= 12 min)"
    )


if __name__ == "__main__":
    main(draccus.parse(Config))
