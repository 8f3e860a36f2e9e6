"""Reproduce the paper's swap / road / lift comparison: train every method, evaluate
decentralized.

    uv run python recipes/reproduce.py --env swap                     # official demos, CPU preset
    uv run python recipes/reproduce.py --env swap --datasets official:swap,datasets/swap_expert
    uv run python recipes/reproduce.py --env road --overrides "--train.steps 20000" \
        --seeds 0,10,20
    uv run python recipes/reproduce.py --env swap --seeds 0 --n_episodes 5 --out outputs/smoke \
        --overrides "--train.steps 50 --policy.diffusion.network.width 32"   # a smoke run
    uv run python recipes/reproduce.py --env lift --overrides "--train.steps 50000"  # lift demos
    # the paper's recipe for every method instead of the CPU preset
    uv run python recipes/reproduce.py --env swap --preset swap_mimicd_paper

Every method trains from one preset (``--preset``, default
``recipes/configs/<env>_mimicd_cpu.yaml``, the CPU preset) with its own lines on top
(:data:`METHOD_FLAGS`: the method, what it observes, its EMA) and ``--overrides`` on top of
those. Each run's EMA policy (the weights for BC and
MA-GAIL) is rolled out with the paper's start convention over ``--seeds`` x ``--n_episodes``
(perfect tracking, as the official evaluation), scored for collisions, Fréchet-EMD against the
official expert set and the swap modes, and its evaluation written into its folder
``--out/<env>/<dataset>-<method>/`` (``table.md``, ``metrics.json``, ``trajectories.npz``,
``trajectories.png``); then the results page ``--results`` (default ``--out/<env>/results.md``)
with the tables, the exact command, the seeds, model sizes, steps and wall times.

Lift: the preset trains on ``datasets/lift_expert`` (100 scripted demos) with every policy step
5 frames (0.25 s; ``MultiAgentPolicyConfig.frame_stride``), each arm observing the handles too,
and evaluates by ``mimicd.lift_evaluation`` over ``--lift.placements`` held-out pot placements
× ``--seeds`` (default 0,1,2) in parallel processes: the success table (lifts, overall, the side
taken), per-episode records and videos. Diffusion methods execute h = 10 of H = 25 (BC and
MA-GAIL replan every step).

CPU preset: the paper's DiT at width 128 (depth 3, 4 heads; the paper uses 256), 8,000 steps of
batch 32 per agent; the paper trains 50 k (swap) and 250 k (road) steps. Unlike the official
code, its diffusion plans are offsets from the current state, trained with noise on the
observed states and without condition dropout; ``--overrides "--policy.diffusion.plan_frame
absolute --policy.diffusion.loss.state_noise 0 --policy.diffusion.loss.condition_dropout 0.2"``
is the official setting. Runs already trained in ``--out`` with the same settings are reused
(delete them to retrain); a run trained with other settings is an error.
"""

from __future__ import annotations

import dataclasses
import json
import shlex
import sys
import time
from pathlib import Path

from mimicd.config import (
    EnvRolloutConfig,
    EvaluateConfig,
    ReproduceConfig,
    TrainRunConfig,
)

# torch, lerobot and the environments are imported inside the functions that use them, so that
# --help and a bad flag answer at once.

CONFIGS = Path(__file__).resolve().parent / "configs"
# What each method changes of the preset (a MIMIC-D run): train-recipe flags
METHOD_FLAGS = {
    "mimicd": [],
    "vanilla": ["--policy.observation.other_states", "false"],  # each agent observes itself
    "bc": ["--policy.method", "bc", "--train.ema_decay", "0"],
    "magail": ["--policy.method", "magail", "--train.ema_decay", "0"],
    "centralized": ["--policy.method", "centralized"],
    "madiff": ["--policy.method", "madiff"],
    "latentom": ["--policy.method", "latentom", "--train.batching", "paired"],
    "latentom_comm": [
        *("--policy.method", "latentom", "--train.batching", "paired"),
        *("--policy.latentom.communicate", "true"),
    ],
}


def preset_path(cfg: ReproduceConfig) -> Path:
    """``cfg.preset`` as a file: a path, or a preset's name in ``recipes/configs``."""
    name = cfg.preset or f"{cfg.env}_mimicd_cpu"
    path = Path(name) if Path(name).suffix else CONFIGS / f"{name}.yaml"
    if not path.is_file():
        names = sorted(p.stem for p in CONFIGS.glob("*.yaml"))
        raise FileNotFoundError(f"--preset {name}: no such file or preset (there are: {names})")
    return path


