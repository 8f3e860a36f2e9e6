"""Pretrained policy folders: a trained policy as LeRobot ships one, to share and to start from.

A folder holds exactly::

    config.json         {"mimicd_pretrained": 1, "run": <the run config>, "trained_steps": N,
                         "history": <the training runs that made the weights>}
    model.safetensors   the weights (the EMA where the run kept one), fp32
    dataset.json        {"spec": <the dataset's agents and scene>, "stats": <normaliser stats>,
                         and, from a fine-tune, "demo_stats": <its own demos' statistics>}
    README.md           the model card: data, budget, results, the command that evaluates it

Nothing in it is code or a pickle: JSON and safetensors only, and only these files are read.
:func:`mimicd.policy.load_policy`, ``--init_from``, ``evaluate.py --checkpoint`` and
:meth:`mimicd.policy.MultiAgentPolicy.from_pretrained` accept such a folder wherever they accept
a run, or ``hf:USER/NAME`` for one on the Hugging Face Hub (:mod:`mimicd.hub`);
``recipes/export.py`` makes one from a training run and ``recipes/push.py`` shares it.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, field
from pathlib import Path

import torch

from mimicd import files
from mimicd.cards import model_card
from mimicd.checkpoint import CheckpointError, Strict, stats_from_json
from mimicd.config import TrainRunConfig, from_dict
from mimicd.data.schema import DatasetError, DatasetSpec, read_json

log = logging.getLogger(__name__)

VERSION = 1
CONFIG, WEIGHTS, DATASET, CARD = "config.json", "model.safetensors", "dataset.json", "README.md"
FILES = (CONFIG, WEIGHTS, DATASET, CARD)
# in a run folder initialised from a pretrained folder: that folder's history at the run's start
LINEAGE = "init_from.json"


@dataclass
class Origin:
    """Where a policy module comes from: what :meth:`MultiAgentPolicy.save_pretrained
    <mimicd.policy.MultiAgentPolicy.save_pretrained>` writes beside its weights. Set by
    :func:`mimicd.policy.load_policy` and by the trainer (``trained_steps`` at each save)."""

    run: dict  # the run config (mimicd.config.to_dict of a TrainRunConfig)
    dataset: dict  # {"spec": ..., "stats": ...[, "demo_stats": ...]} of the training data
    trained_steps: int = 0  # in all, over every run of ``history``
    # the training runs that made these weights, oldest first: {"run", "steps", "seconds",
    # "init_from", "dataset", "amp"} (a run continued from a pretrained folder adds one; folders
    # exported before the last two were recorded lack them)
    history: list = field(default_factory=list)

    def at_step(self, step: int, seconds: float | None = None) -> None:
        """The run in progress (the last of ``history``) has reached ``step``."""
        self.history[-1]["steps"] = step
        if seconds is not None:
            self.history[-1]["seconds"] = seconds
        self.trained_steps = sum(h["steps"] for h in self.history)


def record_lineage(run_dir: Path, init_from: str | Path) -> None:
    """Keep in ``run_dir`` the history of the pretrained folder ``init_from`` as it is when the
    run starts: exporting the run over that same folder, then continuing and exporting again,
    must not count the run twice (:func:`run_origin`). A checkpoint file or run folder has no
    history; nothing is written for it."""
    if is_pretrained(init_from):
        lineage = {"init_from": str(init_from), "history": read_pretrained(init_from)[2]["history"]}
        (Path(run_dir) / LINEAGE).write_text(json.dumps(lineage, indent=2) + "\n")


def run_origin(run: dict, dataset: dict, step: int, run_dir: Path | None) -> Origin:
    """The origin of a training run's weights at ``step``: the runs of the pretrained folder it
    was initialised from (``init_from``), as the run found them when it started (its
    :data:`LINEAGE` file), then itself."""
    init = run.get("init_from")
    history = []
    lineage = Path(run_dir) / LINEAGE if run_dir is not None else None
    if lineage is not None and lineage.is_file():
        history = list(json.loads(lineage.read_text())["history"])
    elif init and is_pretrained(init):  # a run folder from before LINEAGE files
        history = list(read_pretrained(init)[2]["history"])
        if history and run_dir is not None and history[-1].get("run") == run.get("output_dir"):
            dropped = history.pop()  # the folder was last exported from this run: count it once
            log.warning(
                "%s was last exported from this run (at %s steps): its history counts the run once",
                init,
                dropped.get("steps"),
            )
    seconds = training_seconds(run_dir, step) if run_dir is not None else None
    entry = {
        "run": run.get("output_dir"),
        "steps": step,
        "seconds": seconds,
        "init_from": init,
        "dataset": run.get("dataset"),  # each run's own demos and precision: a run continued
        "amp": run.get("train", {}).get("amp"),  # from a folder may change either
    }
    history.append(entry)
    origin = Origin(run, dataset, 0, history)
    origin.at_step(step)
    return origin


def is_pretrained(path: str | Path) -> bool:
    """Whether ``path`` is a pretrained-policy folder (it has ``config.json`` and weights)."""
    path = Path(path)
    return path.is_dir() and (path / WEIGHTS).is_file() and (path / CONFIG).is_file()


def save_pretrained(
    directory: str | Path, weights: dict[str, torch.Tensor], origin: Origin
) -> Path:
    """Write a pretrained-policy folder: ``weights`` (the policy's ``state_dict``), the run
    and data ``origin``, and a model card made from them (:func:`mimicd.cards.model_card`).

    The folder is written whole beside ``directory`` and then swapped in
    (:func:`mimicd.files.replace_folder`): a write killed at any point leaves the folder that
    was there before, complete, or the new one, never a mix."""
    from safetensors.torch import save

    directory = Path(directory)
    tensors = {  # fp32 on the CPU, each its own storage (safetensors refuses shared ones)
        k: v.detach().to("cpu", torch.float32 if v.is_floating_point() else v.dtype).clone()
        for k, v in weights.items()
    }
    config = {
        "mimicd_pretrained": VERSION,
        "run": origin.run,
        "trained_steps": origin.trained_steps,
        "history": origin.history,
    }
    if origin.dataset.get("sources"):  # trained on several datasets: each one's provenance
        config["sources"] = origin.dataset["sources"]
    env = origin.dataset["spec"].get("scene", {}).get("env")  # as recipes/evaluate.py reads it
    with files.replace_folder(directory) as staged:
        (staged / WEIGHTS).write_bytes(save(tensors))
        (staged / CONFIG).write_text(json.dumps(config, indent=2) + "\n")
        (staged / DATASET).write_text(json.dumps(origin.dataset) + "\n")
        (staged / CARD).write_text(model_card(config, directory, env=env))
    return directory


def _json(path: Path) -> dict:
    """A folder's JSON file (a regular file of bounded size: :func:`mimicd.data.schema.read_json`),
    holding an object."""
    if not path.exists():
        raise CheckpointError(f"{path} is missing; a pretrained-policy folder needs it")
    try:
        data = read_json(path)
    except DatasetError as e:
        raise CheckpointError(str(e)) from e
    if not isinstance(data, dict):
        raise CheckpointError(f"{path} is corrupt (expected a JSON object)")
    return data


def read_pretrained(path: str | Path) -> tuple[dict, dict, dict]:
    """``(run config, dataset, trainer)`` of a folder, as :func:`mimicd.checkpoint.read_checkpoint`
    gives them for a checkpoint."""
    path = Path(path)
    config = _json(path / CONFIG)
    if config.get("mimicd_pretrained") != VERSION or "run" not in config:
        raise CheckpointError(
            f"{path / CONFIG} is not a mimicd pretrained-policy config of version {VERSION} "
            f"(found {config.get('mimicd_pretrained')!r})"
        )
    dataset = _json(path / DATASET)
    if not {"spec", "stats"} <= set(dataset):
        raise CheckpointError(f"{path / DATASET} lacks the dataset spec or statistics")
    check_run(config["run"], path / CONFIG)
    check_dataset(dataset, path / DATASET)
    trainer = {"step": config.get("trained_steps", 0), "history": config.get("history", [])}
    return config["run"], dataset, trainer


def check_run(run: dict, where: Path) -> None:
    """The run config of a folder, type-checked through the config dataclasses (one line naming
    the file and the field)."""
    try:
        from_dict(TrainRunConfig, run, "run")
    except ValueError as e:
        raise CheckpointError(f"{where}: {e}") from e


def check_dataset(dataset: dict, where: Path) -> None:
    """The dataset spec and normaliser statistics of a folder, checked (file and key named)."""
    try:
        DatasetSpec.from_json(dataset["spec"])
    except (KeyError, TypeError, ValueError, AttributeError, IndexError) as e:  # DatasetError too
        raise CheckpointError(f"{where}: the dataset spec is malformed ({e!r})") from e
    try:
        stats_from_json(dataset["stats"])
    except CheckpointError as e:
        raise CheckpointError(f"{where}: {e}") from e


def load_pretrained_weights(path: str | Path, *modules: torch.nn.Module) -> None:
    """Load the folder's weights (read once) into each of ``modules`` (an ``AveragedModel``'s
    inner module for an EMA). Every tensor must have the dtype and shape of the one it
    replaces."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    file = Path(path) / WEIGHTS
    try:
        state = load_file(file)
    except (SafetensorError, OSError, ValueError) as e:
        raise CheckpointError(f"{file} is truncated or corrupt and cannot be loaded ({e})") from e
    for module in modules:
        target = getattr(module, "module", module)  # AveragedModel: its averaged copy
        try:
            Strict(target).load_state_dict(state)
        except (RuntimeError, ValueError) as e:
            why = " ".join(str(e).split())  # torch's message spans lines
            raise CheckpointError(f"the weights in {file} do not fit this policy: {why}") from e


