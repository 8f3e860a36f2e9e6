"""Reproduce the paper's swap / road / lift comparison: train every method, evaluate
decentralized.

    uv run python recipes/reproduce.py --env swap                     # official demos, CPU preset
    uv run python recipes/reproduce.py --env swap --datasets official:swap,datasets/swap_expert
    uv run python recipes/reproduce.py --env road --steps 20000 --seeds 0,10,20
    uv run python recipes/reproduce.py --env swap --steps 50 --seeds 0 --n_episodes 5 \
        --width 32 --out outputs/smoke                                  # a smoke run
    uv run python recipes/reproduce.py --env lift --steps 50000      # the shipped lift demos

For each dataset and method (mimicd, vanilla, bc, magail, centralized) it trains with the
settings below, rolls the EMA policy out with the paper's start convention over ``--seeds`` x
``--n_episodes`` (perfect tracking, as the official evaluation), scores collisions, Fréchet-EMD
against the official expert set and the swap modes, and writes each run's evaluation into its
folder ``--out/<env>/<dataset>-<method>/`` (``table.md``, ``metrics.json``,
``trajectories.npz``, ``trajectories.png``), then the results page ``--results`` (default
``--out/<env>/results.md``) with the tables, the exact command, the seeds, model sizes, steps
and wall times.

Lift: trained on ``datasets/lift_expert`` (100 scripted demos) with every policy step 5 frames (0.25
s; ``MultiAgentPolicyConfig.frame_stride``), each arm observing the handles too, and evaluated by
``mimicd.lift_evaluation`` over ``--lift.placements`` held-out pot placements × ``--seeds`` (default
0,1,2) in parallel processes: the success table (lifts, overall, the side taken), per-episode
records and videos. Diffusion methods execute h = 10 of H = 25 (BC and MA-GAIL replan every step).

CPU preset: the paper's DiT at width 128 (depth 3, 4 heads; the paper uses 256), 8,000 steps of
batch 32 per agent with bf16 autocast; the paper trains 50 k (swap) and 250 k (road) steps.
Unlike the official code, the preset's diffusion plans are offsets from the current state
(``--plan_frame``), trained with noise on the observed states (``--state_noise``) and without
condition dropout; ``--plan_frame absolute --state_noise 0 --condition_dropout 0.2`` is the
official setting. Runs already trained in ``--out`` with the same settings are reused (delete
them to retrain); a run trained with other settings is an error.
"""

from __future__ import annotations

import dataclasses
import json
import shlex
import sys
import time
from pathlib import Path

from mimicd.config import (
    AgentObservationConfig,
    DiffusionLossConfig,
    DiTConfig,
    EnvRolloutConfig,
    EvaluateConfig,
    ExecutionConfig,
    MultiAgentDiffusionConfig,
    MultiAgentPolicyConfig,
    ReproduceConfig,
    TrainConfig,
    TrainRunConfig,
    parse_seeds,
)

# torch, lerobot and the environments are imported inside the functions that use them, so that
# --help and a bad flag answer at once.


