"""Evaluate decentralized policies, or score trajectories produced elsewhere, the paper's way.

    # a trained run: roll it out decentralized over seeds x episodes, then score
    uv run python recipes/evaluate.py --checkpoint outputs/train/swap_expert-mimicd --seeds 0,10,20
    # precision and compilation are chosen from the hardware (--rollout.amp auto,
    # --rollout.compile auto); force them, and change how the trained policy plans
    uv run python recipes/evaluate.py --checkpoint RUN --rollout.amp none --rollout.compile false \
        --execution.n_action_steps 5 --execution.plan_bound 0.1
    # stored rollouts (e.g. the official ones): every <method>_seed<s> array of the file
    uv run python recipes/evaluate.py --env swap \
        --trajectories $MIMICD_REFERENCE/swap_sampled.npz --methods ours,vanillaCTDE,bc,magail

Writes ``--out`` (default ``outputs/eval/<name>``): ``metrics.json`` (every number, per seed),
``table.md`` (collisions: agent / obstacle / total; collisions per threshold; Fréchet-EMD per
agent; swap mode histogram; episodes in which an agent left the scene, and where there are
any the EMD without them; mean ± std over seeds), ``trajectories.png`` and, for
``--checkpoint``, ``trajectories.npz`` in the reference layout ``(episodes, agents, T, 2)``.
``--reference`` picks the expert set for EMD: ``auto`` (default: the official set where
``$MIMICD_REFERENCE`` finds it, else the run's own demos or the shipped ``datasets/<env>_expert``,
else none, said so), ``official`` (the reference README's deterministic sets), a dataset folder,
or ``none``. Each ``--execution.<field>`` given replaces that setting of the run; the others
stay as trained (``--execution.plan_bound -1`` turns a trained plan bound off). ``--card true``
(a pretrained-policy folder only) writes the results into the folder's model card, with the
settings and the command that reproduces them:

    uv run python recipes/evaluate.py --checkpoint models/swap_mimicd \\
        --seeds 0,10,20,30,40,50,60,70,80,90 --reference datasets/swap_expert --card true
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

from mimicd.config import (
    ROLLOUT_ENVS,
    EvaluateConfig,
    RolloutConfig,
    parse_seeds,
)

# torch, lerobot and the environments are imported inside the functions that use them, so that
# --help and a bad flag answer at once.


def main(cfg: EvaluateConfig) -> Path:
    import torch

    from mimicd import distributed
    from mimicd.evaluation import (
        evaluate_policy,
        expert_set,
        load_arrays,
        reference_setting,
        save_evaluation,
        score_runs,
    )
    from mimicd.hardware import available_cores, describe
    from mimicd.policy import load_policy
    from mimicd.pretrained import is_pretrained

    t0 = time.time()
    world = distributed.init()  # under torchrun: the seeds are shared out over the processes
    torch.set_num_threads(cfg.threads or max(available_cores() // world.local_size, 1))
    if world.main:
        print(describe())
    if cfg.card and not is_pretrained(cfg.checkpoint):
        raise ValueError(
            f"--card true writes into a pretrained-policy folder, and {cfg.checkpoint} is not "
            "one (make one with recipes/export.py)"
        )
    if cfg.card and cfg.lift.demo_placements:
        raise ValueError(
            "--card true records held-out results, and --lift.demo_placements evaluates on the "
            "training demos' own placements: run it without --card"
        )
    execution = cfg.execution.given()  # these replace the run's; the others stay as trained
    env = policy_env(cfg.checkpoint, cfg.env) if cfg.checkpoint else cfg.env
    if cfg.checkpoint and env == "lift":
        ev, out, text = lift(cfg, execution, world)
        return report(cfg, ev, execution, out, text, t0) if world.main else out
    if cfg.checkpoint:
        policy, run = load_policy(cfg.checkpoint, ema=cfg.ema, execution=execution)
        name = Path(cfg.checkpoint).name
        reference, against = expert_set(cfg.reference, env, [run.dataset])
        if world.main:
            print(f"EMD against {against}")
        cfg = dataclasses.replace(cfg, reference=reference_setting(against))  # as the card says
        seeds = parse_seeds(cfg.seeds)
        label = run.policy.label
        ev = evaluate_policy(policy, env, seeds, cfg.rollout, reference, label, world=world)
        if ev is None:  # another rank: rank 0 writes the results
            return Path(cfg.out or f"outputs/eval/{name}")
        if run.policy.method in ("diffusion", "centralized"):
            ev.info["execution"] = dataclasses.asdict(run.policy.diffusion.execution)
    else:
        env, name = cfg.env, Path(cfg.trajectories).stem
        reference, against = expert_set(cfg.reference, env)
        print(f"EMD against {against}")
        cfg = dataclasses.replace(cfg, reference=reference_setting(against))
        ev = score_runs(env, load_arrays(cfg.trajectories, cfg.methods, cfg.seeds, env), reference)
    out = Path(cfg.out or f"outputs/eval/{name}")
    text = save_evaluation(out, ev, name, trajectories=cfg.checkpoint is not None)
    return report(cfg, ev, execution, out, text, t0)


def lift(cfg: EvaluateConfig, execution: dict, world):
    """``--env lift``: held-out placements × seeds in parallel processes, the success table."""
    from mimicd.lift_evaluation import evaluate_lift, save_lift_evaluation

    out = Path(cfg.out or f"outputs/eval/{Path(cfg.checkpoint).name}")
    seeds = parse_seeds(cfg.seeds)
    ev = evaluate_lift(
        cfg.checkpoint, seeds, cfg.lift, cfg.rollout, cfg.ema, execution, out, world=world
    )
    return ev, out, (save_lift_evaluation(out, ev) if ev is not None else None)


def report(cfg: EvaluateConfig, ev, execution: dict, out: Path, text: str, t0: float) -> Path:
    """Print the table and any warnings; with ``--card true`` write the card."""
    from mimicd.pretrained import write_evaluation

    print(text)
    for line in ev.warnings():
        print(line, file=sys.stderr)
    if cfg.card:
        record = card_record(cfg, ev, execution, text)
        print(f"wrote the results into {write_evaluation(cfg.checkpoint, record)}")
    print(f"wrote {out} in {time.time() - t0:.1f} s ({ev.seconds:.1f} s of rollouts)")
    return out


def card_record(cfg: EvaluateConfig, ev, execution: dict, text: str) -> dict:
    """What a model card records of an evaluation: every per-seed score, the settings as
    resolved, and the command that gives the same episodes again."""
    import torch

    from mimicd.hardware import describe

    rollout = {k: v for k, v in ev.info["rollout"].items() if k != "progress"}
    defaults = dataclasses.asdict(RolloutConfig())
    threads = torch.get_num_threads()
    flags = [f"--checkpoint {cfg.checkpoint}", f"--env {ev.env}", f"--seeds {cfg.seeds}"]
    if ev.env == "lift":
        flags += [f"--ema {str(cfg.ema).lower()}", f"--rollout.amp {rollout['amp']}"]
        flags += [f"--lift.{k} {v}" for k, v in ev.info["lift"].items()]
    else:
        flags += [f"--reference {cfg.reference}", f"--ema {str(cfg.ema).lower()}"]
        flags += [f"--threads {threads}"]
        flags += [
            f"--rollout.{k} {str(v).lower() if isinstance(v, bool) else v}"
            for k, v in rollout.items()
            if k in ("amp", "compile") or v != defaults[k]
        ]
    flags += [f"--execution.{k} {v}" for k, v in sorted(execution.items())]
    command = "uv run python recipes/evaluate.py " + " \\\n    ".join(flags)
    (label,) = ev.results
    lift = {"lift": ev.info["lift"]} if ev.env == "lift" else {}
    return lift | {
        "env": ev.env,
        "reference": cfg.reference,
        "ema": cfg.ema,
        "rollout": rollout,
        "execution": execution,
        "threads": threads,
        "results": ev.results[label],
        "seconds": round(ev.seconds, 1),
        "machine": describe(),
        "command": command,
        "table": text,
    }


def policy_env(checkpoint: str, given: str | None = None) -> str:
    """The environment a policy was trained for: the scene stored with it, else that of its
    dataset. ``given`` (``--env``) is refused where the stored scene is another one."""
    from mimicd.sources import read_run, resolve_checkpoint

    config, stored, _ = read_run(resolve_checkpoint(checkpoint))
    trained = stored["spec"].get("scene", {}).get("env")
    if trained not in ROLLOUT_ENVS:
        return given or dataset_env(config["dataset"])
    if given is not None and given != trained:
        raise ValueError(
            f"--env {given}: {checkpoint} holds a policy trained in the {trained} scene; "
            f"evaluate it with --env {trained} (or leave --env out)"
        )
    return trained


def dataset_env(dataset: str) -> str:
    """The environment (swap | road | lift) of the scene a run's dataset was recorded in
    (a local folder only: telling the environment never downloads a dataset)."""
    from mimicd.data import read_info
    from mimicd.sources import resolve_dataset

    if str(dataset).startswith("hf:"):
        raise ValueError(
            f"cannot tell the environment: the policy's scene names none and its dataset "
            f"{dataset} is on the Hub; pass --env swap|road|lift"
        )
    scene_env = read_info(resolve_dataset(dataset)).spec.scene.env
    if scene_env not in ROLLOUT_ENVS:
        raise ValueError(f"cannot tell the environment of {dataset}: pass --env swap|road|lift")
    return scene_env


if __name__ == "__main__":
    from _cli import run  # recipes/_cli.py: one error line, exit status 2

    run(main, EvaluateConfig)
