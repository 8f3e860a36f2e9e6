"""Pretrained policy folders: a trained policy as LeRobot ships one, to share and to start from.

A folder holds exactly::

    config.json         {"mimicd_pretrained": 1, "run": <the run config>, "trained_steps": N,
                         "history": <the training runs that made the weights>}
    model.safetensors   the weights (the EMA where the run kept one), fp32
    dataset.json        {"spec": <the dataset's agents and scene>, "stats": <normaliser stats>,
                         and, from a fine-tune, "demo_stats": <its own demos' statistics>}
    README.md           the model card: data, budget, results, the command that evaluates it

Nothing in it is code or a pickle: JSON and safetensors only, and only these files are read.
:func:`mimicd.run.load_policy`, ``--init_from``, ``evaluate.py --checkpoint`` and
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
from mimicd.checkpoint import CheckpointError, Strict, stats_from_json
from mimicd.config import TrainRunConfig, from_dict
from mimicd.data.schema import DatasetError, DatasetSpec, read_json
from mimicd.hardware import precision_name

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
    :func:`mimicd.run.load_policy` and by the trainer (``trained_steps`` at each save)."""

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
    and data ``origin``, and a model card made from them (:func:`model_card`).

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
    """``(run config, dataset, trainer)`` of a folder, as :func:`mimicd.checkpoint.read_run`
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


LABELS = {"bc": "MLP BC", "magail": "MA-GAIL", "centralized": "Centralized diffusion"}


def label(run: dict) -> str:
    """The method's name as the paper writes it."""
    policy = run["policy"]
    if policy["method"] == "diffusion":
        return "MIMIC-D" if policy["observation"]["other_states"] else "Vanilla diffusion"
    return LABELS.get(policy["method"], policy["method"])


def model_card(
    config: dict, out: Path, evaluation: dict | None = None, env: str | None = None
) -> str:
    """The README of a pretrained folder (``config``: its config.json): training data, budget,
    wall time and, with ``evaluation`` (:func:`write_evaluation`), the results, both as tables
    and as Hub ``model-index`` metadata, and the command that reproduces them. Without an
    evaluation, the command that makes one for ``env`` (the scene the data was recorded in)."""
    from huggingface_hub import EvalResult, ModelCardData

    run, history = config["run"], config.get("history", [])
    policy, train = run["policy"], run["train"]
    name = label(run)
    seconds = [h["seconds"] for h in history if h.get("seconds")]
    datasets = {h["dataset"] for h in history if h.get("dataset")}
    wall = f"{sum(seconds) / 3600:.2f} h" if seconds and len(seconds) == len(history) else None
    extra = {}
    results = []
    if evaluation is not None:
        extra["mimicd_evaluation"] = evaluation
        seeds = len(evaluation["results"])
        for metric, value in evaluation_metrics(evaluation).items():
            results.append(
                EvalResult(
                    task_type="robotics",
                    dataset_type=f"mimicd/{evaluation['env']}",
                    dataset_name=f"{evaluation['env']} ({seeds} seeds x "
                    f"{evaluation['results'][0]['episodes']} episodes)",
                    metric_type=metric,
                    metric_name=metric,
                    metric_value=value,
                )
            )
    data = ModelCardData(
        library_name="mimicd",
        pipeline_tag="robotics",
        tags=["mimicd", "multi-agent", "imitation-learning", policy["method"]],
        model_name=f"{name} ({out.name})",
        eval_results=results or None,
        **extra,
    )
    lines = [
        "---",
        data.to_yaml(),
        "---",
        "",
        f"# {name}, trained with mimicd",
        "",
        *(
            [
                "One policy over all agents' plans, conditioned on their joint state: it needs",
                "communication at execution, and serves as a reference, not as a deployed policy.",
            ]
            if policy["method"] == "centralized"
            else [
                "One policy per agent, each planning from its own local observation only",
                "(decentralized): no agent sees another's plan or talks to it.",
            ]
        ),
        "",
        f"- training data: `{run['dataset']}`"
        + (" (the last run's; each run's below)" if len(datasets) > 1 else "")
        + (
            " (the official MIMIC-D demonstrations, imported with `recipes/convert.py`)"
            if str(run["dataset"]).startswith("official:")
            else ""
        ),
        f"- method: `{policy['method']}`, observing {observed(policy['observation'])}",
        f"- budget: {config.get('trained_steps', 0):,} optimizer steps of batch "
        f"{train['batch_size']} per agent, seed {train['seed']}, "
        f"precision {precision_name(train['amp'])}"
        + (" (the last run's)" if len(history) > 1 else ""),
        f"- training wall time: {wall or 'not recorded for every run'}",
        "- weights: the EMA" if train.get("ema_decay", 0) > 0 else "- weights: the trained ones",
    ]
    if len(history) > 1:
        lines += ["", "Trained in runs, each continued from the folder the one before made:", ""]
        lines += [
            f"{i}. {h['steps']:,} steps"
            + (f" in {h['seconds'] / 3600:.2f} h" if h.get("seconds") else "")
            + (f" from `{h['init_from']}`" if h.get("init_from") else "")
            + (f" on `{h['dataset']}`" if h.get("dataset") else "")
            + (f", precision {precision_name(h['amp'])}" if h.get("amp") else "")
            for i, h in enumerate(history, 1)
        ]
    lines += ["", "## Results", ""]
    if evaluation is None:
        official = str(run["dataset"]).startswith("official:")
        lines += [
            "Not evaluated yet. Evaluate it and write the results into this card:",
            "",
            "```bash",
            f"uv run python recipes/evaluate.py --checkpoint {out} \\",
            *(
                ["    --env lift --seeds 0,1,2 --lift.placements 20 --lift.workers 2 --card true"]
                if env == "lift"
                else [
                    "    --seeds 0,10,20,30,40,50,60,70,80,90 --card true \\",
                    f"    --reference {'official' if official else run['dataset']}",
                ]
            ),
            "```",
            "",
        ]
        return "\n".join(lines)
    if evaluation["env"] == "lift":
        lift = evaluation["lift"]
        against = (
            f"{lift['placements']} held-out pot placements (environment seeds "
            f"{lift['first_placement']}…) per seed"
        )
    else:
        against = f"EMD against {evaluation['reference']}"
    lines += [
        f"{evaluation['env']}, seeds {','.join(str(r['seed']) for r in evaluation['results'])}, "
        f"{against}; planning in {precision_name(evaluation['rollout']['amp'])}, "
        f"compiled {evaluation['rollout']['compile']}; "
        f"{evaluation['seconds']:.0f} s on {evaluation['machine']}.",
        "",
        evaluation["table"].strip(),
        "",
        "Reproduce these numbers (the same seeds give the same episodes on a machine of the "
        "same kind; for a copy pulled from the Hub, `--checkpoint hf:USER/NAME`):",
        "",
        "```bash",
        evaluation["command"],
        "```",
        "",
        *other_cpus_section(evaluation),
    ]
    return "\n".join(lines)


