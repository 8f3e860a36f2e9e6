"""Reproduce the paper's swap / road comparison: train every method, evaluate decentralized.

    uv run python recipes/reproduce.py --env swap                     # official demos, CPU preset
    uv run python recipes/reproduce.py --env swap --datasets official:swap,datasets/swap_expert
    uv run python recipes/reproduce.py --env road --steps 20000 --seeds 0,10,20
    uv run python recipes/reproduce.py --env swap --steps 50 --seeds 0 --n_episodes 5 \
        --width 32 --results outputs/smoke.md                           # a smoke run

For each dataset and method (MIMIC-D, Vanilla, MLP BC, MA-GAIL, centralized) it trains with the
settings below, rolls the EMA policy out with the paper's start convention over ``--seeds`` x
``--n_episodes`` (perfect tracking, as the official evaluation), scores collisions, Fréchet-EMD
against the official expert set and the swap modes, plots each run's first seed
(``--out/<env>/<run>/trajectories.png``), and writes ``--results`` (default
``benchmarks/results/<env>.md``) with the tables, the exact command, the seeds, model sizes,
steps and wall times. CPU preset: the paper's DiT at width 128 (depth 3, 4 heads; the paper uses
256), 8,000 steps of batch 32 per agent with bf16 autocast; the paper trains 50 k (swap) and 250 k
(road) steps. Unlike the official code, the preset's diffusion plans are offsets from the current
state (``--plan_frame``), trained with noise on the observed states (``--state_noise``) and
without condition dropout; ``--plan_frame absolute --state_noise 0 --condition_dropout 0.2`` is
the official setting (``benchmarks/results/swap.md`` compares both). Runs already trained in
``--out`` with the same settings are reused (delete them to retrain); a run trained with other
settings is an error.
"""

from __future__ import annotations

import json
import shlex
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import draccus
import torch

from mimicd.checkpoint import load_policy
from mimicd.config import (
    DenoiserConfig,
    DiffusionConfig,
    ObservationConfig,
    PolicyConfig,
    TrainConfig,
    TrainRunConfig,
)
from mimicd.data import DatasetError, resolve_dataset
from mimicd.envs.render import render_overlay
from mimicd.envs.tasks import task_config
from mimicd.evaluation import dataset_reference, official_reference, score, table
from mimicd.pipeline import differing_settings, train_run
from mimicd.reference import reference_dir, require_reference_dir
from mimicd.rollout import RolloutConfig, rollout, save_trajectories
from mimicd.trainer import resolve_device

METHODS = ("mimicd", "vanilla", "bc", "magail", "centralized")
STATE_NOISE = {"swap": 0.05, "road": 0.007}  # the CPU preset's --state_noise per scene


@dataclass
class ReproduceConfig:
    env: str = "swap"  # swap | road
    datasets: str | None = None  # comma-separated; default official:<env>
    methods: str = ",".join(METHODS)
    steps: int = 8000  # training steps per method
    width: int = 128  # DiT width of the diffusion methods (paper: 256)
    batch_size: int = 32
    amp: str = "bf16"  # training and planning precision: bf16 | none
    # diffusion plans: offsets from the current state, normalised per step (official: absolute)
    plan_frame: str = "relative"
    # training noise on the observed states, in state units (official: 0); default about a
    # fifth of the scene's mean demonstrated step: swap 0.05 (step 0.23), road 0.007 (0.034)
    state_noise: float | None = None
    condition_dropout: float = 0.0  # (official: 0.2, although it samples without guidance)
    seeds: str = "0,10,20,30,40,50,60,70,80,90"  # evaluation seeds (the paper's stored seeds)
    n_episodes: int = 100
    out: Path = Path("outputs/reproduce")
    results: Path | None = None  # default benchmarks/results/<env>.md
    threads: int = 2
    # expert set for EMD: auto (official when $MIMICD_REFERENCE is found, else the first
    # dataset), official, or a dataset folder
    reference: str = "auto"

    def __post_init__(self):
        if self.env not in ("swap", "road"):
            raise ValueError(f"--env must be swap or road, got {self.env!r}")
        if self.state_noise is None:
            self.state_noise = STATE_NOISE[self.env]
        if self.state_noise < 0:
            raise ValueError(f"--state_noise must be >= 0, got {self.state_noise}")
        bad = set(self.methods.split(",")) - set(METHODS)
        if bad:
            raise ValueError(f"--methods: unknown {sorted(bad)}; choose from {METHODS}")


def expert_set(cfg: ReproduceConfig, datasets: list[str]):
    if cfg.reference == "official" or (cfg.reference == "auto" and reference_dir() is not None):
        return official_reference(cfg.env, require_reference_dir()), "the official expert set"
    folder = datasets[0] if cfg.reference == "auto" else cfg.reference
    return dataset_reference(resolve_dataset(folder)), f"{folder} (100 episodes, RandomState(0))"


