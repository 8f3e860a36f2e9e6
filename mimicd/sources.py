"""Where datasets and trained policies come from, as the recipes and the library name them.

A **dataset** is a folder, ``official:<env>`` (the official MIMIC-D demos, imported once into
a cache: :mod:`mimicd.data.official`) or ``hf:USER/NAME`` (pulled from the Hugging Face Hub
into its cache and verified: :mod:`mimicd.downloads`). A **trained policy** is a checkpoint
file, a run folder (its newest good checkpoint), a pretrained-policy folder
(:mod:`mimicd.pretrained`) or ``hf:USER/NAME``. Everything above this module takes any of
them; everything below it knows only its own kind (:mod:`mimicd.checkpoint` checkpoint files,
:mod:`mimicd.pretrained` pretrained folders).
"""

from __future__ import annotations

from pathlib import Path

import torch

from mimicd import checkpoint, pretrained
from mimicd.data.official import resolve_official
from mimicd.downloads import hub_repo, pull_dataset, pull_policy


def resolve_dataset(name: str | Path, cache_dir: str | Path | None = None) -> Path:
    """A dataset folder from a path, ``hf:USER/NAME`` (pulled into the HF cache and verified),
    or ``official:<env>`` (imported once into ``cache_dir``, by default
    :func:`mimicd.data.official_cache`)."""
    repo = hub_repo(name)
    if repo is not None:
        return pull_dataset(repo)
    return resolve_official(name, cache_dir)


def resolve_checkpoint(path: str | Path) -> Path:
    """A checkpoint file, the newest one in a run folder / its ``checkpoints`` folder, a
    pretrained-policy folder, or ``hf:USER/NAME`` (a pretrained policy on the Hub, pulled into
    the HF cache)."""
    repo = hub_repo(path)
    if repo is not None:
        return pull_policy(repo)
    if pretrained.is_pretrained(path):
        return Path(path)
    return checkpoint.newest_checkpoint(path)


def read_run(path: str | Path) -> tuple[dict, dict, dict]:
    """The JSON parts of a trained policy at ``path`` (a checkpoint file or a pretrained folder,
    as :func:`resolve_checkpoint` gives them): ``(config, dataset, trainer)``."""
    if pretrained.is_pretrained(path):
        return pretrained.read_pretrained(path)
    return checkpoint.read_checkpoint(path)


def load_components(path: str | Path, **modules) -> None:
    """Load the stored components named by the keywords (e.g. ``policy=``, ``ema=``) into the
    given modules. A pretrained-policy folder holds one set of weights (the EMA, where the run
    kept one), which every module gets."""
    if pretrained.is_pretrained(path):
        pretrained.load_pretrained_weights(path, *modules.values())
    else:
        checkpoint.load_parts(path, **modules)


def load_weights(path: str | Path, policy: torch.nn.Module, ema: torch.nn.Module | None = None):
    """Load the trained weights at ``path`` into ``policy`` (and its EMA copy).

    ``ema`` (an ``AveragedModel`` of ``policy``) gets the stored EMA, or a copy of the loaded
    weights when that run kept none. Optimizer, schedule and RNG states are not read.
    """
    config, _, _ = read_run(path)
    saved_ema = config.get("train", {}).get("ema_decay", 0) > 0
    parts = {"policy": policy} | ({"ema": ema} if ema is not None and saved_ema else {})
    load_components(path, **parts)
    if ema is not None and not saved_ema:
        ema.module.load_state_dict(policy.state_dict())