def training_seconds(run_dir: Path, up_to: int | None = None) -> float | None:
    """The training wall time of a run folder to step ``up_to`` (default: all of it), from its
    ``metrics.jsonl`` rates (None if none), which leave out the time the process was stopped."""
    path = run_dir / "metrics.jsonl"
    if not path.is_file():
        return None
    seconds, last = 0.0, 0
    for line in path.read_text().splitlines():
        record = json.loads(line)
        if up_to is not None and record.get("step", 0) > up_to:
            break
        if record.get("steps_per_s"):
            seconds += (record["step"] - last) / record["steps_per_s"]
        last = record.get("step", last)
    return seconds or None


def write_evaluation(folder: str | Path, evaluation: dict) -> Path:
    """Put ``evaluation`` (env, seeds' results, rollout settings, reference, table, command,
    machine, seconds) into the card of the pretrained folder."""
    folder = Path(folder)
    config = _json(folder / CONFIG)
    files.write_text(folder / CARD, model_card(config, folder, evaluation))
    return folder / CARD


def card_evaluation(folder: str | Path) -> dict | None:
    """The evaluation recorded in a folder's card (None if it has none)."""
    from huggingface_hub import ModelCard

    return ModelCard.load(Path(folder) / CARD).data.to_dict().get("mimicd_evaluation")
