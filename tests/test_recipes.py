"""Subprocess smoke tests of the data recipes, run exactly as the README shows them."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from mimicd.data import load

REPO = Path(__file__).resolve().parents[1]


def run(*args, check=True):
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    proc = subprocess.run(
        [sys.executable, *args], cwd=REPO, env=env, capture_output=True, text=True, timeout=600
    )
    if check and proc.returncode != 0:
        raise AssertionError(f"{args} failed:\n{proc.stdout}\n{proc.stderr}")
    return proc


@pytest.mark.parametrize("recipe", ["recipes/convert.py", "recipes/inspect_dataset.py"])
def test_help(recipe):
    out = run(recipe, "--help").stdout
    assert "usage" in out.lower() and "--dst" in out if "convert" in recipe else "--plot" in out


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
