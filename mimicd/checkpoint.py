"""Checkpoints: atomic, rotated, tensors + JSON only, and safe to load.

Built on ``torchrl.checkpoint`` (TorchRL 0.14): :class:`~torchrl.checkpoint.Checkpoint` writes
each component's ``state_dict`` as TensorDict tensors plus a JSON schema, stages everything next to
the destination and publishes it with one ``os.replace`` (a crash mid-write never replaces the
previous checkpoint); :class:`~torchrl.checkpoint.CheckpointRotation` keeps the newest k;
:class:`~torchrl.checkpoint.GlobalRNGState` captures Python / NumPy / torch RNGs. Nothing is
pickled, and :func:`check_archive` refuses any file that holds anything but JSON and raw
tensors before it is read, so loading never runs code.

What mimicd adds by hand:

* the ``archive`` layout (one zip file per checkpoint): zip stores a CRC-32 of every member, so a
  truncated or bit-flipped file is *detected* on load instead of silently giving wrong tensors;
* :func:`load_checkpoint` turns every failure into one :class:`CheckpointError` naming the file,
  and :func:`load_latest_good` falls back to the newest checkpoint that loads;
* :class:`StateOf` wraps the torch generators so they checkpoint like modules;
* a format version (:data:`FORMAT_VERSION`) in every file, checked on load;
* :class:`Checkpointer`, what the trainer saves through: its components, the run config and
  the dataset's spec and statistics (from which :func:`mimicd.policy.load_policy` rebuilds the
  policy: no code is stored in the file).

This module only reads and writes files; what a run folder holds and how a policy is rebuilt
from it is :mod:`mimicd.run`.
"""

from __future__ import annotations

import json
import logging
import math
import zipfile
from collections.abc import Callable, Mapping
from pathlib import Path, PurePosixPath

import torch
from tensordict import TensorDict
from torchrl.checkpoint import Checkpoint, CheckpointRotation, GlobalRNGState

from mimicd.errors import CheckpointError

log = logging.getLogger(__name__)

PREFIX = "checkpoint"
SAFE_SUFFIXES = (".json", ".memmap")  # the only entries a mimicd checkpoint holds
# Version of what a checkpoint holds (its components and the config layout). A file of another
# version is refused with a message, never half-read.
FORMAT_VERSION = 2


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


class Strict:
    """``obj``'s state, restored only where every stored tensor has the dtype and shape of the one
    it replaces: ``load_state_dict`` would silently cast, say, int32 bits into float weights."""

    def __init__(self, obj):
        self.obj = obj

    def state_dict(self) -> dict:
        return self.obj.state_dict()

    def load_state_dict(self, state) -> None:
        _check_like(state, self.obj.state_dict(), "")
        self.obj.load_state_dict(state)


def _check_like(stored, current, where: str) -> None:
    if isinstance(stored, torch.Tensor) and isinstance(current, torch.Tensor):
        if stored.dtype != current.dtype or stored.shape != current.shape:
            raise ValueError(
                f"state entry {where.lstrip('.') or '(root)'} is stored as {stored.dtype} "
                f"{list(stored.shape)}, but the object it loads into holds {current.dtype} "
                f"{list(current.shape)}"
            )
    elif isinstance(stored, Mapping) and isinstance(current, Mapping):
        for key in stored.keys() & current.keys():
            _check_like(stored[key], current[key], f"{where}.{key}")
    elif isinstance(stored, list | tuple) and isinstance(current, list | tuple):
        for i, (a, b) in enumerate(zip(stored, current, strict=False)):
            _check_like(a, b, f"{where}[{i}]")


def _strict(components: dict) -> dict:
    return {
        k: v if isinstance(v, dict) or not hasattr(v, "load_state_dict") else Strict(v)
        for k, v in components.items()
    }