def run_config(cfg: ReproduceConfig, dataset: str, method: str, out: Path) -> TrainRunConfig:
    denoiser = DenoiserConfig(width=cfg.width, obs_token_width=max(cfg.width // 2, 16))
    policy = PolicyConfig(
        method={"mimicd": "diffusion", "vanilla": "diffusion"}.get(method, method),
        observation=ObservationConfig(other_states=method != "vanilla"),
        diffusion=DiffusionConfig(
            denoiser=denoiser,
            plan_frame=cfg.plan_frame,
            state_noise=cfg.state_noise,
            condition_dropout=cfg.condition_dropout,
        ),
    )
    train = TrainConfig(
        steps=cfg.steps,
        batch_size=cfg.batch_size,
        batching="independent",
        amp=cfg.amp,
        ema_decay=0.0 if method in ("bc", "magail") else 0.999,
        checkpoint_every=max(cfg.steps // 4, 1),
        log_every=max(cfg.steps // 40, 1),
        progress=False,
        num_threads=cfg.threads,
        device="auto",
    )
    return TrainRunConfig(dataset=dataset, output_dir=str(out), policy=policy, train=train)


def check_reusable(out: Path, rc: TrainRunConfig) -> None:
    """A run found in ``--out`` is reused only when it was trained with these settings."""
    section = differing_settings(out, rc, ("dataset", "policy", "train"))
    if section is not None:
        raise ValueError(
            f"{out} holds a run trained with other {section} settings than this command's: "
            "delete it or choose another --out"
        )


def main(cfg: ReproduceConfig) -> Path:
    t_all = time.time()
    torch.set_num_threads(cfg.threads)
    datasets = (cfg.datasets or f"official:{cfg.env}").split(",")
    seeds = [int(s) for s in cfg.seeds.split(",")]
    reference, reference_name = expert_set(cfg, datasets)
    results, facts = {}, []
    for dataset in datasets:
        tag = dataset.replace("official:", "official_").rstrip("/").split("/")[-1]
        for method in cfg.methods.split(","):
            out = cfg.out / cfg.env / f"{tag}-{method}"
            rc = run_config(cfg, dataset, method, out)
            done = (out / "checkpoints").is_dir() and any((out / "checkpoints").iterdir())
            if done:
                check_reusable(out, rc)
            t0 = time.time()
            if not done:
                prefix = f"[{tag}/{method}]"
                _, record = train_run(rc, echo=lambda m, p=prefix: print(p, m))
                train_s, n_params = record["wall_s"], record["parameters"]
            else:
                print(f"[{tag}/{method}] reusing {out}")
                train_s, n_params = float("nan"), None
            device = resolve_device("auto")
            policy, _ = load_policy(out, ema=rc.train.ema_decay > 0, device=device)
            n_params = n_params or sum(p.numel() for p in policy.parameters())
            t1, scores, arrays = time.time(), [], {}
            for s in seeds:
                roll = rollout(
                    policy,
                    RolloutConfig(
                        env=cfg.env, n_episodes=cfg.n_episodes, seed=s, amp=cfg.amp, progress=False
                    ),
                )
                arrays[f"{method}_seed{s}"] = roll["trajs"]
                scores.append(score(roll["trajs"], cfg.env, reference) | {"seed": s})
            save_trajectories(out / "trajectories.npz", arrays)
            first = next(iter(arrays))
            render_overlay(
                arrays[first],
                task_config(cfg.env).scene,
                out / "trajectories.png",
                title=f"{method} ({tag}), {first}",
            )
            eval_s = time.time() - t1
            name = f"{method} ({tag})"
            results[name] = scores
            facts.append((name, n_params, cfg.steps, train_s, eval_s, time.time() - t0))
            print(
                f"[{tag}/{method}] train {train_s:.0f} s, eval {eval_s:.0f} s; plot "
                f"{out / 'trajectories.png'}"
            )
            (cfg.out / cfg.env / "results.json").write_text(json.dumps(results, indent=2))
    path = cfg.results or Path(f"benchmarks/results/{cfg.env}.md")
    write_report(path, cfg, results, facts, seeds, time.time() - t_all, reference_name)
    print(table(results, cfg.env))
    print(f"wrote {path} ({time.time() - t_all:.0f} s in all)")
    return path


def write_report(path: Path, cfg, results, facts, seeds, wall, reference_name) -> None:
    command = "uv run python recipes/reproduce.py " + shlex.join(sys.argv[1:])
    device = "CUDA" if torch.cuda.is_available() else f"CPU ({cfg.threads} threads)"
    lines = [
        f"# Reproduction: {cfg.env}",
        "",
        f"Command: `{command}`",
        "",
        f"Device: {device}. Evaluation: the paper's start convention, perfect tracking, "
        f"seeds {seeds}, {cfg.n_episodes} episodes each; EMD against {reference_name}. "
        "Total wall time: "
        f"{wall / 60:.1f} min.",
        "",
        f"Diffusion methods: DiT width {cfg.width}, depth 3, 4 heads, H = 25, h = 1, N = 10 Euler "
        f"steps, plan frame {cfg.plan_frame}, state noise {cfg.state_noise}, condition dropout "
        f"{cfg.condition_dropout}, {cfg.steps} steps of batch {cfg.batch_size} per agent, "
        f"precision {cfg.amp}.",
        "",
        "| run | parameters | steps | train | evaluate | total |",
        "|---|---|---|---|---|---|",
    ]
    for name, n, steps, tr, ev, tot in facts:
        lines.append(
            f"| {name} | {n / 1e6:.2f} M | {steps} | {tr:.0f} s | {ev:.0f} s | {tot:.0f} s |"
        )
    lines += ["", table(results, cfg.env)]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines))


if __name__ == "__main__":
    try:
        main(draccus.parse(ReproduceConfig))
    except (DatasetError, FileNotFoundError, ValueError) as e:
        sys.exit(f"error: {e}")
