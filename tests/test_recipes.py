"""Subprocess smoke tests of the data recipes, run exactly as the README shows them."""

from __future__ import annotations

import time

import pytest
from conftest import REPO, run_recipe

from mimicd.data import load

run = run_recipe


@pytest.mark.parametrize(
    ("recipe", "flag"),
    [
        ("recipes/convert.py", "--dst"),
        ("recipes/inspect_dataset.py", "--plot"),
        ("recipes/train.py", "--policy.diffusion.num_inference_steps"),
    ],
)
def test_help(recipe, flag):
    out = run(recipe, "--help").stdout
    assert "usage" in out.lower() and flag in out


def test_train_smoke_preset_resume_and_errors(tmp_path):
    from conftest import make_spec, write_dataset

    from mimicd.checkpoint import load_policy

    write_dataset(tmp_path / "ds", make_spec(2), [30, 40, 20])
    out = tmp_path / "run"
    args = ["recipes/train.py", "--config_path=recipes/configs/smoke.yaml"]
    args += [f"--dataset={tmp_path / 'ds'}", f"--output_dir={out}"]
    t0 = time.perf_counter()
    proc = run(*args)
    assert time.perf_counter() - t0 < 60
    assert "done in" in proc.stdout and "step 20" in proc.stdout
    assert (out / "config.yaml").exists() and (out / "metrics.jsonl").exists()
    policy, cfg = load_policy(out)
    assert not policy.training and cfg.train.steps == 20 and cfg.policy.diffusion.horizon == 8
    again = run(*args, check=False)
    assert again.returncode != 0 and "already holds a run: pass --resume=true" in again.stderr
    proc = run(*args, "--resume=true", "--train.steps=25")
    assert "resumed from" in proc.stdout and "(step 20)" in proc.stdout
    assert "step 25" in proc.stdout
    bad = run(*args[:2], f"--dataset={tmp_path / 'ds'}", "--policy.method=gail", check=False)
    assert bad.returncode != 0 and "PolicyConfig.method must be one of" in bad.stderr


@pytest.mark.parametrize("preset", sorted((REPO / "recipes/configs").glob("*.yaml")))
def test_presets_parse(preset):
    import draccus

    from mimicd.config import TrainRunConfig

    cfg = draccus.parse(TrainRunConfig, config_path=str(preset), args=[])
    assert cfg.policy.method in ("diffusion", "centralized", "bc", "magail")
    if "vanilla" in preset.name:
        assert not cfg.policy.observation.other_states
    if "mimicd" in preset.name:
        assert cfg.policy.observation.other_states


def test_convert_and_inspect(reference, tmp_path):
    ds, h5, back, png = (
        tmp_path / "swap",
        tmp_path / "swap.hdf5",
        tmp_path / "back",
        tmp_path / "swap.png",
    )
    out = run(
        "recipes/convert.py", "--env", "swap", "--src", str(reference / "swap"), "--dst", str(ds)
    ).stdout
    assert "100 episodes, 10000 frames" in out
    run("recipes/convert.py", "--src", str(ds), "--dst", str(h5))
    run("recipes/convert.py", "--src", str(h5), "--dst", str(back))
    assert (load(ds) == load(back)).all()
    out = run("recipes/inspect_dataset.py", "--dataset", str(ds), "--plot", str(png)).stdout
    assert "episodes  100   frames 10000" in out
    assert "[3]     7 (  7.0 %)  swap mode 4" in out
    assert "agents/action" in out and png.stat().st_size > 10_000


def test_errors_are_one_clear_line(tmp_path):
    proc = run("recipes/inspect_dataset.py", "--dataset", str(tmp_path / "missing"), check=False)
    assert proc.returncode != 0 and "error:" in proc.stderr and "is not a folder" in proc.stderr
    proc = run(
        "recipes/convert.py", "--src", str(tmp_path), "--dst", str(tmp_path / "x"), check=False
    )
    assert proc.returncode != 0 and "cannot tell what to convert" in proc.stderr
