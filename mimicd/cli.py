"""The console commands, like LeRobot's: ``mimicd-train``, ``mimicd-eval``, ``mimicd-collect``...

Each command runs its recipe script (``recipes/<name>.py``, the readable top-level scripts), with
the same flags and ``--help``: ``mimicd-train --config_path swap_mimicd`` is ``uv run python
recipes/train.py --config_path recipes/configs/swap_mimicd.yaml``. The scripts and presets ship
inside the wheel (``mimicd/recipes``), so the commands work after ``pip install`` anywhere; in
a source checkout they run the checkout's ``recipes/``. A ``--config_path`` that names no file
but a shipped preset (``swap_mimicd``, ``swap_mimicd.yaml``) runs that preset.
"""

from __future__ import annotations

import runpy
import sys
from pathlib import Path

# command (mimicd-<name>) -> its recipe script
RECIPES = {
    "collect": "collect.py",
    "convert": "convert.py",
    "diagnose": "diagnose.py",
    "eval": "evaluate.py",
    "export": "export.py",
    "inspect": "inspect_dataset.py",
    "merge": "merge.py",
    "pull": "pull.py",
    "push": "push.py",
    "replay": "replay.py",
    "reproduce": "reproduce.py",
    "teleop": "teleop.py",
    "train": "train.py",
}


def recipes_dir() -> Path:
    """The recipe scripts: the wheel's ``mimicd/recipes``, else a source checkout's
    ``recipes/`` beside the package."""
    here = Path(__file__).resolve().parent
    for folder in (here / "recipes", here.parent / "recipes"):
        if (folder / "_cli.py").is_file():
            return folder
    raise FileNotFoundError(f"no recipes beside {here}: reinstall mimicd")


def preset_args(argv: list[str], configs: Path) -> list[str]:
    """``argv`` with a ``--config_path`` that names no file but a shipped preset replaced by
    that preset's path (``swap_mimicd`` or ``swap_mimicd.yaml`` -> ``configs/swap_mimicd.yaml``)."""
    out = list(argv)
    for k, arg in enumerate(out):
        flag, eq, value = arg.partition("=")
        if flag != "--config_path":
            continue
        if not eq and k + 1 < len(out):
            k, value = k + 1, out[k + 1]
        preset = configs / Path(value).name
        preset = preset if preset.suffix == ".yaml" else preset.with_suffix(".yaml")
        if value and not Path(value).exists() and preset.is_file():
            out[k] = f"--config_path={preset}" if eq else str(preset)
    return out


PROG: str | None = None  # the console command this process runs (None: a recipe script)


def run(name: str, argv: list[str] | None = None) -> None:
    """Run the recipe of command ``name`` as ``python recipes/<script> ARGS`` would."""
    folder = recipes_dir()
    script = folder / RECIPES[name]
    args = preset_args(sys.argv[1:] if argv is None else argv, folder / "configs")
    global PROG
    PROG = sys.argv[0] = f"mimicd-{name}"  # recipes/_cli.py names the command in --help
    sys.argv[1:] = args
    sys.path.insert(0, str(folder))  # the recipes import their shared _cli module
    runpy.run_path(str(script), run_name="__main__")


def _command(name: str):
    def main() -> None:
        run(name)

    main.__name__ = main.__qualname__ = name
    main.__doc__ = f"mimicd-{name}: runs recipes/{RECIPES[name]}"
    return main


collect, convert, diagnose = _command("collect"), _command("convert"), _command("diagnose")
eval_, export, inspect = _command("eval"), _command("export"), _command("inspect")
merge, pull, push = _command("merge"), _command("pull"), _command("push")
replay, reproduce = _command("replay"), _command("reproduce")
teleop, train = _command("teleop"), _command("train")
