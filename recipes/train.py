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
    # fine-tune a trained run: its weights and EMA, a fresh optimizer, schedule and step count;
    # only the loss-shaping settings (condition_dropout, state_noise, ...) may differ from it
    uv run python recipes/train.py --config_path=RUN/config.yaml --init_from=RUN --output_dir=NEW

Writes ``output_dir``: ``config.yaml`` (reusable as ``--config_path``), ``config.json``,
``metrics.jsonl`` and ``checkpoints/``. Load a result with ``mimicd.checkpoint.load_policy(DIR)``.
"""

from __future__ import annotations

import sys

import draccus

from mimicd.checkpoint import CheckpointError
from mimicd.config import TrainRunConfig
from mimicd.data import DatasetError
from mimicd.pipeline import check_output, output_dir, train_run


def main(cfg: TrainRunConfig):
    out = output_dir(cfg)
    check_output(out, cfg)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "config.yaml", "w") as f:  # reusable as --config_path
        draccus.dump(cfg, f)
    return train_run(cfg)[0]


if __name__ == "__main__":
    try:
        main(draccus.parse(TrainRunConfig))
    except (DatasetError, CheckpointError, FileNotFoundError, FileExistsError, ValueError) as e:
        sys.exit(f"error: {e}")
