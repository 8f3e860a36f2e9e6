"""A training run exported as a pretrained-policy folder (``recipes/export.py``)."""

from __future__ import annotations

import json
from pathlib import Path

from mimicd.checkpoint import stats_to_json
from mimicd.data import DatasetError, compute_stats, load, read_info
from mimicd.policy import load_policy
from mimicd.pretrained import Origin, is_pretrained
from mimicd.sources import resolve_checkpoint


def export(
    run: str | Path,
    out: str | Path,
    ema: bool = True,
    overwrite: bool = False,
    dataset: str | Path | None = None,
) -> Path:
    """Make the pretrained-policy folder ``out`` from a training run (its newest checkpoint).

    ``dataset`` names where the run's training data are now, for a run trained on a folder that
    has since been copied or moved (say from ``outputs/`` into ``datasets/`` to ship it): the
    folder's dataset spec and normaliser statistics must equal the run's, and the exported run
    config then names that folder, so that an evaluation of the pretrained folder finds the
    demos (the lift scene they were collected in, and their placements to hold out)."""
    out = Path(out)
    if out.exists() and any(out.iterdir()) and not (overwrite and is_pretrained(out)):
        raise FileExistsError(
            f"{out} is not empty: choose a new folder, or pass overwrite to replace the "
            "pretrained policy in it"
        )
    policy, _ = load_policy(resolve_checkpoint(run), ema=ema)
    if dataset is not None:
        moved_dataset(policy.origin, dataset)
    return policy.save_pretrained(out)


def moved_dataset(origin: Origin, folder: str | Path) -> None:
    """Point ``origin``'s run config at ``folder``, after checking that it holds the data the run
    trained on: the same dataset spec (agents, features, scene) and the same normaliser
    statistics, computed from its frames as training computes them (per-feature means,
    deviations and ranges over every frame)."""
    try:
        spec, stats = read_info(folder).spec.to_json(), stats_to_json(compute_stats(load(folder)))
    except (DatasetError, OSError) as e:
        raise ValueError(f"--dataset {folder}: not a readable dataset ({e})") from e
    as_saved = lambda x: json.loads(json.dumps(x))  # noqa: E731  (tuples -> lists, as stored)
    # a fine-tune normalises with the statistics of the policy it started from; its own demos'
    # are kept beside them (``demo_stats``), in runs that record them
    init = origin.run.get("init_from")
    demos = origin.dataset.get("demo_stats", None if init else origin.dataset["stats"])
    if demos is None:
        raise ValueError(
            f"--dataset {folder}: the run is a fine-tune of {init} and records no statistics of "
            "its own demos (it predates them), so the demos cannot be checked; leave out "
            "--dataset to export it naming the dataset it trained on"
        )
    for what, here, trained in (
        ("dataset spec (agents, features, scene)", spec, origin.dataset["spec"]),
        ("normaliser statistics", stats, demos),
    ):
        if as_saved(here) != as_saved(trained):
            raise ValueError(
                f"--dataset {folder}: its {what} are not those of the data the run trained on "
                f"({origin.run.get('dataset')}): not the same demos"
            )
    origin.run = origin.run | {"dataset": str(folder)}
    if origin.history:  # the exported run's own entry names where its demos are now
        origin.history[-1] = origin.history[-1] | {"dataset": str(folder)}
