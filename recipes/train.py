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
    # data-parallel over 2 processes (gloo on CPUs, NCCL on GPUs); --train.batch_size stays
    # the global batch. README "More than one machine" has the multi-node and SLURM lines
    uv run torchrun --standalone --nproc_per_node=2 recipes/train.py --config_path=...
    # fine-tune a trained run: its weights and EMA, a fresh optimizer, schedule and step count;
    # only the loss and execution settings (policy.diffusion.loss.*, ...) may differ from it
    uv run python recipes/train.py --config_path=RUN/config.yaml --init_from=RUN --output_dir=NEW

Writes ``output_dir``: ``config.yaml`` (reusable as ``--config_path``), ``config.json``,
``metrics.jsonl`` and ``checkpoints/``. Load a result with ``mimicd.run.load_policy(DIR)``.
Ctrl-C (SIGINT) or SIGTERM stops after the step in progress and saves it, so ``--resume true``
loses nothing; a second one stops at once, or, while a checkpoint is being written, as soon as
it is written.
"""

from __future__ import annotations

import sys

import draccus

from mimicd import distributed
from mimicd.config import TrainRunConfig
from mimicd.data import resolve_dataset
from mimicd.factory import make_policy
from mimicd.run import make_dataset, make_trainer, output_dir, prepare_output
from mimicd.trainer import resolve_device


def write_config(cfg: TrainRunConfig) -> None:
    out = prepare_output(cfg)
    with open(out / "config.yaml", "w") as f:  # reusable as --config_path
        draccus.dump(cfg, f)
    resolve_dataset(cfg.dataset)  # an import or download happens once, before the others read


def main(cfg: TrainRunConfig):
    # under torchrun: rank 0 checks and creates the run folder (and imports or downloads the
    # dataset), the others wait for it
    world = distributed.init(cfg.train.dist_backend, resolve_device(cfg.train.device))
    distributed.on_main_first(lambda: write_config(cfg), world)
    out = output_dir(cfg)
    data = make_dataset(cfg)
    policy = make_policy(cfg.policy, data.spec, data.stats, data.frames, seed=cfg.train.seed)
    trainer = make_trainer(cfg, policy, data, out)
    trainer.train()
    if trainer.stopped_by:  # Ctrl-C or SIGTERM: the step reached is saved
        sys.exit(130 if trainer.stopped_by == "SIGINT" else 143)
    return out


if __name__ == "__main__":
    from _cli import run  # recipes/_cli.py: one error line, exit status 2

    run(main, TrainRunConfig)
