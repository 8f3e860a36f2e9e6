"""Pretrained policy folders: a trained policy as LeRobot ships one, to share and to start from.

A folder holds exactly::

    config.json         {"mimicd_pretrained": 1, "run": <the run config>, "trained_steps": N}
    model.safetensors   the weights (the EMA where the run kept one), fp32
    dataset.json        {"spec": <the dataset's agents and scene>, "stats": <normaliser stats>}
    README.md           the model card: data, budget, results, the command that evaluates it

Nothing in it is code or a pickle: JSON and safetensors only, and only these files are read.
:func:`mimicd.run.load_policy`, ``--init_from``, ``evaluate.py --checkpoint`` and
:meth:`mimicd.policy.MultiAgentPolicy.from_pretrained` accept such a folder wherever they accept
a run; ``recipes/export.py`` makes one from a training run.
"""

from __future__ import annotations

import json
from pathlib import Path

import torch

from mimicd.checkpoint import CheckpointError, Strict

VERSION = 1
CONFIG, WEIGHTS, DATASET, CARD = "config.json", "model.safetensors", "dataset.json", "README.md"
FILES = (CONFIG, WEIGHTS, DATASET, CARD)


def is_pretrained(path: str | Path) -> bool:
    """Whether ``path`` is a pretrained-policy folder (it has ``config.json`` and weights)."""
    path = Path(path)
    return path.is_dir() and (path / WEIGHTS).is_file() and (path / CONFIG).is_file()


def save_pretrained(
    directory: str | Path,
    weights: dict[str, torch.Tensor],
    run_config: dict,
    dataset: dict,
    trained_steps: int,
    card: str,
) -> Path:
    """Write a pretrained-policy folder; ``weights`` is the policy's ``state_dict``."""
    from safetensors.torch import save_file

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    tensors = {  # fp32 on the CPU, each its own storage (safetensors refuses shared ones)
        k: v.detach().to("cpu", torch.float32 if v.is_floating_point() else v.dtype).clone()
        for k, v in weights.items()
    }
    save_file(tensors, directory / WEIGHTS)
    config = {"mimicd_pretrained": VERSION, "run": run_config, "trained_steps": trained_steps}
    (directory / CONFIG).write_text(json.dumps(config, indent=2) + "\n")
    (directory / DATASET).write_text(json.dumps(dataset) + "\n")
    (directory / CARD).write_text(card)
    return directory


def _json(path: Path) -> dict:
    try:
        data = json.loads(path.read_bytes().decode())
    except FileNotFoundError as e:
        raise CheckpointError(f"{path} is missing; a pretrained-policy folder needs it") from e
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise CheckpointError(f"{path} is corrupt (not valid JSON: {e})") from e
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
    return config["run"], dataset, {"step": config.get("trained_steps", 0)}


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
            raise CheckpointError(f"the weights in {file} do not fit this policy: {e}") from e


def fetch(repo_id: str, revision: str | None = None) -> Path:
    """Download a pretrained-policy folder from the Hugging Face Hub (only its four files)."""
    from huggingface_hub import snapshot_download
    from huggingface_hub.errors import HfHubHTTPError, LocalEntryNotFoundError

    try:
        return Path(snapshot_download(repo_id, revision=revision, allow_patterns=list(FILES)))
    except (LocalEntryNotFoundError, HfHubHTTPError, ValueError, OSError) as e:
        raise CheckpointError(
            f"{repo_id!r} is neither a local folder nor a policy this machine can download "
            f"from the Hugging Face Hub ({type(e).__name__}: {e})"
        ) from e


def training_seconds(run_dir: Path) -> float | None:
    """The training wall time of a run folder, from its ``metrics.jsonl`` rates (None if none)."""
    path = run_dir / "metrics.jsonl"
    if not path.is_file():
        return None
    seconds, last = 0.0, 0
    for line in path.read_text().splitlines():
        record = json.loads(line)
        if record.get("steps_per_s"):
            seconds += (record["step"] - last) / record["steps_per_s"]
        last = record.get("step", last)
    return seconds or None


def model_card(run: dict, steps: int, run_dir: Path, out: Path) -> str:
    """The README of a pretrained folder: data, budget, wall time, results, how to evaluate."""
    policy, train = run["policy"], run["train"]
    label = {"diffusion": "MIMIC-D" if policy["observation"]["other_states"] else "Vanilla"}.get(
        policy["method"], policy["method"]
    )
    wall = training_seconds(run_dir)
    lines = [
        "---",
        "library_name: mimicd",
        "tags: [mimicd, multi-agent, imitation-learning, diffusion-policy]",
        "---",
        "",
        f"# {label} policy trained with mimicd",
        "",
        "One policy per agent, each planning from its own observation only (decentralized).",
        "",
        f"- training data: `{run['dataset']}`",
        f"- method: `{policy['method']}` (other agents' states observed: "
        f"{policy['observation']['other_states']})",
        f"- budget: {steps} optimizer steps of batch {train['batch_size']} per agent, seed "
        f"{train['seed']}, precision {train['amp']}",
        f"- training wall time: {f'{wall / 3600:.2f} h' if wall else 'not recorded'}",
        "- weights: the EMA" if train.get("ema_decay", 0) > 0 else "- weights: the trained ones",
        "",
        "## Results",
        "",
    ]
    table = run_dir / "table.md"
    if table.is_file():
        lines += [f"Evaluated from `{run_dir}`:", "", table.read_text().strip(), ""]
    else:
        lines += ["Not evaluated yet: run the command below.", ""]
    lines += [
        "## Evaluate",
        "",
        "```bash",
        f"uv run python recipes/evaluate.py --checkpoint {out} \\",
        "    --seeds 0,10,20,30,40,50,60,70,80,90",
        "```",
        "",
    ]
    return "\n".join(lines)


def export(run: str | Path, out: str | Path, ema: bool = True, overwrite: bool = False) -> Path:
    """Make the pretrained-policy folder ``out`` from a training run (its newest checkpoint)."""
    from mimicd.checkpoint import read_run, resolve_checkpoint
    from mimicd.run import load_policy

    out = Path(out)
    if out.exists() and any(out.iterdir()) and not (overwrite and is_pretrained(out)):
        raise FileExistsError(
            f"{out} is not empty: choose a new folder, or pass overwrite to replace the "
            "pretrained policy in it"
        )
    path = resolve_checkpoint(run)
    config, dataset, trainer = read_run(path)
    policy, _ = load_policy(path, ema=ema)
    run_dir = path.parent.parent if path.is_file() else path
    steps = int(trainer.get("step", 0))
    card = model_card(config, steps, run_dir, out)
    return save_pretrained(out, policy.state_dict(), config, dataset, steps, card)
