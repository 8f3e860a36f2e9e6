"""The training pipeline behind ``recipes/train.py`` (and the reproduction recipe): dataset ->
statistics -> policy -> :class:`~mimicd.trainer.Trainer` -> checkpoints, for one run config."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path

import torch
from tensordict import TensorDict

from mimicd.checkpoint import (
    EXECUTION_SETTINGS,
    TRAINING_ONLY_SETTINGS,
    CheckpointError,
    read_run,
    resolve_checkpoint,
    stats_from_json,
    upgrade_config,
)
from mimicd.config import PolicyConfig, TrainRunConfig, from_dict, to_dict
from mimicd.data import compute_stats, load, read_info, resolve_dataset
from mimicd.data.schema import DatasetSpec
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
    if differing_settings(out, cfg) is not None:
        raise ValueError(
            f"--resume: the dataset or policy settings differ from the run in {saved}; resume "
            "with the same --config_path and overrides"
        )


def run_config(cfg: TrainRunConfig, out: Path) -> dict:
    """The resolved run config as a run in ``out`` saves it (``config.json``, every checkpoint)."""
    return to_dict(cfg) | {"dataset": str(cfg.dataset), "output_dir": str(out)}


def differing_settings(
    out: Path, cfg: TrainRunConfig, sections: tuple[str, ...] = ("dataset", "policy")
) -> str | None:
    """The first of ``sections`` in which the run saved in ``out`` differs from ``cfg``, or
    None. ``"train"`` compares what the run learns with, not how it ran (progress bars, thread
    count, device)."""

    def as_saved(c: TrainRunConfig) -> dict:
        return json.loads(json.dumps(run_config(c, out)))  # tuples -> lists, as saved

    # parsed, so that settings newer than the run take their defaults (and legacy values)
    saved = upgrade_config(json.loads((out / "config.json").read_text()))
    saved, wanted = as_saved(from_dict(TrainRunConfig, saved)), as_saved(cfg)
    for run in (saved, wanted):
        for key in ("progress", "num_threads", "device"):
            run.get("train", {}).pop(key, None)
    return next((s for s in sections if saved.get(s) != wanted.get(s)), None)


def check_init(cfg: TrainRunConfig, spec: DatasetSpec) -> tuple[Path, TensorDict]:
    """The checkpoint ``cfg.init_from`` names, checked to fit ``cfg`` and the dataset ``spec``,
    and its normalisation statistics (a fine-tuned policy keeps the ones it was trained with)."""
    path = resolve_checkpoint(cfg.init_from)
    config, dataset, _ = read_run(path)
    trained_on = DatasetSpec.from_json(dataset["spec"])
    if trained_on.agents != spec.agents:
        raise ValueError(
            f"--init_from {path}: it was trained on agents/features {trained_on.agent_names} "
            f"that differ from this dataset's {spec.agent_names} (names, state or action features)"
        )
    free = set(EXECUTION_SETTINGS) | set(TRAINING_ONLY_SETTINGS)

    def network(policy: PolicyConfig) -> dict:  # dotted names -> values of the method's settings
        d = json.loads(json.dumps(to_dict(policy)))  # tuples -> lists, however parsed
        d = {k: d[k] for k in ("method", "observation", policy.settings_field)}
        return {k: v for k, v in _flatten(d).items() if k.removeprefix("diffusion.") not in free}

    saved = network(from_dict(TrainRunConfig, config).policy)  # upgraded by read_run
    wanted = network(cfg.policy)
    if saved != wanted:
        diff = [
            f"policy.{k}"
            for k in sorted(saved.keys() | wanted.keys())
            if saved.get(k) != wanted.get(k)
        ]
        raise ValueError(
            f"--init_from {path}: its policy settings differ in {diff}; only "
            f"{sorted(free)} may change when fine-tuning (use that run's --config_path)"
        )
    return path, stats_from_json(dataset["stats"])


def _flatten(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out |= _flatten(v, f"{prefix}{k}.")
        else:
            out[prefix + k] = v
    return out


def train_run(cfg: TrainRunConfig, echo: Callable[[str], None] = print) -> tuple[Path, dict]:
    """Train (or resume) the run ``cfg``; returns its output folder and last metrics record."""
    t0 = time.time()
    out = output_dir(cfg)
    check_output(out, cfg)
    root = resolve_dataset(cfg.dataset)
    info = read_info(root)
    data = load(root)
    init = None
    if cfg.init_from and cfg.resume:  # a fine-tune keeps the statistics it started from
        stats = stats_from_json(read_run(resolve_checkpoint(out))[1]["stats"])
    elif cfg.init_from:
        init, stats = check_init(cfg, info.spec)
    else:
        stats = compute_stats(data)
    torch.manual_seed(cfg.train.seed)
    policy = make_policy(cfg.policy, info.spec, stats, data)
    n_params = sum(p.numel() for p in policy.parameters())
    echo(
        f"{cfg.policy.method} on {root}: {info.num_episodes} episodes, {info.num_frames} frames, "
        f"agents {info.spec.agent_names}; {n_params / 1e6:.2f} M parameters"
    )
    trainer = Trainer(
        policy,
        data,
        cfg.policy.horizon,
        cfg.train,
        out,
        run_config(cfg, out),
        info.spec,
        stats,
        cfg.wandb,
    )
    if cfg.resume:
        echo(f"resumed from {trainer.resume()} (step {trainer.step})")
    elif init is not None:
        echo(f"initialised from {trainer.init_weights(init)} (weights and EMA)")
    echo(f"device {trainer.device}, {cfg.train.steps} steps, batch {cfg.train.batch_size}/agent")
    record = trainer.fit()
    losses = ", ".join(f"{k} {v:.4f}" for k, v in record.items() if k.startswith("loss"))
    echo(f"done in {time.time() - t0:.1f} s: step {trainer.step}, {losses}")
    echo(f"checkpoints in {trainer.checkpoint_dir}")
    return out, record | {"wall_s": time.time() - t0, "parameters": n_params}
