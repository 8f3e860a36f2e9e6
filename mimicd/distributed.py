"""Several processes, one run: ``torch.distributed`` as ``torchrun`` launches it.

``torchrun --nproc_per_node=K recipes/train.py ...`` starts K copies of the recipe with
``RANK``, ``WORLD_SIZE``, ``LOCAL_RANK`` and the rendezvous in their environment;
:func:`init` reads them and joins the process group (gloo on CPUs, NCCL on CUDA, unless the
config names one). Without torchrun nothing here does anything: :data:`SINGLE` is the world of
one process, and every helper is then the identity.

The data-parallel training (:class:`mimicd.trainer.Trainer`) keeps the run what it is in one
process: the global batch is the preset's, split evenly over the ranks, each rank draws its
windows and noise from its own generators, DistributedDataParallel averages the gradients of
the summed per-agent loss, and one AdamW step per iteration updates every head on every rank.
"""

from __future__ import annotations

import atexit
import os
from dataclasses import dataclass

import numpy as np
import torch
import torch.distributed as dist

BACKENDS = ("auto", "gloo", "nccl")


@dataclass(frozen=True)
class World:
    """This process's place among the run's processes."""

    rank: int = 0
    size: int = 1
    local_rank: int = 0  # the rank on this machine (its GPU, where there are GPUs)
    local_size: int = 1  # processes on this machine (they share its cores)

    @property
    def distributed(self) -> bool:
        return self.size > 1

    @property
    def main(self) -> bool:
        """Rank 0: the one that writes checkpoints, metrics and logs."""
        return self.rank == 0


SINGLE = World()


def from_env() -> World:
    """The world torchrun describes in the environment (one process without it)."""
    try:
        return World(
            int(os.environ.get("RANK", 0)),
            int(os.environ.get("WORLD_SIZE", 1)),
            int(os.environ.get("LOCAL_RANK", 0)),
            int(os.environ.get("LOCAL_WORLD_SIZE", 1)),
        )
    except ValueError as e:
        raise ValueError(f"RANK / WORLD_SIZE / LOCAL_RANK must be integers: {e}") from e


def resolve_backend(backend: str, device: torch.device) -> str:
    """``"auto"``: NCCL for CUDA, gloo otherwise."""
    if backend not in BACKENDS:
        raise ValueError(f"TrainConfig.dist_backend must be one of {BACKENDS}, got {backend!r}")
    if backend == "auto":
        return "nccl" if device.type == "cuda" else "gloo"
    if backend == "nccl" and device.type != "cuda":
        raise ValueError("TrainConfig.dist_backend nccl needs CUDA devices; use gloo on CPUs")
    return backend


def init(backend: str = "auto", device: torch.device | str = "cpu") -> World:
    """Join the process group torchrun set up (once per process); the world. The group is
    left again when the process exits (:func:`close`)."""
    world = from_env()
    if world.distributed and not dist.is_initialized():
        dist.init_process_group(resolve_backend(backend, torch.device(device)))
        atexit.register(close)
    return world


def close() -> None:
    """Leave the process group (nothing outside one). Every recipe's process does it at exit,
    while the interpreter is still whole: a process that ends with the group alive may be
    aborted by gloo's worker threads as the interpreter is torn down (SIGABRT, "terminate
    called without an active exception"), and torchrun then fails the whole run."""
    if dist.is_available() and dist.is_initialized():
        dist.destroy_process_group()


def rank_seed(seed: int, rank: int) -> int:
    """Rank r's seed of a generator seeded ``seed`` in one process: the seed itself on rank 0
    (so one rank reproduces the single-process run's first draws), an independent stream from
    numpy's ``SeedSequence`` on the others."""
    if rank == 0:
        return int(seed)
    return int(np.random.SeedSequence([int(seed), int(rank)]).generate_state(1)[0])


def split_batch(batch_size: int, world: World) -> int:
    """The per-rank share of a global batch, which must split evenly."""
    if batch_size % world.size:
        raise ValueError(
            f"TrainConfig.batch_size {batch_size} does not split over {world.size} processes: "
            f"use a multiple of {world.size} (the global batch is the preset's, split evenly)"
        )
    return batch_size // world.size


def _on_backend(t: torch.Tensor) -> torch.Tensor:
    """Collectives run on the backend's device: CUDA for NCCL, the CPU for gloo."""
    if dist.get_backend() == "nccl":
        return t.to(torch.device("cuda", torch.cuda.current_device()))
    return t


def together(fn, world: World, main_only: bool = False):
    """Run ``fn`` on every rank (or on rank 0 alone), and make a failure everyone's: an error
    on any rank is raised on every rank, so none waits for the failed one at a collective.
    Returns ``fn``'s result (None where it did not run)."""
    error, result = None, None
    if world.main or not main_only:
        try:
            result = fn()
        except Exception as e:  # re-raised below, after the others heard of it
            error = e
    if world.distributed:
        reports = all_gather(None if error is None else f"{type(error).__name__}: {error}", world)
        failed = [(r, m) for r, m in enumerate(reports) if m is not None]
        if error is None and failed:
            raise RuntimeError(f"rank {failed[0][0]} stopped the run: {failed[0][1]}")
    if error is not None:
        raise error
    return result


def on_main_first(fn, world: World):
    """Run ``fn`` on rank 0 (e.g. checking and creating the run folder), then let the others
    go on (:func:`together`)."""
    return together(fn, world, main_only=True)


def all_gather(obj, world: World) -> list:
    """Every rank's ``obj`` (picklable), in rank order; ``[obj]`` in one process."""
    if not world.distributed:
        return [obj]
    out = [None] * world.size
    dist.all_gather_object(out, obj)
    return out


def any_rank(flag: bool, world: World) -> bool:
    """True on every rank when ``flag`` is true on any (a stop that every rank takes at the
    same step, so none waits at a collective the others left)."""
    if not world.distributed:
        return flag
    t = _on_backend(torch.tensor([1.0 if flag else 0.0]))
    dist.all_reduce(t, op=dist.ReduceOp.MAX)
    return bool(t.item())


def mean_over_ranks(values: dict[str, float], world: World) -> dict[str, float]:
    """Each value averaged over the ranks (the logged losses of the whole global batch)."""
    if not world.distributed or not values:
        return values
    names = sorted(values)
    t = _on_backend(torch.tensor([values[k] for k in names], dtype=torch.float64))
    dist.all_reduce(t)
    return {k: float(v) / world.size for k, v in zip(names, t.tolist(), strict=True)}


def shard(items: list, world: World) -> list:
    """This rank's share of independent work items (round robin: rank r takes r, r + K, ...)."""
    return list(items)[world.rank :: world.size]


def gather_shards(results: list, world: World) -> list | None:
    """On rank 0: every rank's ``results`` of :func:`shard` put back in the items' order (what
    one process would have produced); None on the other ranks."""
    parts = all_gather(results, world)
    if not world.main:
        return None
    out = [None] * sum(len(p) for p in parts)
    for r, part in enumerate(parts):
        out[r :: world.size] = part
    return out


def barrier(world: World) -> None:
    if world.distributed:
        dist.barrier()
