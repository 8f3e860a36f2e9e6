"""How long each recipe takes to answer ``--help``, and how many lines it prints on stderr.

    uv run python -m benchmarks.startup            # every recipe, median of 3 runs each
    uv run python -m benchmarks.startup --repeats 5 --recipes evaluate,train

Each run is a fresh interpreter (``python recipes/<name>.py --help``), as a user starts it; the
time is the wall time of the whole process. Target: <= 3 s on 2 cores. The stderr lines are
what a user sees besides the help text (library warnings and tracebacks).
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path

RECIPES = Path(__file__).resolve().parents[1] / "recipes"


def time_help(recipe: Path, repeats: int) -> tuple[float, int]:
    """Median wall seconds of ``recipe --help`` over ``repeats`` runs, and its stderr lines."""
    seconds, lines = [], 0
    for _ in range(repeats):
        t0 = time.perf_counter()
        proc = subprocess.run(
            [sys.executable, str(recipe), "--help"],
            cwd=RECIPES.parent,
            capture_output=True,
            text=True,
        )
        seconds.append(time.perf_counter() - t0)
        if proc.returncode != 0:
            raise RuntimeError(f"{recipe.name} --help failed:\n{proc.stderr}")
        lines = len(proc.stderr.splitlines())
    return statistics.median(seconds), lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--recipes", default="", help="comma-separated names (default: all)")
    args = parser.parse_args()
    names = [n for n in args.recipes.split(",") if n] or sorted(
        p.stem for p in RECIPES.glob("*.py") if not p.stem.startswith("_")
    )
    from benchmarks.common import header

    header()
    print("| recipe | --help (s, median) | stderr lines |\n|---|---|---|")
    for name in names:
        s, lines = time_help(RECIPES / f"{name}.py", args.repeats)
        print(f"| {name} | {s:.2f} | {lines} |", flush=True)


if __name__ == "__main__":
    main()
