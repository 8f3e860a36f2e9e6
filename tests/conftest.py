"""Shared fixtures: tiny synthetic datasets and the official reference data (when present)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("WANDB_MODE", "disabled")


def _pin_to_own_cores() -> None:
    """Under pytest-xdist (``-n``), each test process gets its own share of the cores, and the
    processes its tests start inherit it. Two processes' torch thread pools on the same two
    cores would slow each other several-fold; each on its own core, they do not."""
    worker, count = (
        os.environ.get("PYTEST_XDIST_WORKER"),
        os.environ.get("PYTEST_XDIST_WORKER_COUNT"),
    )
    if not worker or not count or not hasattr(os, "sched_setaffinity"):
        return
    cores, n = sorted(os.sched_getaffinity(0)), int(count)
    if 1 < n <= len(cores):
        os.sched_setaffinity(0, cores[int(worker.removeprefix("gw")) :: n])


_pin_to_own_cores()  # before torch is imported: its thread pool is sized to these cores

# imported once the cores are pinned (numpy's and torch's thread pools are sized at import)
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from mimicd.config import DiTConfig  # noqa: E402
from mimicd.data import AgentSpec, DatasetSpec, MultiAgentDatasetWriter, Obstacle, Scene  # noqa: E402
from mimicd.reference import ENV_VAR, reference_dir  # noqa: E402

XY = ("x", "y")
REPO = Path(__file__).resolve().parents[1]
# the tiny denoiser of the unit tests (seconds of CPU, not what any preset trains)
TINY = DiTConfig(width=32, depth=1, heads=2, obs_token_width=16)


def _missing_renderer() -> str | None:
    from mimicd.envs.gl import missing_renderer

    return missing_renderer()


# What some tests need beyond Python and uv (``.ci/run`` installs all of it): without it they
# skip, naming what to install. MUJOCO_GL=disable simulates a machine without a renderer.
needs_renderer = pytest.mark.skipif(
    _missing_renderer() is not None, reason=f"MuJoCo offscreen rendering: {_missing_renderer()}"
)
needs_x = pytest.mark.skipif(
    shutil.which("Xvfb") is None or shutil.which("xdotool") is None,
    reason="a virtual X server and key presses: apt-get install xvfb xdotool",
)


def run_recipe(*args, check: bool = True, timeout: int = 600) -> subprocess.CompletedProcess:
    """Run ``python <recipe> <args>`` from the repository root, as the README shows it."""
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    proc = subprocess.run(
        [sys.executable, *map(str, args)],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    if check and proc.returncode != 0:
        raise AssertionError(f"{args} failed:\n{proc.stdout}\n{proc.stderr}")
    return proc


def cli(path: str, *args, capsys=None) -> tuple[int, str, str]:
    """Run a recipe as its command line does (``python <path> <args>``: its ``__main__`` block,
    the draccus parse, the one-line errors and exit statuses), in this process: no interpreter
    start and imports to pay again. Returns (exit status, stdout, stderr); ``capsys`` (the
    test's fixture) captures the output, without it the output is not captured."""
    import runpy

    argv, path_before, cwd = sys.argv, list(sys.path), os.getcwd()
    os.chdir(REPO)  # the README runs the recipes from the repository root
    sys.argv = [str(REPO / path), *map(str, args)]
    sys.path.insert(0, str(REPO / "recipes"))  # as python puts the script's folder first
    code = 0
    try:
        runpy.run_path(str(REPO / path), run_name="__main__")
    except SystemExit as e:
        code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
    finally:
        sys.argv, sys.path[:] = argv, path_before
        os.chdir(cwd)
    out, err = capsys.readouterr() if capsys is not None else ("", "")
    return code, out, err


def recipe(path: str) -> dict:
    """A recipe's functions, loaded in process (its ``__main__`` block does not run)."""
    import runpy

    return runpy.run_path(str(REPO / path))


def make_spec(
    n_agents: int = 2, goal: bool = True, env_state: bool = False, hetero: bool = False
) -> DatasetSpec:
    agents = []
    for k in range(n_agents):
        action = ("x", "y", "z") if hetero and k == n_agents - 1 else XY
        agents.append(AgentSpec(f"agent_{k}", XY, action, XY if goal else None))
    return DatasetSpec(
        agents=tuple(agents),
        fps=10,
        environment_state_names=("a", "b", "c") if env_state else None,
        scene=Scene("toy", (Obstacle(1.0, 0.0, 0.5),)),
    )


def random_episode(spec: DatasetSpec, length: int, rng: np.random.Generator) -> dict:
    def arr(d):
        return rng.standard_normal((length, d)).astype(np.float32)

    ep = {
        "state": {a.name: arr(len(a.state_names)) for a in spec.agents},
        "action": {a.name: arr(len(a.action_names)) for a in spec.agents},
        "goal": {a.name: arr(len(a.goal_names)) for a in spec.agents} if spec.has_goal else None,
        "environment_state": arr(len(spec.environment_state_names))
        if spec.environment_state_names
        else None,
    }
    return ep


def write_dataset(
    root: Path, spec: DatasetSpec, lengths, seed: int = 0, tasks=("t0", "t1")
) -> list[dict]:
    """Write episodes of the given lengths (tasks alternate); return the episodes written."""
    rng = np.random.default_rng(seed)
    episodes = []
    with MultiAgentDatasetWriter.create(root, spec, tasks=list(tasks)) as w:
        for i, n in enumerate(lengths):
            ep = random_episode(spec, n, rng)
            ep["task"] = tasks[i % len(tasks)]
            w.add_episode(
                ep["state"],
                ep["action"],
                task=ep["task"],
                goal=ep["goal"],
                environment_state=ep["environment_state"],
            )
            episodes.append(ep)
    return episodes


def unseal(root: Path) -> Path:
    """Drop the checksums of a written dataset, as if another LeRobot tool had written it: only
    the reader's structural checks then stand between an edited file and the data."""
    from mimicd.data.integrity import CHECKSUMS_PATH

    (root / CHECKSUMS_PATH).unlink()
    return root


@pytest.fixture(scope="session")
def trained(tmp_path_factory):
    """A tiny diffusion run (4 steps, checkpoints at 2 and 4): its TrainRunConfig."""
    from mimicd import run
    from mimicd.config import (
        DiTConfig,
        MultiAgentDiffusionConfig,
        MultiAgentPolicyConfig,
        TrainConfig,
        TrainRunConfig,
    )

    root = tmp_path_factory.mktemp("trained")
    write_dataset(root / "ds", make_spec(2), [20, 25])
    cfg = TrainRunConfig(
        dataset=str(root / "ds"),
        output_dir=str(root / "run"),
        policy=MultiAgentPolicyConfig(
            diffusion=MultiAgentDiffusionConfig(
                horizon=6, network=DiTConfig(width=16, depth=1, heads=2, obs_token_width=8)
            )
        ),
        train=TrainConfig(steps=4, batch_size=4, checkpoint_every=2, log_every=2, progress=False),
    )
    run.train(cfg, echo=lambda _: None)
    return cfg


@pytest.fixture(scope="session")
def reference() -> Path:
    path = reference_dir()
    if path is None:
        pytest.skip(f"official MIMIC-D reference data not found (set {ENV_VAR})")
    return path


@pytest.fixture(scope="session")
def official_swap(reference, tmp_path_factory) -> Path:
    from mimicd.data import import_official

    return import_official("swap", reference / "swap", tmp_path_factory.mktemp("official") / "swap")