def run_config(cfg: ReproduceConfig, dataset: str, method: str, out: Path) -> TrainRunConfig:
    """The training run of one method in the CPU preset."""
    lift = cfg.env == "lift"
    policy = MultiAgentPolicyConfig(
        method={"mimicd": "diffusion", "vanilla": "diffusion"}.get(method, method),
        frame_stride=5 if lift else 1,
        observation=AgentObservationConfig(
            other_states=method != "vanilla", environment_state=lift
        ),
        diffusion=MultiAgentDiffusionConfig(
            network=DiTConfig(width=cfg.width, obs_token_width=max(cfg.width // 2, 16)),
            plan_frame=cfg.plan_frame,
            loss=DiffusionLossConfig(
                state_noise=cfg.state_noise, condition_dropout=cfg.condition_dropout
            ),
            execution=ExecutionConfig(n_action_steps=10 if lift else 1),
        ),
    )
    train = TrainConfig(
        steps=cfg.steps,
        batch_size=cfg.batch_size,
        batching="independent",
        amp=cfg.amp,
        compile=cfg.compile,
        ema_decay=0.0 if method in ("bc", "magail") else 0.999,
        checkpoint_every=max(cfg.steps // 4, 1),
        log_every=max(cfg.steps // 40, 1),
        progress=cfg.progress,
        threads=cfg.threads,
        device="auto",
    )
    return TrainRunConfig(dataset=dataset, output_dir=str(out), policy=policy, train=train)


def train_or_reuse(rc: TrainRunConfig, out: Path) -> tuple[float, str]:
    """Train the run ``rc`` into ``out``, or reuse it when ``out`` holds it already (trained to
    the end; an interrupted one is continued); returns the training wall time (nan when
    reused) and what was done. A Ctrl-C (or SIGTERM) stops the recipe once the step in
    progress is saved: nothing half-trained is evaluated."""
    from mimicd.run import differing_settings, train
    from mimicd.sources import read_run, resolve_checkpoint

    if (out / "checkpoints").is_dir() and any((out / "checkpoints").iterdir()):
        if (section := differing_settings(out, rc, ("dataset", "policy", "train"))) is not None:
            raise ValueError(
                f"{out} holds a run trained with other {section} settings than this command's: "
                "delete it or choose another --out"
            )
        if read_run(resolve_checkpoint(out))[2].get("step", 0) >= rc.train.steps:
            return float("nan"), f"reusing {out}"
        rc = dataclasses.replace(rc, resume=True)
    t0 = time.time()
    trainer = train(rc)
    if trainer.stopped_by:
        print(
            f"stopped by {trainer.stopped_by}: {out} is saved at step {trainer.step}; the same "
            "command continues it, and evaluates once every run is trained",
            file=sys.stderr,
        )
        sys.exit(130 if trainer.stopped_by == "SIGINT" else 143)
    return time.time() - t0, ("continued" if rc.resume else "trained") + f" into {out}"


def main(cfg: ReproduceConfig) -> Path:
    import torch

    from mimicd.evaluation import evaluator, save_evaluation
    from mimicd.hardware import available_cores, describe
    from mimicd.navigation_evaluation import expert_set, reference_setting
    from mimicd.policy import load_policy

    t_all = time.time()
    torch.set_num_threads(cfg.threads or available_cores())
    print(describe())
    default = "datasets/lift_expert" if cfg.env == "lift" else f"official:{cfg.env}"
    datasets = (cfg.datasets or default).split(",")
    scorer = evaluator(cfg.env)
    reference, reference_name = "none", "none"
    if cfg.env != "lift":  # the lift is scored by success, not against an expert set
        _, reference_name = expert_set(cfg.reference, cfg.env, datasets)
        reference = reference_setting(reference_name)  # the same set for every run
    rollout_cfg = EnvRolloutConfig(
        n_episodes=cfg.n_episodes, amp=cfg.amp, compile=cfg.compile, progress=cfg.progress
    )
    results, facts = {}, []
    for dataset in datasets:
        tag = dataset.replace("official:", "official_").rstrip("/").split("/")[-1]
        for method in cfg.methods.split(","):
            out = cfg.out / cfg.env / f"{tag}-{method}"
            rc = run_config(cfg, dataset, method, out)
            train_s, done = train_or_reuse(rc, out)
            print(f"[{tag}/{method}] {done}")
            ema = rc.train.ema_decay > 0
            evaluate = EvaluateConfig(
                checkpoint=str(out),
                seeds=cfg.seeds,
                ema=ema,
                reference=reference,
                device="auto",
                rollout=rollout_cfg,
                lift=cfg.lift,
            )
            t1 = time.time()
            # the lift's videos and episodes go into the run's eval/, the planar scenes' files
            # beside the run
            where = out / "eval" if cfg.env == "lift" else out
            ev = scorer.evaluate(evaluate, out=where)
            ev.relabel(method)
            save_evaluation(where, ev, f"{method} ({tag})")
            eval_s = time.time() - t1
            name = f"{method} ({tag})"
            results[name] = ev.results[method]
            n_params = sum(p.numel() for p in load_policy(out, ema=ema)[0].parameters())
            facts.append((name, n_params, cfg.steps, train_s, eval_s))
            print(f"[{tag}/{method}] train {train_s:.0f} s, evaluate {eval_s:.0f} s; {out}")
            (cfg.out / cfg.env / "results.json").write_text(json.dumps(results, indent=2))
    path = cfg.results or cfg.out / cfg.env / "results.md"
    write_report(
        path, cfg, results, facts, parse_seeds(cfg.seeds), time.time() - t_all, reference_name
    )
    print(scorer.table(results))
    print(f"wrote {path} ({time.time() - t_all:.0f} s in all)")
    return path


def write_report(path: Path, cfg, results, facts, seeds, wall, reference_name) -> None:
    from mimicd.evaluation import evaluator
    from mimicd.hardware import describe, precision_name, resolve_amp, resolve_device

    command = "uv run python recipes/reproduce.py " + shlex.join(sys.argv[1:])
    device = describe(resolve_device("auto"))
    if cfg.env == "lift":
        lift = cfg.lift
        length = f"{lift.control_steps} control steps" if lift.control_steps else "a demo's length"
        evaluation = (
            f"Evaluation: {lift.placements} held-out pot placements (environment seeds "
            f"{lift.first_placement}…) × noise seeds {seeds}, {lift.workers} worker processes, "
            f"{length} an episode; success by mimicd.metrics.lift_success. Every policy step "
            "is 5 frames (0.25 s)."
        )
    else:
        evaluation = (
            f"Evaluation: the paper's start convention, perfect tracking, seeds {seeds}, "
            f"{cfg.n_episodes} episodes each; EMD against {reference_name}."
        )
    h = 10 if cfg.env == "lift" else 1
    lines = [
        f"# Reproduction: {cfg.env}",
        "",
        f"Command: `{command}`",
        "",
        f"Device: {device}. {evaluation} Total wall time: {wall / 60:.1f} min.",
        "",
        f"Diffusion methods: DiT width {cfg.width}, depth 3, 4 heads, H = 25, h = {h}, N = 10 "
        f"Euler steps, plan frame {cfg.plan_frame}, state noise {cfg.state_noise}, condition "
        f"dropout {cfg.condition_dropout}, {cfg.steps} steps of batch {cfg.batch_size} per agent, "
        f"precision {precision_name(resolve_amp(cfg.amp, resolve_device('auto')))} "
        f"(amp {cfg.amp}).",
        "",
        "| run | parameters | steps | train | evaluate |",
        "|---|---|---|---|---|",
    ]
    for name, n, steps, tr, ev in facts:
        lines.append(f"| {name} | {n / 1e6:.2f} M | {steps} | {tr:.0f} s | {ev:.0f} s |")
    lines += ["", evaluator(cfg.env).table(results)]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines))


if __name__ == "__main__":
    from _cli import run  # recipes/_cli.py: one error line, exit status 2

    run(main, ReproduceConfig)
