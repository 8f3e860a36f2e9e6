"""Evaluate decentralized policies, or score trajectories produced elsewhere, the paper's way.

    # a trained run: roll it out decentralized over seeds x episodes, then score
    uv run python recipes/evaluate.py --checkpoint outputs/train/swap_mimicd --seeds 0,10,20
    # stored rollouts (e.g. the official ones): every <method>_seed<s> array of the file
    uv run python recipes/evaluate.py --env swap \
        --trajectories $MIMICD_REFERENCE/swap_sampled.npz --methods ours,vanillaCTDE,bc,magail

Writes ``--out`` (default ``outputs/eval/<name>``): ``metrics.json`` (every number, per seed),
``table.md`` (collisions: agent / obstacle / total; collisions per threshold; Fréchet-EMD per
agent; swap mode histogram; episodes in which an agent left the scene, and where there are
any the EMD without them; mean ± std over seeds), ``trajectories.png`` and, for
``--checkpoint``, ``trajectories.npz`` in the reference layout ``(episodes, agents, T, 2)``.
``--reference`` picks the expert set for EMD: ``official`` (the reference README's deterministic
sets) or a dataset folder.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import draccus
import numpy as np
import torch

from mimicd.checkpoint import EXECUTION_SETTINGS, CheckpointError, load_policy
from mimicd.data import DatasetError
from mimicd.envs.render import render_overlay
from mimicd.envs.tasks import task_config
from mimicd.evaluation import dataset_reference, load_arrays, official_reference, score, table
from mimicd.reference import require_reference_dir
from mimicd.rollout import RolloutConfig, rollout, save_trajectories


@dataclass
class EvaluateConfig:
    checkpoint: str | None = None  # a run folder or checkpoint file to roll out
    trajectories: str | None = None  # or a .npz of (episodes, agents, T, 2) arrays to score
    env: str | None = None  # swap | road (default: the checkpoint's dataset scene)
    methods: str | None = None  # comma-separated method prefixes of --trajectories arrays
    seeds: str | None = None  # comma-separated seeds: rollouts (default 0), or arrays to keep
    n_episodes: int = 100  # episodes per seed
    convention: str = "paper"  # start convention of the rollouts: paper | data
    tracking: str = "perfect"  # perfect (the official evaluation) | env (speed-limited)
    amp: str = "none"  # none | bf16 (planning in bf16 autocast)
    compile: bool = False  # plan through torch.compile-d denoisers (compiles once, seconds)
    ema: bool = True  # evaluate the EMA weights
    threads: int | None = None  # torch CPU threads (default: torch's, one per core)
    # Diffusion execution settings, each None = as trained (see DiffusionConfig):
    n_action_steps: int | None = None  # h, plan steps executed before replanning
    num_inference_steps: int | None = None  # N, sampler steps
    sampler: str | None = None  # euler | heun
    warm_start_sigma: float | None = None  # start each plan from the agent's previous one
    noise_persistence: float | None = None  # ρ: correlate each agent's sampler noise across replans
    plan_bound: float | None = None  # clamp plans to the demonstrated range ± this × its span
    reference: str = "official"  # expert set for EMD: official | a dataset folder | none
    out: str | None = None  # output folder (default outputs/eval/<name>)

    def __post_init__(self):
        if (self.checkpoint is None) == (self.trajectories is None):
            raise ValueError("give exactly one of --checkpoint and --trajectories")
        if self.threads is not None and self.threads < 1:
            raise ValueError(f"--threads must be >= 1, got {self.threads}")
        if self.trajectories is not None and self.env not in ("swap", "road"):
            raise ValueError("--trajectories needs --env swap or --env road")


def expert_set(cfg: EvaluateConfig, env: str):
    if cfg.reference == "none":
        return None
    if cfg.reference == "official":
        return official_reference(env, require_reference_dir())
    return dataset_reference(cfg.reference)


def main(cfg: EvaluateConfig) -> Path:
    t0 = time.time()
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    runs: dict[str, list[tuple[int, np.ndarray]]] = {}
    if cfg.checkpoint:
        policy, run = load_policy(cfg.checkpoint, ema=cfg.ema, execution=execution(cfg))
        env = cfg.env or policy_env(run)
        name = f"{Path(cfg.checkpoint).name}"
        for s in (int(x) for x in (cfg.seeds or "0").split(",")):
            rc = RolloutConfig(
                env=env,
                convention=cfg.convention,
                n_episodes=cfg.n_episodes,
                seed=s,
                tracking=cfg.tracking,
                amp=cfg.amp,
                compile=cfg.compile,
            )
            res = rollout(policy, rc)
            print(f"seed {s}: {cfg.n_episodes} episodes in {float(res['seconds']):.1f} s")
            runs.setdefault(run.policy.method, []).append((s, res["trajs"]))
    else:
        env = cfg.env
        name = Path(cfg.trajectories).stem
        runs = load_arrays(cfg.trajectories, cfg.methods, cfg.seeds)
    out = Path(cfg.out or f"outputs/eval/{name}")
    out.mkdir(parents=True, exist_ok=True)
    reference = expert_set(cfg, env)
    results = {m: [score(t, env, reference) | {"seed": s} for s, t in v] for m, v in runs.items()}
    record = {"env": env, "results": results}
    if cfg.checkpoint:
        record["execution"] = execution(cfg)
    (out / "metrics.json").write_text(json.dumps(record, indent=2))
    text = table(results, env)
    (out / "table.md").write_text(text)
    if cfg.checkpoint:
        save_trajectories(
            out / "trajectories.npz", {f"{m}_seed{s}": t for m, v in runs.items() for s, t in v}
        )
    first_method, first = next(iter(runs.items()))
    scene = task_config(env).scene
    title = f"{first_method} seed {first[0][0]}"
    render_overlay(first[0][1], scene, out / "trajectories.png", title)
    print(text)
    for m, rs in results.items():
        if away := sum(r["left_scene"] for r in rs):
            episodes = sum(r["episodes"] for r in rs)
            print(
                f"warning: {m}: in {away} of {episodes} episodes an agent left the scene; "
                "their paths dominate the Fréchet-EMD (the table also gives it without them)",
                file=sys.stderr,
            )
    print(f"wrote {out} in {time.time() - t0:.1f} s")
    return out


def execution(cfg: EvaluateConfig) -> dict:
    """The execution settings given on the command line."""
    return {k: v for k in EXECUTION_SETTINGS if (v := getattr(cfg, k, None)) is not None}


def policy_env(run) -> str:
    from mimicd.data import read_info, resolve_dataset

    scene_env = read_info(resolve_dataset(run.dataset)).spec.scene.env
    if scene_env not in ("swap", "road"):
        raise ValueError(f"cannot tell the environment of {run.dataset}: pass --env swap|road")
    return scene_env


if __name__ == "__main__":
    try:
        main(draccus.parse(EvaluateConfig))
    except (DatasetError, CheckpointError, FileNotFoundError, ValueError) as e:
        sys.exit(f"error: {e}")