def make_checkpoint(**components) -> Checkpoint:
    """A single-file (zip) ``torchrl.checkpoint.Checkpoint`` of the given components, plus the
    process-global RNGs under ``"rng"`` and the format version. Dicts are stored as JSON, the
    rest by ``state_dict``."""
    version = {"version": FORMAT_VERSION}
    components = _strict(components)
    return Checkpoint(format="archive", rng=GlobalRNGState(), format_version=version, **components)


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


def _corrupt(path: Path, why) -> CheckpointError:
    return CheckpointError(
        f"checkpoint {path} is truncated or corrupt and cannot be loaded ({why}). Other "
        "checkpoints next to it are untouched: load one of them, or resume (which uses the "
        "newest checkpoint that loads)"
    )


def check_archive(path: Path) -> None:
    """Refuse a checkpoint that holds anything but JSON and raw tensor files, before anything in
    it is deserialised. mimicd writes only those; any other entry (e.g. a tensordict
    ``other.pickle``, or a ``torch.save`` file) could run code when loaded."""
    try:
        with zipfile.ZipFile(path) as archive:
            sizes = {info.filename: info.file_size for info in archive.infolist()}
            for name in sizes:
                parts = PurePosixPath(name).parts
                if name.startswith("/") or ".." in parts or not name.endswith(SAFE_SUFFIXES):
                    raise CheckpointError(
                        f"checkpoint {path} holds the entry {name!r}, which is neither JSON nor a "
                        "raw tensor file. mimicd never writes such entries and refuses to load a "
                        "file that could run code: do not use this checkpoint"
                    )
            for name in sizes:
                if name.endswith("/meta.json"):
                    _check_tensor_sizes(path, name, json.loads(archive.read(name)), sizes)
    except FileNotFoundError as e:
        raise CheckpointError(f"checkpoint {path} does not exist") from e
    except CheckpointError:
        raise
    except Exception as e:  # any failure to parse a damaged file: BadZipFile, a bad header...
        raise _corrupt(path, e) from e


def _check_tensor_sizes(path: Path, meta_name: str, meta: dict, sizes: dict[str, int]) -> None:
    """Every raw tensor must hold exactly the bytes its shape and dtype in ``meta.json`` need: a
    tensor read with another dtype or shape would load as other numbers without any error."""
    folder = meta_name.removesuffix("meta.json")
    for key, entry in meta.items():
        if not (isinstance(entry, dict) and "dtype" in entry and "shape" in entry):
            continue  # tensordict's own bookkeeping (class, batch size)
        name = f"{folder}{key}.memmap"
        dtype = getattr(torch, str(entry["dtype"]).removeprefix("torch."), None)
        if not isinstance(dtype, torch.dtype) or name not in sizes:
            raise _corrupt(path, f"{meta_name} describes {key!r} as {entry}, without its data")
        need = math.prod(entry["shape"]) * dtype.itemsize
        if sizes[name] != need:
            raise _corrupt(
                path,
                f"{name} holds {sizes[name]} bytes, but {meta_name} gives it shape "
                f"{entry['shape']} and {entry['dtype']} ({need} bytes)",
            )


def load_checkpoint(ckpt: Checkpoint, path: str | Path, components=None) -> dict:
    """Load ``path`` into the registered components; returns the JSON components' values.

    Raises :class:`CheckpointError` when the file is missing, truncated, corrupt (CRC mismatch),
    does not match the registered components, or holds an entry that is not JSON or a raw tensor
    (:func:`check_archive`, run first).
    """
    path = Path(path)
    check_archive(path)
    try:
        result = ckpt.load(path, components=components)
    except FileNotFoundError as e:
        raise CheckpointError(f"checkpoint {path} does not exist") from e
    except RuntimeError as e:
        if "state_dict" not in str(e):  # load_state_dict: missing keys or a shape mismatch
            raise _corrupt(path, e) from e
        raise CheckpointError(f"the weights in {path} do not fit this policy: {e}") from e
    except Exception as e:  # any failure to parse a damaged file
        raise _corrupt(path, e) from e
    return dict(result.values)


