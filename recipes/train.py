"""Train MIMIC-D, Vanilla diffusion, MLP BC, MA-GAIL or the centralized reference on a dataset.

    # a preset (environment x method); any field can be overridden
    uv run python recipes/train.py --config_path=recipes/configs/swap_mimicd.yaml
    uv run python recipes/train.py --config_path=recipes/configs/swap_vanilla.yaml \
        --train.steps=2000 --output_dir=outputs/train/swap_vanilla
    # the official demos (imported once from $MIMICD_REFERENCE), or any mimicd dataset folder
    uv run python recipes/train.py --dataset=official:road --policy.method=bc
    # a few seconds, to check an installation
    uv run python recipes/train.py --config_path=recipes/configs/smoke.yaml --dataset=DIR
    # continue an interrupted run from its newest good checkpoint, exactly as it was started
    # (its saved config; a setting given beside these two must equal the run's)
    uv run python recipes/train.py --resume true --output_dir DIR
    # data-parallel over 2 processes (gloo on CPUs, NCCL on GPUs); --train.batch_size stays
    # the global batch. README "More than one machine" has the multi-node and SLURM lines
    uv run torchrun --standalone --nproc_per_node=2 recipes/train.py --config_path=...
    # fine-tune a trained run: its weights and EMA, a fresh optimizer, schedule and step count;
    # only the loss and execution settings (policy.diffusion.loss.*, ...) may differ from it
    uv run python recipes/train.py --config_path=RUN/config.yaml --init_from=RUN --output_dir=NEW

Writes ``output_dir``: ``config.yaml`` (reusable as ``--config_path``), ``config.json``,
``metrics.jsonl`` and ``checkpoints/``. Load a result with ``mimicd.policy.load_policy(DIR)``.
Ctrl-C (SIGINT) or SIGTERM stops after the step in progress and saves it, so ``--resume true``
loses nothing; a second one stops at once, or, while a checkpoint is being written, as soon as
it is written.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import draccus

from mimicd.config import TrainRunConfig

# torch, lerobot and the model are imported inside the functions that use them, so that --help
# and a bad flag answer at once.


def check_resume(cfg: TrainRunConfig) -> None:
    """A resumed run continues the saved one: every setting but how it runs must be the run's."""
    from mimicd.run import output_dir, resume_differences

    out = output_dir(cfg)
    if cfg.resume and (out / "config.json").exists():
        if diffs := resume_differences(out, cfg):
            raise ValueError(
                f"--resume: these settings differ from the run in {out} ({'; '.join(diffs)}); "
                f"continue it as it was with: uv run python recipes/train.py --resume true "
                f"--output_dir {out}"
            )


def main(cfg: TrainRunConfig):
    from mimicd.run import output_dir, train

    check_resume(cfg)
    # under torchrun: rank 0 checks and creates the run folder (and imports or downloads the
    # dataset), the others wait for it
    trainer = train(cfg)
    if trainer.stopped_by:  # Ctrl-C or SIGTERM: the step reached is saved
        sys.exit(130 if trainer.stopped_by == "SIGINT" else 143)
    return output_dir(cfg)


def _flag(argv: list[str], name: str) -> str | None:
    """The value of ``--name V`` or ``--name=V`` in ``argv`` (the last one), or None."""
    value = None
    for i, a in enumerate(argv):
        if a == f"--{name}" and i + 1 < len(argv):
            value = argv[i + 1]
        elif a.startswith(f"--{name}="):
            value = a.split("=", 1)[1]
    return value


def resume_argv(argv: list[str]) -> list[str]:
    """``argv`` on top of the saved config of the run it resumes: with ``--resume true`` and
    ``--output_dir DIR`` but no ``--config_path``, DIR's ``config.yaml`` (as it was started;
    made from its ``config.json`` where a library run left none) comes first, so the run goes
    on exactly as it was and a flag given beside them is checked against it."""
    out = _flag(argv, "output_dir")
    resume = (_flag(argv, "resume") or "").lower() in ("true", "1", "yes")
    if not resume or out is None or _flag(argv, "config_path") is not None:
        return argv
    out = Path(out)
    saved = out / "config.yaml"
    if not saved.exists():
        if not (out / "config.json").exists():
            return argv  # nothing to resume: prepare_output says so
        from mimicd.run import saved_config  # a library run's config.json, read with torch

        with tempfile.NamedTemporaryFile("w", suffix=".yaml", delete=False) as f:
            draccus.dump(saved_config(out), f)
        saved = Path(f.name)
    return ["--config_path", str(saved), *argv]


if __name__ == "__main__":
    from _cli import run  # recipes/_cli.py: one error line, exit status 2

    run(main, TrainRunConfig, argv=resume_argv(sys.argv[1:]))
