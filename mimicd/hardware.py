"""What the machine can do fast, and the precision and compilation chosen from it.

bf16 autocast pays only where the hardware multiplies bf16 natively. On a CPU that means AMX
(``amx_bf16``) or AVX-512-BF16 (``avx512_bf16``); on CUDA, a device that supports bf16.
Elsewhere bf16 matmuls are emulated and several times slower than fp32: measured on a 2-core
Xeon with AVX-512F only, 17 GFLOP/s in bf16 against 68 in fp32, and a training step of 1,122 ms
against 544 ms. So ``amp: auto``, the default everywhere, resolves to ``bf16`` on such hardware
and to ``none`` (fp32) otherwise.

``compile: auto`` follows measurements of this project (``benchmarks/README.md``):

* training: ``torch.compile`` costs about a minute once on a CPU (69 s at width 128) and then
  saves 0–15 % of a step (none at width 128, 2–15 % at the paper's 256). So it compiles only for
  runs of at least :data:`COMPILE_TRAIN_MIN_STEPS` steps, and only where bf16 is native: on
  a 2-core AMD EPYC (AVX2, fp32) a compiled width-128 road step was no faster than an eager
  one (5.1–5.3 against 5.3–5.6 steps/s);
* the planner: compiling takes 23–35 s and saves 4 s (width 128) to 20 s (width 256) per seed
  of 100 swap episodes in bf16. So it compiles for evaluations of at least
  :data:`COMPILE_PLAN_MIN_ROLLOUTS` seeds (the paper's is 10), on CPUs only;
* on CUDA nothing was measured, and both stay eager.

The CPU's capabilities come from torch (``torch.cpu.get_capabilities()``, the same query torch's
own kernels dispatch on), not from parsing ``/proc/cpuinfo``.
"""

from __future__ import annotations

import logging
import os
import platform
from contextlib import AbstractContextManager, nullcontext

import torch

from mimicd.config.checks import AMP_CHOICES, compile_setting

log = logging.getLogger(__name__)

COMPILE_TRAIN_MIN_STEPS = 10_000
COMPILE_PLAN_MIN_ROLLOUTS = 5


def cpu_capabilities() -> dict:
    """The CPU's ISA flags and name, as torch sees them (empty where torch cannot say)."""
    get = getattr(torch.cpu, "get_capabilities", None)
    if get is not None:
        return dict(get())
    queries = {  # older torch: the private queries behind the same flags
        "amx_bf16": "_is_amx_tile_supported",
        "avx512_bf16": "_is_avx512_bf16_supported",
        "avx512_f": "_is_avx512_supported",
    }
    return {f: bool(getattr(torch.cpu, q)()) for f, q in queries.items() if hasattr(torch.cpu, q)}


def native_bf16(device: torch.device | str = "cpu", caps: dict | None = None) -> bool:
    """Whether ``device`` multiplies bf16 natively (so bf16 autocast is faster than fp32)."""
    device = torch.device(device)
    if device.type == "cuda":
        return bool(torch.cuda.is_bf16_supported())
    if device.type != "cpu":
        return False
    caps = cpu_capabilities() if caps is None else caps
    return bool(caps.get("amx_bf16") or caps.get("avx512_bf16"))


def resolve_amp(amp: str, device: torch.device | str = "cpu", caps: dict | None = None) -> str:
    """``"auto"`` -> ``"bf16"`` where :func:`native_bf16`, else ``"none"``; others unchanged."""
    if amp not in AMP_CHOICES:
        raise ValueError(f"amp must be one of {AMP_CHOICES}, got {amp!r}")
    if amp != "auto":
        return amp
    return "bf16" if native_bf16(device, caps) else "none"


def precision_name(amp: str) -> str:
    """How a resolved amp setting computes, as a card states it: ``"none"`` is plain fp32,
    ``"bf16"`` is bf16 autocast (an unresolved ``"auto"`` stays as it is)."""
    return {"none": "fp32", "bf16": "bf16 autocast"}.get(amp, amp)


def resolve_compile(
    setting,
    device: torch.device | str = "cpu",
    use: str = "plan",
    steps: int = 0,
    rollouts: int = 1,
    caps: dict | None = None,
) -> bool:
    """Whether to ``torch.compile``: ``use`` is ``"train"`` (a run of ``steps`` steps) or
    ``"plan"`` (an evaluation of ``rollouts`` seeds); ``"auto"`` follows the rule of this
    module."""
    setting = compile_setting(setting)
    if setting != "auto":
        return setting == "true"
    device = torch.device(device)
    if device.type != "cpu":
        return False
    if use == "train":
        return steps >= COMPILE_TRAIN_MIN_STEPS and native_bf16(device, caps)
    if use == "plan":
        return rollouts >= COMPILE_PLAN_MIN_ROLLOUTS
    raise ValueError(f"use must be 'train' or 'plan', got {use!r}")


def available_cores() -> int:
    """The cores this process may run on (its affinity mask, as taskset or a batch system set
    it), not the machine's count."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def describe(device: torch.device | str = "cpu") -> str:
    """One line for logs and benchmark headers: CPU, bf16 support, threads, torch build."""
    caps = cpu_capabilities()
    flags = [f for f in ("amx_bf16", "avx512_bf16", "avx512_f", "avx2") if caps.get(f)]
    name = caps.get("cpu_name") or platform.processor() or platform.machine()
    line = (
        f"CPU {name} ({', '.join(flags) or 'no AVX2'}; native bf16: "
        f"{'yes' if native_bf16('cpu', caps) else 'no'}), {available_cores()} cores available, "
        f"{torch.get_num_threads()} torch threads, torch {torch.__version__}"
    )
    device = torch.device(device)
    if device.type == "cuda":
        line += f", {torch.cuda.get_device_name(device)} (bf16: {native_bf16(device)})"
    return line


def cpu_kind(machine: str) -> str:
    """The CPU part of a :func:`describe` line: name, vector flags and native bf16, without
    cores, threads and torch build. Two machines of one kind run the same kernels, so the same
    seeds give bit-identical episodes on them; across kinds they differ (bf16 on AMX against
    emulated bf16, fp32 on AVX-512 against AVX2)."""
    return machine.split("), ", 1)[0] + ")" if "), " in machine else machine


def busy_warning() -> str | None:
    """A warning when the last minute's load average exceeds this process's cores: other work
    is running, and timings taken now are unreliable."""
    try:
        load = os.getloadavg()[0]
    except (AttributeError, OSError):
        return None
    cores = available_cores()
    if load <= cores + 0.5:
        return None
    return (
        f"warning: load average {load:.1f} over the last minute on {cores} cores: other "
        "processes are running, and timings taken now are unreliable"
    )


def resolve_device(name: str) -> torch.device:
    """``"auto"``: CUDA when present, else CPU; anything else as given (checked)."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    device = torch.device(name)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"TrainConfig.device is {name!r} but CUDA is not available here")
    return device


def autocast(amp: str, device: torch.device | str = "cpu") -> AbstractContextManager:
    """The one place a resolved precision is applied, in training and in planning alike: bf16
    autocast on ``device`` where ``amp`` is ``"bf16"``, fp32 (no context) where it is ``"none"``."""
    if amp == "bf16":
        return torch.autocast(torch.device(device).type, dtype=torch.bfloat16)
    return nullcontext()
