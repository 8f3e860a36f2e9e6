"""Checkpoints: atomic, rotated, tensors + JSON only, and safe to load.

Built on ``torchrl.checkpoint`` (TorchRL 0.14): :class:`~torchrl.checkpoint.Checkpoint` writes
each component's ``state_dict`` as TensorDict tensors plus a JSON schema, stages everything next to
the destination and publishes it with one ``os.replace`` (a crash mid-write never replaces the
previous checkpoint); :class:`~torchrl.checkpoint.CheckpointRotation` keeps the newest k;
:class:`~torchrl.checkpoint.GlobalRNGState` captures Python / NumPy / torch RNGs. Nothing is
pickled, so loading never runs code.

What mimicd adds by hand:

* the ``archive`` layout (one zip file per checkpoint): zip stores a CRC-32 of every member, so a
  truncated or bit-flipped file is *detected* on load instead of silently giving wrong tensors;
* :func:`load_checkpoint` turns every failure into one :class:`CheckpointError` naming the file,
  and :func:`load_latest_good` falls back to the newest checkpoint that loads;
* :class:`StateOf` wraps the torch generators so they checkpoint like modules;
* :func:`load_policy`, which rebuilds a policy from the stored config, dataset spec and
  statistics (no code in the file) and loads its raw or EMA weights.
"""

from __future__ import annotations

import dataclasses
import logging
import zipfile
from collections.abc import Callable
from pathlib import Path

import torch
from tensordict import TensorDict
from torchrl.checkpoint import Checkpoint, CheckpointRotation, GlobalRNGState
from torchrl.checkpoint import CheckpointError as TorchRLCheckpointError

log = logging.getLogger(__name__)

PREFIX = "checkpoint"


class CheckpointError(RuntimeError):
    """A checkpoint cannot be written or read; the message names the file and what to do."""


class StateOf:
    """Give any state a ``state_dict`` / ``load_state_dict`` pair (for ``Checkpoint``)."""

    def __init__(self, get: Callable[[], dict], set: Callable[[dict], None]):
        self._get, self._set = get, set

    def state_dict(self) -> dict:
        return self._get()

    def load_state_dict(self, state: dict) -> None:
        self._set(state)


def generators_state(gens: dict[str, torch.Generator]) -> StateOf:
    """Checkpointable states of named ``torch.Generator`` s."""

    def set_(state):
        for name, g in gens.items():
            g.set_state(state[name].cpu())

    return StateOf(lambda: {name: g.get_state() for name, g in gens.items()}, set_)


def make_checkpoint(**components) -> Checkpoint:
    """A single-file (zip) ``torchrl.checkpoint.Checkpoint`` of the given components, plus the
    process-global RNGs under ``"rng"``. Dicts are stored as JSON, the rest by ``state_dict``."""
    return Checkpoint(format="archive", rng=GlobalRNGState(), **components)


def rotation(directory: str | Path, keep_last: int) -> CheckpointRotation:
    return CheckpointRotation(directory, keep_last=keep_last, prefix=PREFIX)


def save_checkpoint(ckpt: Checkpoint, directory: str | Path, step: int, keep_last: int) -> Path:
    """Write ``checkpoint-<step>.torchrl`` atomically and keep only the newest ``keep_last``."""
    try:
        return rotation(directory, keep_last).save(ckpt, step=step, metadata={"step": step})
    except OSError as e:
        raise CheckpointError(
            f"could not write the checkpoint of step {step} to {directory}: {e}; the previous "
            "checkpoints there are unchanged"
        ) from e


def load_checkpoint(ckpt: Checkpoint, path: str | Path, components=None) -> dict:
    """Load ``path`` into the registered components; returns the JSON components' values.

    Raises :class:`CheckpointError` when the file is missing, truncated, corrupt (CRC mismatch)
    or does not match the registered components.
    """
    path = Path(path)
    try:
        result = ckpt.load(path, components=components)
    except FileNotFoundError as e:
        raise CheckpointError(f"checkpoint {path} does not exist") from e
    except (TorchRLCheckpointError, zipfile.BadZipFile, OSError, KeyError, ValueError) as e:
        raise CheckpointError(
            f"checkpoint {path} is truncated or corrupt and cannot be loaded ({e}). Other "
            "checkpoints next to it are untouched: load one of them, or resume (which uses the "
            "newest checkpoint that loads)"
        ) from e
    return dict(result.values)


def checkpoints(directory: str | Path) -> list[Path]:
    """Every checkpoint in ``directory`` whose manifest is readable, oldest first."""
    directory = Path(directory)
    if not directory.is_dir():
        return []
    return list(rotation(directory, 1).checkpoints())


def load_latest_good(ckpt: Checkpoint, directory: str | Path) -> tuple[Path, dict]:
    """Load the newest checkpoint in ``directory`` that loads; warn about each one skipped."""
    found = checkpoints(directory)
    if not found:
        raise CheckpointError(f"no checkpoint found in {directory}: nothing to resume")
    for path in reversed(found):
        try:
            return path, load_checkpoint(ckpt, path)
        except CheckpointError as e:
            log.warning("skipping %s: %s", path.name, e)
    raise CheckpointError(f"every checkpoint in {directory} is corrupt: {[p.name for p in found]}")


def resolve_checkpoint(path: str | Path) -> Path:
    """A checkpoint file, or the newest one in a run folder / its ``checkpoints`` folder."""
    path = Path(path)
    if path.is_file():
        return path
    for d in (path / "checkpoints", path):
        found = checkpoints(d)
        if found:
            return found[-1]
    raise CheckpointError(f"{path} is neither a checkpoint file nor a folder holding checkpoints")