def other_cpus_section(evaluation: dict) -> list[str]:
    """The card's lines for the same command's results on other CPU kinds (none without any):
    a table of the headline numbers on each kind, the card's own first."""
    others = evaluation.get("other_cpus", [])
    if not others:
        return []
    from mimicd.hardware import cpu_kind

    runs = [evaluation, *others]
    metrics = [evaluation_metrics(evaluation | {"results": r["results"]}) for r in runs]
    names = list(metrics[0])
    lines = [
        "### The same command on other CPU kinds",
        "",
        "Floating-point kernels differ between CPU kinds (bf16 on AMX or AVX-512-BF16 against "
        "emulated bf16; fp32 on AVX-512 against AVX2), so the same seeds give slightly "
        "different episodes on another kind, and the same ones again on the same kind. "
        "`benchmarks.check_models` compares a new evaluation with the results of its own "
        "CPU kind:",
        "",
        "| CPU | seconds | " + " | ".join(names) + " |",
        "|---" * (len(names) + 2) + "|",
    ]
    for i, (run, values) in enumerate(zip(runs, metrics, strict=True)):
        cpu = cpu_kind(run["machine"]) + (" (this card's)" if i == 0 else "")
        cells = [f"{values[n]:g}" for n in names]
        lines.append(f"| {cpu} | {run['seconds']:.0f} | " + " | ".join(cells) + " |")
    return [*lines, ""]


def observed(observation: dict) -> str:
    parts = {
        "own_state": "its own state",
        "other_states": "the other agents' states",
        "own_goal": "its goal",
        "environment_state": "the environment state",
        "environment_start": "the environment state at the episode's start",
    }
    return ", ".join(v for k, v in parts.items() if observation.get(k)) or "nothing"


def evaluation_metrics(evaluation: dict) -> dict[str, float]:
    """The headline numbers of an evaluation, means over its seeds (rounded as the card shows
    them): total / agent / obstacle collisions and the EMD of each agent; for the lift, the
    lifts and overall successes."""
    import numpy as np

    rs = evaluation["results"]
    if evaluation["env"] == "lift":
        return {k: round(float(np.mean([r[k] for r in rs])), 2) for k in ("lifts", "overall")}
    out = {
        f"{k} collisions": round(float(np.mean([r["collisions"][k] for r in rs])), 2)
        for k in ("total", "agent", "obstacle")
    }
    if rs[0].get("emd") is not None:
        for i, _ in enumerate(rs[0]["emd"]):
            out[f"EMD agent_{i}"] = round(float(np.mean([r["emd"][i] for r in rs])), 4)
    return out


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
    from mimicd.checkpoint import resolve_checkpoint
    from mimicd.run import load_policy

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
    from mimicd.checkpoint import stats_to_json
    from mimicd.data import DatasetError, compute_stats, load, read_info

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


def results_for_cpu(card: dict, machine: str) -> tuple[list[dict], str] | None:
    """The per-seed scores a card records for a CPU of ``machine``'s kind (a
    :func:`mimicd.hardware.describe` line), with the machine line they were made on: the
    card's own results where it was made on that kind, else those of that kind among its
    ``other_cpus``; None where it records none for that kind."""
    from mimicd.hardware import cpu_kind

    for run in [card, *card.get("other_cpus", [])]:
        if cpu_kind(run["machine"]) == cpu_kind(machine):
            return run["results"], run["machine"]
    return None


