"""Evaluate decentralized policies, or score trajectories produced elsewhere, the paper's way.

    # a trained run: roll it out decentralized over seeds x episodes, then score
    uv run python recipes/evaluate.py --checkpoint outputs/train/swap_expert-mimicd --seeds 0,10,20
    # precision and compilation are chosen from the hardware (--rollout.amp auto,
    # --rollout.compile auto); force them, and change how the trained policy plans
    uv run python recipes/evaluate.py --checkpoint RUN --rollout.amp none --rollout.compile false \
        --execution.n_action_steps 5 --execution.plan_bound 0.1
    # plan on a GPU where there is one (swap, road; the lift's episodes run on CPU workers)
    uv run python recipes/evaluate.py --checkpoint RUN --device auto
    # also keep the rollouts as a LeRobot dataset (the training data's spec; swap and road):
    # inspect, replay, merge or push it like demonstrations
    uv run python recipes/evaluate.py --checkpoint RUN --seeds 0 --save_rollouts outputs/rollouts
    # and a page to look at: the tables and the trajectory plot (index.html)
    uv run python recipes/evaluate.py --checkpoint RUN --seeds 0 --html outputs/eval_page
    # stored rollouts (e.g. the official ones): every <method>_seed<s> array of the file
    uv run python recipes/evaluate.py --env swap \
        --trajectories $MIMICD_REFERENCE/swap_sampled.npz --methods ours,vanillaCTDE,bc,magail

Writes ``--out`` (default ``outputs/eval/<name>``): ``metrics.json`` (every number, per seed),
``table.md`` (collisions: agent / obstacle / total; collisions per threshold; Fréchet-EMD per
agent; swap mode histogram; episodes in which an agent left the scene, and where there are
any the EMD without them; mean ± std over seeds), ``trajectories.png`` and, for
``--checkpoint``, ``trajectories.npz`` in the reference layout ``(episodes, agents, T, 2)``.
A lift policy is evaluated over ``--lift.placements`` held-out pot placements x ``--seeds``
instead: ``table.md`` holds lifts, overall successes and the sides taken, ``episodes.jsonl``
one record per episode, ``videos/`` the first ``--lift.videos`` episodes. Every environment
goes through the same path (:mod:`mimicd.evaluation`).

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

from mimicd.config import ROLLOUT_ENVS, EvaluateConfig, dataset_names

# torch, lerobot and the environments are imported inside the functions that use them, so that
# --help and a bad flag answer at once.


def main(cfg: EvaluateConfig) -> Path:
    import torch

    from mimicd import distributed
    from mimicd.evaluation import evaluator, save_evaluation
    from mimicd.hardware import available_cores, describe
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
    if cfg.checkpoint is None:
        return score_trajectories(cfg, t0)
    env = policy_env(cfg.checkpoint, cfg.env)
    check_rollouts_folder(cfg.save_rollouts, env)  # before anything runs
    name = Path(cfg.checkpoint).name
    out = Path(cfg.out or f"outputs/eval/{name}")
    ev = evaluator(env).evaluate(cfg, execution, out, world=world)
    if ev is None:  # another rank: rank 0 writes the results
        return out
    text = save_evaluation(out, ev, name)
    if cfg.save_rollouts is not None:
        save_rollouts(cfg, env, ev)
    if cfg.html is not None:
        from mimicd.pages import evaluation_page

        print(f"page: {evaluation_page(out, cfg.html, f'{name}: {env} evaluation')}")
    return report(cfg, ev, execution, out, text, t0)


def check_rollouts_folder(folder: str | None, env: str) -> None:
    """``--save_rollouts``: a new folder, for an environment whose rollouts can be saved."""
    from mimicd.evaluation import evaluator

    if folder is None:
        return
    if not evaluator(env).saves_rollouts:
        raise ValueError(f"--save_rollouts: the {env}'s rollouts are not saved as a dataset yet")
    if Path(folder).exists():
        raise FileExistsError(f"--save_rollouts {folder} already exists; choose a new folder")


def save_rollouts(cfg: EvaluateConfig, env: str, ev) -> None:
    """Write the rollouts of ``ev`` as a dataset of the policy's training data's spec."""
    from mimicd.data import DatasetSpec
    from mimicd.evaluation import evaluator
    from mimicd.sources import read_run, resolve_checkpoint

    spec = DatasetSpec.from_json(read_run(resolve_checkpoint(cfg.checkpoint))[1]["spec"])
    path = evaluator(env).save_rollouts(ev, spec, Path(cfg.save_rollouts), cfg.checkpoint)
    print(f"rollouts: {path} (a LeRobot dataset; mimicd-inspect --dataset {path})")


def score_trajectories(cfg: EvaluateConfig, t0: float) -> Path:
    """``--trajectories``: every ``<method>_seed<s>`` array of a file (the swap or the road)
    scored against the expert set."""
    from mimicd.evaluation import save_evaluation
    from mimicd.navigation_evaluation import (
        expert_set,
        load_arrays,
        reference_setting,
        score_runs,
    )

    name = Path(cfg.trajectories).stem
    reference, against = expert_set(cfg.reference, cfg.env)
    print(f"EMD against {against}")
    cfg = dataclasses.replace(cfg, reference=reference_setting(against))
    ev = score_runs(
        cfg.env, load_arrays(cfg.trajectories, cfg.methods, cfg.seeds, cfg.env), reference
    )
    out = Path(cfg.out or f"outputs/eval/{name}")
    text = save_evaluation(out, ev, name, trajectories=False)
    return report(cfg, ev, {}, out, text, t0)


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

    from mimicd.evaluation import evaluator
    from mimicd.hardware import describe

    scorer = evaluator(ev.env)
    rollout = {k: v for k, v in ev.info["rollout"].items() if k != "progress"}
    threads = torch.get_num_threads()
    flags = [f"--checkpoint {cfg.checkpoint}", f"--env {ev.env}", f"--seeds {cfg.seeds}"]
    flags += scorer.card_flags(cfg, ev, threads)
    flags += [f"--execution.{k} {v}" for k, v in sorted(execution.items())]
    command = "uv run python recipes/evaluate.py " + " \\\n    ".join(flags)
    (label,) = ev.results
    return scorer.card_extra(ev) | {
        "env": ev.env,
        "reference": ev.settings.get("reference", cfg.reference),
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
        return given or dataset_env(dataset_names(config["dataset"])[0])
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