def _named(directory: Path) -> list[Path]:
    """The files of ``directory`` named like checkpoints, whether or not they are readable."""
    return sorted(directory.glob(f"{PREFIX}-*.torchrl")) if directory.is_dir() else []


def _refuse_unreadable(directory: Path) -> None:
    """Raise when ``directory`` holds files named like checkpoints but none of them is readable."""
    if files := [p.name for p in _named(directory)]:
        raise CheckpointError(f"every checkpoint in {directory} is corrupt: {files}")


def checkpoints(directory: str | Path) -> list[Path]:
    """Every checkpoint in ``directory`` whose manifest is readable, oldest first; each file
    named like a checkpoint whose manifest cannot be read is logged and left out."""
    directory = Path(directory)
    if not directory.is_dir():
        return []
    good = list(rotation(directory, 1).checkpoints())  # absolute paths
    readable = {p.resolve() for p in good}
    for path in _named(directory):
        if path.resolve() not in readable:
            log.warning("skipping %s: its manifest cannot be read (truncated or corrupt)", path)
    return good


def load_latest_good(ckpt: Checkpoint, directory: str | Path) -> tuple[Path, dict]:
    """Load the newest checkpoint in ``directory`` that loads; warn about each one skipped."""
    found = checkpoints(directory)
    if not found:
        _refuse_unreadable(Path(directory))
        raise CheckpointError(f"no checkpoint found in {directory}: nothing to resume")
    reasons = []
    for path in reversed(found):
        try:
            return path, load_checkpoint(ckpt, path)
        except CheckpointError as e:
            log.warning("skipping %s: %s", path.name, e)
            reasons.append(f"{path.name}: {e}")
    raise CheckpointError(f"every checkpoint in {directory} is corrupt: " + "; ".join(reasons))


def newest_checkpoint(path: str | Path) -> Path:
    """A checkpoint file as it is, or the newest readable one in a run folder or its
    ``checkpoints`` folder (:func:`mimicd.sources.resolve_checkpoint` also takes pretrained
    folders and ``hf:USER/NAME``)."""
    path = Path(path)
    if path.is_file():
        return path
    for d in (path / "checkpoints", path):
        found = checkpoints(d)
        if found:
            return found[-1]
        _refuse_unreadable(d)
    raise CheckpointError(f"{path} is neither a checkpoint file nor a folder holding checkpoints")


def read_checkpoint(path: str | Path) -> tuple[dict, dict, dict]:
    """The JSON parts of a checkpoint file: ``(config, dataset, trainer)``.

    ``config`` is the resolved run config (:func:`mimicd.config.to_dict` of a
    :class:`~mimicd.config.TrainRunConfig`), ``dataset`` holds ``spec`` and ``stats``,
    ``trainer`` the step reached. Raises :class:`CheckpointError` for a file of another
    :data:`FORMAT_VERSION`. (:func:`mimicd.sources.read_run` reads pretrained folders too.)
    """
    config, dataset, trainer, version = {}, {}, {}, {}
    ckpt = Checkpoint(
        format="archive", config=config, dataset=dataset, trainer=trainer, format_version=version
    )
    error = None
    try:
        load_checkpoint(ckpt, path, components=["format_version", "config", "dataset", "trainer"])
    except CheckpointError as e:  # no version (written before versions existed), or corrupt
        error = e
        try:
            load_checkpoint(ckpt, path, components=["format_version"])
        except CheckpointError:  # unversioned, unless even its config does not load
            load_checkpoint(ckpt, path, components=["config"])
    if version.get("version") != FORMAT_VERSION:
        raise CheckpointError(
            f"checkpoint {path} has format version {version.get('version', 1)}; this mimicd "
            f"reads version {FORMAT_VERSION}. Retrain it, or load it with the mimicd release "
            "that wrote it"
        )
    if error is not None:  # versioned, but another part does not load
        raise error
    return config, dataset, trainer


def stats_to_json(stats: TensorDict) -> dict:
    return {".".join(k): v.tolist() for k, v in stats.items(include_nested=True, leaves_only=True)}


STAT_NAMES = ("mean", "std", "min", "max")