def read_run(path: str | Path) -> tuple[dict, dict, dict]:
    """The JSON parts of a checkpoint: ``(config, dataset, trainer)``.

    ``config`` is the resolved run config (:func:`mimicd.config.to_dict` of a
    :class:`~mimicd.config.TrainRunConfig`), ``dataset`` holds ``spec`` and ``stats``,
    ``trainer`` the step reached.
    """
    config, dataset, trainer = {}, {}, {}
    ckpt = Checkpoint(format="archive", config=config, dataset=dataset, trainer=trainer)
    load_checkpoint(ckpt, path, components=["config", "dataset", "trainer"])
    return upgrade_config(config), dataset, trainer


# Settings added after checkpoints were first written, with the value that every checkpoint
# written before the setting existed was trained with: (path in the config, value).
LEGACY_SETTINGS = ((("policy", "diffusion", "denoiser", "obs_embedding"), "tokens"),)


def upgrade_config(config: dict) -> dict:
    """Fill in the :data:`LEGACY_SETTINGS` a checkpoint's config predates (in place)."""
    for path, value in LEGACY_SETTINGS:
        d = config
        for k in path[:-1]:
            d = d.get(k) if isinstance(d, dict) else None
        if isinstance(d, dict):
            d.setdefault(path[-1], value)
    return config


def stats_to_json(stats: TensorDict) -> dict:
    return {".".join(k): v.tolist() for k, v in stats.items(include_nested=True, leaves_only=True)}


def stats_from_json(d: dict) -> TensorDict:
    td = TensorDict({}, batch_size=[])
    for k, v in d.items():
        td[tuple(k.split("."))] = torch.tensor(v, dtype=torch.float32)
    return td


EXECUTION_SETTINGS = (
    "n_action_steps",
    "num_inference_steps",
    "sampler",
    "guidance_scale",
    "warm_start_sigma",
    "noise_persistence",
    "plan_bound",
)

# Diffusion settings that shape only the training loss: a fine-tuned run (``init_from``) may
# change them, and the execution settings, and nothing else of the policy.
TRAINING_ONLY_SETTINGS = (
    "P_mean",
    "P_std",
    "endpoint_loss_weight",
    "condition_dropout",
    "condition_dropout_mode",
    "state_noise",
)


def load_weights(path: str | Path, policy: torch.nn.Module, ema: torch.nn.Module | None = None):
    """Load the trained weights of checkpoint ``path`` into ``policy`` (and its EMA copy).

    ``ema`` (an ``AveragedModel`` of ``policy``) gets the checkpoint's EMA, or a copy of the
    loaded weights when that run kept none. Optimizer, schedule and RNG states are not read.
    """
    config, _, _ = read_run(path)
    saved_ema = config.get("train", {}).get("ema_decay", 0) > 0
    parts = {"policy": policy} | ({"ema": ema} if ema is not None and saved_ema else {})
    try:
        load_checkpoint(Checkpoint(format="archive", **parts), path, components=list(parts))
    except RuntimeError as e:  # load_state_dict: missing keys or shape mismatch
        if isinstance(e, CheckpointError):
            raise
        raise CheckpointError(f"the weights in {path} do not fit this policy: {e}") from e
    if ema is not None and not saved_ema:
        ema.module.load_state_dict(policy.state_dict())


def load_policy(
    path: str | Path,
    ema: bool = True,
    device: str | torch.device = "cpu",
    execution: dict | None = None,
):
    """Rebuild the trained policy stored at ``path`` (a file or a run folder), in eval mode.

    Args:
        ema: load the EMA weights (what the paper evaluates) rather than the raw ones.
        execution: diffusion settings to change for execution only (keys of
            ``EXECUTION_SETTINGS``, e.g. ``{"num_inference_steps": 20}``); the trained weights
            do not depend on them. The returned run config records them.

    Returns ``(policy, run_config)`` where ``run_config`` is a
    :class:`~mimicd.config.TrainRunConfig`.
    """
    from torch.optim.swa_utils import AveragedModel

    from mimicd.config import TrainRunConfig, from_dict
    from mimicd.data.schema import DatasetSpec
    from mimicd.factory import make_policy

    path = resolve_checkpoint(path)
    config, dataset, _ = read_run(path)
    run = from_dict(TrainRunConfig, config)
    if execution:
        unknown = sorted(set(execution) - set(EXECUTION_SETTINGS))
        if unknown:
            raise ValueError(f"not execution settings: {unknown}; allowed: {EXECUTION_SETTINGS}")
        if run.policy.method not in ("diffusion", "centralized"):
            raise ValueError(
                f"execution settings {sorted(execution)} apply to diffusion policies; "
                f"{path} holds a {run.policy.method!r} policy"
            )
        run.policy.diffusion = dataclasses.replace(run.policy.diffusion, **execution)
    spec = DatasetSpec.from_json(dataset["spec"])
    policy = make_policy(run.policy, spec, stats_from_json(dataset["stats"]), measure=False)
    if ema and run.train.ema_decay > 0:
        averaged = AveragedModel(policy, use_buffers=True)
        load_checkpoint(Checkpoint(format="archive", ema=averaged), path, components=["ema"])
        policy = averaged.module
    else:
        load_checkpoint(Checkpoint(format="archive", policy=policy), path, components=["policy"])
    return policy.to(device).eval(), run
