"""The console commands (``mimicd-train``, ``mimicd-eval``, ...): each runs its recipe, from
any folder, with the recipe's flags."""

from __future__ import annotations

import shutil
import subprocess
import sys
import tomllib
from importlib.metadata import entry_points
from pathlib import Path

import pytest
from conftest import REPO

from mimicd import cli


def test_every_command_is_installed_and_names_an_existing_recipe():
    declared = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["scripts"]
    installed = {e.name: e.value for e in entry_points(group="console_scripts")}
    assert {f"mimicd-{name}" for name in cli.RECIPES} == set(declared)
    for command, target in declared.items():
        assert installed.get(command) == target  # the environment has what pyproject declares
        function = getattr(cli, target.partition(":")[2])
        assert function.__doc__.endswith(cli.RECIPES[command.removeprefix("mimicd-")])
        assert (cli.recipes_dir() / cli.RECIPES[command.removeprefix("mimicd-")]).is_file()


def _command(name: str) -> str:
    found = shutil.which(name, path=str(Path(sys.executable).parent))
    if found is None:
        pytest.fail(f"{name} is not installed beside {sys.executable}: uv sync")
    return found


def test_a_command_runs_its_recipe_outside_the_repository(tmp_path):
    help_ = subprocess.run(
        [_command("mimicd-export"), "--help"], cwd=tmp_path, capture_output=True, text=True
    )
    assert help_.returncode == 0 and "--lerobot" in help_.stdout
    assert help_.stdout.startswith("usage: mimicd-export "), help_.stdout[:80]
    bad = subprocess.run(
        [_command("mimicd-export"), "--run", "x", "--agent", "agent_0"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
    )
    assert bad.returncode == 2  # the recipe's own one-line error
    assert (
        bad.stderr.strip()
        == "error: --agent and --lerobot go together: the agent and its LeRobot folder"
    )


def test_a_preset_name_is_found_among_the_shipped_presets(tmp_path):
    configs = cli.recipes_dir() / "configs"
    fast = str(configs / "swap_mimicd_fast.yaml")
    assert cli.preset_args(["--config_path", "swap_mimicd_fast"], configs)[1] == fast
    assert cli.preset_args(["--config_path=swap_mimicd_fast.yaml"], configs) == [
        f"--config_path={fast}"
    ]
    mine = tmp_path / "swap_mimicd_fast.yaml"  # a file of the user's own wins over a preset
    mine.write_text("{}")
    assert cli.preset_args([f"--config_path={mine}"], configs) == [f"--config_path={mine}"]
    assert cli.preset_args(["--config_path", "no_such_preset"], configs)[1] == "no_such_preset"