def stats_from_json(d: dict) -> TensorDict:
    """Normalisation statistics from their JSON form (``"agents.action.std": [[...], ...]``),
    checked: each a rectangular array of finite numbers, a deviation never negative, and the
    four statistics of one feature of one shape. A ``CheckpointError`` names the bad key."""
    if not isinstance(d, dict) or not d:
        raise CheckpointError("the normaliser statistics are missing or not a mapping")
    td, shapes = TensorDict({}, batch_size=[]), {}
    for k, v in d.items():
        parts = tuple(str(k).split("."))
        if len(parts) < 2 or parts[-1] not in STAT_NAMES or not all(parts):
            raise CheckpointError(f"statistic {k!r}: not <feature>.{{{','.join(STAT_NAMES)}}}")
        try:
            t = torch.tensor(v, dtype=torch.float32)
        except (TypeError, ValueError, RuntimeError) as e:
            raise CheckpointError(f"statistic {k!r}: not a rectangular array of numbers") from e
        if t.ndim == 0 or t.numel() == 0 or t.numel() > 1 << 20:
            raise CheckpointError(f"statistic {k!r}: shape {list(t.shape)} is not a feature's")
        if not torch.isfinite(t).all():
            raise CheckpointError(f"statistic {k!r} holds NaN or infinite values")
        if parts[-1] == "std" and (t < 0).any():
            raise CheckpointError(f"statistic {k!r} holds a negative deviation")
        if shapes.setdefault(parts[:-1], t.shape) != t.shape:
            raise CheckpointError(
                f"statistic {k!r}: shape {list(t.shape)}, and the same feature's other "
                f"statistics have {list(shapes[parts[:-1]])}"
            )
        td[parts] = t
    return td


def load_parts(path: str | Path, **modules) -> None:
    """Load the stored components of checkpoint file ``path`` named by the keywords (e.g.
    ``policy=``, ``ema=``) into the given modules; nothing else of the checkpoint is read."""
    ckpt = Checkpoint(format="archive", **_strict(modules))
    load_checkpoint(ckpt, path, components=list(modules))


class Checkpointer:
    """Where and what a training run checkpoints.

    Args:
        directory: the run's ``checkpoints`` folder.
        keep_last: checkpoints kept (the newest).
        run_config: the resolved run config (JSON data), stored in every checkpoint.
        spec, stats: the dataset's spec and statistics, stored so a checkpoint rebuilds the
            policy without the dataset.
        demo_stats: for a fine-tune, which keeps the normaliser ``stats`` of the policy it
            started from, the statistics of its own demos (stored as ``demo_stats``, so that an
            export can check that a moved dataset holds those demos).

    :meth:`attach` registers the trainer's stateful components once; :meth:`save` and
    :meth:`load_latest` then write and restore all of them.
    """

    def __init__(
        self,
        directory: str | Path,
        keep_last: int,
        run_config: dict,
        spec,
        stats: TensorDict,
        demo_stats: TensorDict | None = None,
    ):
        self.directory, self.keep_last = Path(directory), keep_last
        self.run_config = run_config
        self.dataset = {"spec": spec.to_json(), "stats": stats_to_json(stats)}
        if demo_stats is not None:
            self.dataset["demo_stats"] = stats_to_json(demo_stats)
        self.checkpoint: Checkpoint | None = None  # the torchrl Checkpoint, once attached

    @property
    def run_dir(self) -> Path:
        return self.directory.parent

    def attach(self, **components) -> None:
        """Register the components (modules, optimizer, scheduler, :class:`StateOf`, dicts)."""
        self.checkpoint = make_checkpoint(
            config=self.run_config, dataset=self.dataset, **components
        )

    def save(self, step: int) -> Path:
        return save_checkpoint(self.checkpoint, self.directory, step, self.keep_last)

    def load_latest(self) -> Path:
        """Restore the newest checkpoint that loads; returns its path."""
        path, _ = load_latest_good(self.checkpoint, self.directory)
        return path
