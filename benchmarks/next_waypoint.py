"""Teacher-forced planning error of a trained navigation policy on its demonstrations.

    uv run python benchmarks/next_waypoint.py --checkpoint outputs/train/swap_mimicd
    uv run python benchmarks/next_waypoint.py --checkpoint RUN --dataset official:swap --n 400

Draws ``--n`` (episode, t) frames of ``--dataset`` (default: the run's training set), gives every
agent its demonstrated state (and the others' states) at t, samples one plan per agent and
prints how far the plan's first waypoint lands from the demonstrated position at t + 1
(median and 90th percentile, in world units), next to the demonstrated step length. A policy
that will track its demonstrations under receding-horizon execution needs this error well
below the step length.

``--phases 0,10,40`` adds, for each listed time step t, the signed error of the first waypoint
along the demonstrated direction of travel, over every episode at t (median; positive = the
plan runs ahead of the demonstration, negative = it lags). A model that reads the agent's
position from its observation imprecisely shows it as a plan running ahead near the start of
the demonstrations and lagging near their end.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

import draccus
import numpy as np
import torch

from mimicd import keys
from mimicd.checkpoint import load_policy
from mimicd.data import DatasetError, load, resolve_dataset


@dataclass
class Config:
    checkpoint: str = "outputs/train/swap_expert-diffusion"  # a run folder or checkpoint file
    dataset: str | None = None  # default: the run's training dataset
    n: int = 200  # frames drawn
    phases: str = ""  # comma-separated time steps for the along-track bias table (e.g. 0,10,40)
    seed: int = 0
    threads: int = 2


def main(cfg: Config) -> dict[str, float]:
    torch.set_num_threads(cfg.threads)
    policy, run = load_policy(cfg.checkpoint)
    data = load(resolve_dataset(cfg.dataset or run.dataset))
    state = data[keys.AGENTS, keys.OBSERVATION, keys.STATE]  # [F, N, D]
    episode = data[keys.EPISODE]
    has_next = torch.zeros_like(episode, dtype=torch.bool)
    has_next[:-1] = episode[1:] == episode[:-1]
    rng = np.random.default_rng(cfg.seed)
    frames = torch.from_numpy(rng.choice(np.flatnonzero(has_next.numpy()), cfg.n, replace=False))
    obs = data[frames]
    policy.reset(seed=cfg.seed)
    with torch.no_grad():
        plan = policy.predict_action_chunk(obs)[keys.AGENTS, keys.ACTION]  # [n, N, h, D]
    error = (plan[:, :, 0] - state[frames + 1]).norm(dim=-1).numpy()  # [n, N]
    step = (state[frames + 1] - state[frames]).norm(dim=-1).numpy()
    out = {
        "error_median": float(np.median(error)),
        "error_p90": float(np.percentile(error, 90)),
        "step_median": float(np.median(step)),
    }
    print(
        f"{cfg.checkpoint}: next-waypoint error median {out['error_median']:.3f}, "
        f"p90 {out['error_p90']:.3f} (demonstrated step median {out['step_median']:.3f}; "
        f"{cfg.n} frames)"
    )
    for t in [int(p) for p in cfg.phases.split(",") if p.strip()]:
        out[f"along_t{t}"] = along_track_bias(policy, data, state, has_next, t, cfg.seed)
        print(f"  t = {t}: along-track error per agent (median) {out[f'along_t{t}']}")
    return out


def along_track_bias(policy, data, state, has_next, t: int, seed: int) -> list[float]:
    """Median signed error of each agent's first waypoint along its demonstrated step, over
    every episode long enough to have frames t and t + 1 (``has_next``: frame t + 1 exists)."""
    frames = torch.nonzero((data[keys.FRAME] == t) & has_next).squeeze(1)
    if len(frames) == 0:
        raise ValueError(f"--phases: no episode has frames {t} and {t + 1}")
    policy.reset(seed=seed)
    with torch.no_grad():
        plan = policy.predict_action_chunk(data[frames])[keys.AGENTS, keys.ACTION]  # [n, N, h, D]
    step = state[frames + 1] - state[frames]  # [n, N, D]
    length = step.norm(dim=-1, keepdim=True)
    direction = step / length.clamp(min=1e-9)
    along = ((plan[:, :, 0] - state[frames + 1]) * direction).sum(-1)  # [n, N]
    moving = length.squeeze(-1) > 1e-6
    return [
        round(float(along[moving[:, i], i].median()), 3) if moving[:, i].any() else float("nan")
        for i in range(along.shape[1])
    ]


if __name__ == "__main__":
    try:
        main(draccus.parse(Config))
    except (DatasetError, FileNotFoundError, ValueError) as e:
        sys.exit(f"error: {e}")
