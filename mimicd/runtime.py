"""Where and how a run executes, settled once at its start: the device, the torchrun world,
the CPU threads, the precision and whether the networks are compiled.

A recipe resolves its :class:`Runtime` first and hands it down; nothing below resolves any of
it again (:class:`mimicd.trainer.Trainer` applies it). The library's entry points that are
given none resolve one the same way.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import torch

from mimicd import distributed
from mimicd.config import TrainConfig, TrainRunConfig
from mimicd.distributed import World
from mimicd.hardware import available_cores, resolve_amp, resolve_compile, resolve_device


@dataclass(frozen=True)
class Runtime:
    """The resolved settings of one process: ``amp`` is ``"bf16"`` or ``"none"``, never
    ``"auto"``; ``threads`` the torch CPU threads this process uses."""

    device: torch.device
    world: World
    threads: int
    amp: str
    compiled: bool

    @classmethod
    def for_training(cls, t: TrainConfig) -> Runtime:
        """The runtime of a training run: under torchrun it joins the process group, gives
        each process one GPU on CUDA machines and its share of the machine's cores."""
        device = resolve_device(t.device)
        world = distributed.init(t.dist_backend, device)
        if world.distributed and device.type == "cuda":
            device = torch.device("cuda", world.local_rank)  # one GPU per process
        threads = t.threads or max(available_cores() // world.local_size, 1)
        amp = resolve_amp(t.amp, device)  # "auto" -> what this hardware runs fastest
        compiled = resolve_compile(t.compile, device, "train", t.steps)
        return cls(device, world, threads, amp, compiled)

    def record(self, cfg: TrainRunConfig) -> TrainRunConfig:
        """``cfg`` with the precision and compilation chosen written in (what the run's
        ``config.json`` records)."""
        compiled = "true" if self.compiled else "false"
        train = dataclasses.replace(cfg.train, amp=self.amp, compile=compiled)
        return dataclasses.replace(cfg, train=train)