class NoCardEvaluation(ValueError):
    """A pretrained folder's card records no evaluation to check (``evaluate.py --card``)."""


def _evaluated_card(folder: Path) -> dict:
    """The evaluation in ``folder``'s card; :class:`NoCardEvaluation` where it records none."""
    card = card_evaluation(folder)
    if card is None:
        raise NoCardEvaluation(f"{folder / CARD} records no evaluation (evaluate.py --card true)")
    return card


def record_other_cpu(folder: str | Path, results: list[dict], machine: str, seconds: float) -> Path:
    """Add to the card of ``folder`` the per-seed ``results`` of its own evaluation command run
    on another CPU kind (``machine``, a :func:`mimicd.hardware.describe` line). Refused where
    the card already records results for that kind, or where the seeds are not the card's."""
    folder = Path(folder)
    card = _evaluated_card(folder)
    if results_for_cpu(card, machine) is not None:
        raise ValueError(
            f"{folder / CARD} already records results for this CPU kind: check them against a "
            "new evaluation (benchmarks.check_models) instead of recording another"
        )
    seeds, want = [r["seed"] for r in results], [r["seed"] for r in card["results"]]
    if seeds != want:
        raise ValueError(f"{folder / CARD}: results of seeds {seeds}, and the card's are {want}")
    entry = {"machine": machine, "seconds": round(seconds, 1), "results": results}
    return write_evaluation(folder, card | {"other_cpus": [*card.get("other_cpus", []), entry]})


@dataclass(frozen=True)
class CardCheck:
    """What :func:`check_card` found for one folder."""

    seeds: list[int]  # the seeds evaluated again, the card's
    differences: list[str]  # every per-seed score that differs (empty: the card holds)
    compared_with: str | None  # the machine line of the results compared; None: recorded
    card_machine: str  # the machine line of the card's own results

    @property
    def recorded(self) -> bool:
        """The evaluation was written into the card as this CPU kind's results."""
        return self.compared_with is None


def check_card(folder: str | Path, echo=print, record: bool = False) -> CardCheck:
    """Evaluate the pretrained ``folder`` again exactly as its card records (seeds, reference,
    rollout settings, threads) and compare every per-seed score with the card's for this CPU
    kind (:func:`results_for_cpu`; the card's own where it records none for this kind).
    With ``record``, a card that records no results for this CPU kind gets this evaluation's
    instead (:func:`record_other_cpu`), and nothing is compared. Raises
    :class:`NoCardEvaluation` where the card records no evaluation."""
    from mimicd.hardware import describe

    card = _evaluated_card(Path(folder))
    here = describe()
    mine = results_for_cpu(card, here)
    seeds = [r["seed"] for r in card["results"]]
    results, seconds = _reevaluate(folder, card, echo)
    if mine is None and record:
        record_other_cpu(folder, results, here, seconds)
        return CardCheck(seeds, [], None, card["machine"])
    want, against = mine if mine is not None else (card["results"], card["machine"])
    return CardCheck(seeds, _differences(want, results), against, card["machine"])


def _reevaluate(folder: str | Path, card: dict, echo) -> tuple[list[dict], float]:
    """The per-seed scores and rollout seconds of ``folder`` evaluated as ``card`` records."""
    from mimicd.config import RolloutConfig
    from mimicd.evaluation import evaluate_policy, expert_set
    from mimicd.run import load_policy

    execution = card.get("execution") or None
    seeds = [r["seed"] for r in card["results"]]
    if card["env"] == "lift":
        from mimicd.config import LiftEvalConfig
        from mimicd.lift_evaluation import evaluate_lift

        rollout = RolloutConfig(amp=card["rollout"]["amp"], progress=False)
        lift = LiftEvalConfig(**{**card["lift"], "videos": 0})
        ev = evaluate_lift(str(folder), seeds, lift, rollout, card["ema"], execution, echo=echo)
        (label,) = ev.results
        return ev.results[label], ev.seconds
    policy, run = load_policy(folder, ema=card["ema"], execution=execution)
    reference, _ = expert_set(card["reference"], card["env"])
    torch.set_num_threads(card["threads"])
    rollout = RolloutConfig(**card["rollout"], progress=False)
    ev = evaluate_policy(policy, card["env"], seeds, rollout, reference, run.policy.label, echo)
    return ev.results[run.policy.label], ev.seconds


def _differences(card: list[dict], now: list[dict]) -> list[str]:
    """Every per-seed score that differs between a card's results and a new evaluation's."""
    import math

    diffs = []
    for want, got in zip(card, now, strict=True):
        for key in sorted(set(want) | set(got)):
            a, b = want.get(key), got.get(key)
            same = a == b
            if not same and isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
                pairs = zip(a, b, strict=True)  # EMD: the float text of the card, 1e-9 apart
                same = all(math.isclose(x, y, rel_tol=1e-9, abs_tol=1e-12) for x, y in pairs)
            if not same:
                diffs.append(f"seed {want['seed']}: {key}: card {a}, now {b}")
    return diffs
