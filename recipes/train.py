"""Train MIMIC-D, Vanilla diffusion, MLP BC, MA-GAIL or the centralized reference on a dataset.

    # a preset (environment x method); any field can be overridden
    uv run python recipes/train.py --config_path=recipes/configs/swap_mimicd.yaml
    uv run python recipes/train.py --config_path=recipes/configs/swap_vanilla.yaml \
        --train.steps=2000 --output_dir=outputs/train/swap_vanilla
    # the official demos (imported once from $MIMICD_REFERENCE), or any mimicd dataset folder
    uv run python recipes/train.py --dataset=official:road --policy.method=bc
    # a few seconds, to check an installation
    uv run python recipes/train.py --config_path=recipes/configs/smoke.yaml --dataset=DIR
    # continue an interrupted run from its newest good checkpoint
    uv run python recipes/train.py --config_path=... --output_dir=DIR --resume=true

Writes ``output_dir``: ``config.yaml`` (reusable as ``--config_path``), ``config.json``,
``metrics.jsonl`` and ``checkpoints/``. Load a result with ``mimicd.checkpoint.load_policy(DIR)``.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import draccus
import torch

from mimicd.checkpoint import CheckpointError
from mimicd.config import TrainRunConfig, to_dict
from mimicd.data import DatasetError, compute_stats, load, read_info, resolve_dataset
from mimicd.factory import make_policy
from mimicd.trainer import Trainer


def output_dir(cfg: TrainRunConfig) -> Path:
    if cfg.output_dir:
        return Path(cfg.output_dir)
    name = str(cfg.dataset).rstrip("/").replace("official:", "official_").split("/")[-1]
    return Path("outputs/train") / f"{name}-{cfg.policy.method}"


def check_output(out: Path, cfg: TrainRunConfig) -> None:
    """Refuse to mix runs: a used folder needs --resume, and then the same method settings."""
    saved = out / "config.json"
    if not saved.exists():
        if cfg.resume:
            raise CheckpointError(f"--resume=true but {out} holds no run to resume")
        return
    if not cfg.resume:
        raise FileExistsError(
            f"{out} already holds a run: pass --resume=true to continue it, or choose another "
            "--output_dir"
        )
    before = json.loads(saved.read_text())
    now = json.loads(json.dumps(to_dict(cfg.policy)))  # tuples -> lists, as saved
    if before["policy"] != now or before["dataset"] != str(cfg.dataset):
        raise ValueError(
            f"--resume: the dataset or policy settings differ from the run in {saved}; resume "
            "with the same --config_path and overrides"
        )


def main(cfg: TrainRunConfig) -> Path:
    t0 = time.time()
    out = output_dir(cfg)
    check_output(out, cfg)
    root = resolve_dataset(cfg.dataset)
    info = read_info(root)
    data = load(root)
    stats = compute_stats(data)
    torch.manual_seed(cfg.train.seed)
    policy = make_policy(cfg.policy, info.spec, stats, data)
    n_params = sum(p.numel() for p in policy.parameters())
    print(
        f"{cfg.policy.method} on {root}: {info.num_episodes} episodes, {info.num_frames} frames, "
        f"agents {info.spec.agent_names}; {n_params / 1e6:.2f} M parameters"
    )
    run_config = to_dict(cfg) | {"dataset": str(cfg.dataset), "output_dir": str(out)}
    trainer = Trainer(
        policy, data, cfg.policy.horizon, cfg.train, out, run_config, info.spec, stats, cfg.wandb
    )
    if cfg.resume:
        print(f"resumed from {trainer.resume()} (step {trainer.step})")
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "config.yaml", "w") as f:
        draccus.dump(cfg, f)
    print(f"device {trainer.device}, {cfg.train.steps} steps, batch {cfg.train.batch_size}/agent")
    record = trainer.fit()
    losses = ", ".join(f"{k} {v:.4f}" for k, v in record.items() if k.startswith("loss"))
    print(f"done in {time.time() - t0:.1f} s: step {trainer.step}, {losses}")
    print(f"checkpoints in {trainer.checkpoint_dir}")
    return out


if __name__ == "__main__":
    try:
        main(draccus.parse(TrainRunConfig))
    except (DatasetError, CheckpointError, FileNotFoundError, FileExistsError, ValueError) as e:
        sys.exit(f"error: {e}")
