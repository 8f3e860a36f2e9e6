"""Precision and compilation chosen from the hardware: the rule for every kind of device.

The capability queries (torch's CPU ISA flags, CUDA's bf16 support) are faked; nothing here
depends on the machine the tests run on.
"""

from __future__ import annotations

import pytest
import torch

from mimicd import hardware
from mimicd.config import EnvRolloutConfig, TrainConfig, TrainRunConfig
from mimicd.hardware import resolve_amp, resolve_compile

AMX = {"amx_bf16": True, "avx512_bf16": True, "avx512_f": True}
AVX512_BF16 = {"amx_bf16": False, "avx512_bf16": True, "avx512_f": True}
AVX512_ONLY = {"amx_bf16": False, "avx512_bf16": False, "avx512_f": True}
AVX2 = {"avx2": True}


@pytest.mark.parametrize(
    ("caps", "want"),
    [(AMX, "bf16"), (AVX512_BF16, "bf16"), (AVX512_ONLY, "none"), (AVX2, "none"), ({}, "none")],
)
def test_auto_on_a_cpu_is_bf16_only_where_the_cpu_multiplies_it_natively(caps, want, monkeypatch):
    monkeypatch.setattr(hardware, "cpu_capabilities", lambda: caps)
    assert resolve_amp("auto", "cpu") == want
    assert resolve_amp("none", "cpu") == "none" and resolve_amp("bf16", "cpu") == "bf16"


@pytest.mark.parametrize("bf16", [True, False])
def test_auto_on_cuda_follows_the_devices_bf16_support(bf16, monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_bf16_supported", lambda *a, **k: bf16)
    monkeypatch.setattr(hardware, "cpu_capabilities", lambda: AMX)  # the CPU does not matter
    assert resolve_amp("auto", "cuda") == ("bf16" if bf16 else "none")
    assert resolve_amp("none", "cuda") == "none"
    assert not resolve_compile("auto", "cuda", "train", 10**6)
    assert not resolve_compile("auto", "cuda", "plan", rollouts=100)


@pytest.mark.parametrize("caps", [AMX, AVX512_ONLY])
def test_compile_auto_trains_compiled_only_for_long_runs_on_native_bf16(caps, monkeypatch):
    monkeypatch.setattr(hardware, "cpu_capabilities", lambda: caps)
    long_run = hardware.COMPILE_TRAIN_MIN_STEPS
    assert resolve_compile("auto", "cpu", "train", long_run) == (caps is AMX)
    assert not resolve_compile("auto", "cpu", "train", long_run - 1)
    # the planner compiles on every CPU, for evaluations long enough to repay the compile
    many = hardware.COMPILE_PLAN_MIN_ROLLOUTS
    assert resolve_compile("auto", "cpu", "plan", rollouts=many)
    assert not resolve_compile("auto", "cpu", "plan", rollouts=many - 1)
    assert resolve_compile("true", "cpu", "train", 1) and not resolve_compile(False, "cpu", "plan")


def test_settings_accept_auto_booleans_and_refuse_the_rest():
    assert TrainConfig().amp == "auto" and TrainConfig().compile == "auto"
    assert EnvRolloutConfig().amp == "auto" and EnvRolloutConfig().compile == "auto"
    assert TrainConfig(compile=True).compile == "true"  # as YAML gives it
    assert EnvRolloutConfig(compile="False").compile == "false"  # as the command line gives it
    with pytest.raises(ValueError, match="amp"):
        TrainConfig(amp="fp16")
    with pytest.raises(ValueError, match="compile must be one of"):
        EnvRolloutConfig(compile="sometimes")


def test_the_run_config_records_what_auto_chose(monkeypatch):
    from mimicd.run import resolved

    for caps, amp in ((AMX, "bf16"), (AVX512_ONLY, "none")):
        monkeypatch.setattr(hardware, "cpu_capabilities", lambda caps=caps: caps)
        cfg = TrainRunConfig(train=TrainConfig(steps=50_000, device="cpu"))
        got = resolved(cfg).train
        assert (got.amp, got.compile) == (amp, "true" if caps is AMX else "false")
        assert cfg.train.amp == "auto"  # the caller's config is left as given


def test_the_description_names_cpu_bf16_threads_and_torch():
    line = hardware.describe()
    assert "native bf16:" in line and "torch threads" in line and torch.__version__ in line
    assert f"{hardware.available_cores()} cores available" in line