def run_config(cfg: ReproduceConfig, dataset: str | None, method: str, out: Path):
    """The training run of ``method``: the preset, the method's flags, then ``--overrides``."""
    import draccus

    args = ["--output_dir", str(out), "--train.progress", str(cfg.progress).lower()]
    args += ["--dataset", dataset] if dataset else []
    args += ["--train.threads", str(cfg.threads)] if cfg.threads else []
    args += [*METHOD_FLAGS[method], *shlex.split(cfg.overrides)]
    try:
        rc = draccus.parse(TrainRunConfig, config_path=str(preset_path(cfg)), args=args)
    except SystemExit as e:  # argparse's exit on a bad flag: name where it came from
        raise ValueError(f"--preset {preset_path(cfg)} with {shlex.join(args)}: see above") from e
    cadence = {}  # four checkpoints and 40 metric records a run, unless --overrides sets them
    for name, per_run in (("checkpoint_every", 4), ("log_every", 40)):
        if f"--train.{name}" not in cfg.overrides:
            cadence[name] = max(rc.train.steps // per_run, 1)
    return dataclasses.replace(rc, train=dataclasses.replace(rc.train, **cadence))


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
    from mimicd.policy import load_policy

    t_all = time.time()
    torch.set_num_threads(cfg.threads or available_cores())
    print(describe())
    first = run_config(cfg, None, "mimicd", cfg.out)  # the preset's own dataset and settings
    datasets = cfg.datasets.split(",") if cfg.datasets else list(first.datasets)
    scorer = evaluator(cfg.env)
    reference, reference_name = scorer.comparison_set(cfg.reference, datasets)  # every run's
    seeds = cfg.seeds or scorer.card_seeds
    rollout_cfg = EnvRolloutConfig(  # planned as the runs trained: the same precision
        n_episodes=cfg.n_episodes,
        amp=first.train.amp,
        compile=first.train.compile,
        progress=cfg.progress,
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
                seeds=seeds,
                ema=ema,
                reference=reference,
                device="auto",
                rollout=rollout_cfg,
                lift=cfg.lift,
            )
            t1 = time.time()
            where = scorer.artefacts(out)
            ev = scorer.evaluate(evaluate, out=where)
            ev.relabel(method)
            save_evaluation(where, ev, f"{method} ({tag})")
            eval_s = time.time() - t1
            name = f"{method} ({tag})"
            results[name] = ev.results[method]
            n_params = sum(p.numel() for p in load_policy(out, ema=ema)[0].parameters())
            facts.append((name, n_params, rc.train.steps, train_s, eval_s))
            print(f"[{tag}/{method}] train {train_s:.0f} s, evaluate {eval_s:.0f} s; {out}")
            (cfg.out / cfg.env / "results.json").write_text(json.dumps(results, indent=2))
    path = cfg.results or cfg.out / cfg.env / "results.md"
    write_report(path, cfg, first, evaluate, results, facts, time.time() - t_all, reference_name)
    print(scorer.table(results))
    print(f"wrote {path} ({time.time() - t_all:.0f} s in all)")
    return path


def write_report(path: Path, cfg, first, evaluate, results, facts, wall, against) -> None:
    """The results page; ``first``: the preset's run (what the diffusion methods trained with),
    ``evaluate``: how the runs were evaluated."""
    from mimicd.evaluation import evaluator
    from mimicd.hardware import describe, precision_name, resolve_amp, resolve_device

    command = "uv run python recipes/reproduce.py " + shlex.join(sys.argv[1:])
    device = describe(resolve_device("auto"))
    evaluation = evaluator(cfg.env).protocol(evaluate, against)
    d, t = first.policy.diffusion, first.train
    lines = [
        f"# Reproduction: {cfg.env}",
        "",
        f"Command: `{command}`",
        "",
        f"Device: {device}. {evaluation} Total wall time: {wall / 60:.1f} min.",
        "",
        f"Preset `{preset_path(cfg).name}`, overrides `{cfg.overrides or 'none'}`. Diffusion "
        f"methods: DiT width {d.network.width}, depth {d.network.depth}, {d.network.heads} heads, "
        f"H = {d.horizon}, h = {d.execution.n_action_steps}, every policy step "
        f"{first.policy.frame_stride} frame(s), N = "
        f"{d.execution.num_inference_steps} {d.execution.sampler.capitalize()} steps, plan frame "
        f"{d.plan_frame}, state noise {d.loss.state_noise}, condition dropout "
        f"{d.loss.condition_dropout}, {t.steps} steps of batch {t.batch_size} per agent, "
        f"precision {precision_name(resolve_amp(t.amp, resolve_device('auto')))} (amp {t.amp}).",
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
