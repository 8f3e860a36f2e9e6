"""Where the lift's side is chosen: agent_0's first plans, sampled many times from the reset.

    uv run python -m benchmarks.lift_first_plans --checkpoint models/lift_mimicd
    uv run python -m benchmarks.lift_first_plans --checkpoint RUN --demo_placements true

On the grasp-cue demos (``collect.py --grasp_cue 0.025``) agent_0's whole path, from its first
action on, is shifted 2.5 cm one way or the other along its handle's bar (its base-frame y) by
the side it will take, so the demos' reach targets for one start lie at two points 5 cm apart.
A policy that had learned that two-point distribution at the start would sample plans whose
reach target falls near one point or the other: the side would be drawn by the first plan's
noise. This script samples ``--samples`` first plans of agent_0 from the reset observation of
each placement (the evaluation's held-out placements, or the training demos' own) and prints
the spread of the planned target along the bar at the plan's last step (the demos have reached
their target by then), and Sarle's bimodality coefficient of those samples (scipy's skew and
kurtosis): 1 for two equal points, 0.56 for a uniform spread, 0.33 for a normal one; above
about 0.56 reads as two modes. No simulation past the reset: about 2 s a placement.
``--dim`` and ``--step`` measure another planned action dim at another plan step instead
(e.g. ``--dim gripper --step 1`` for the start signal, ``collect.py --start_signal``).

``--demo_frames 0,5,10`` asks instead how fast a plan follows a side once the demos show it.
For each start demonstrated on both sides (``collect.py --paired_starts``), agent_0 plans from
each of the two demos' states at frame k (both arms and the handles, as recorded), and the
script prints the share of samples whose target lies nearer that demo's own target (its
action k + H·stride frames on) than its partner's. At frame 0 the two observations are one, so
the shares add up to 1; a policy that has learned the side as a choice at the start gives
about 0.5 there, and then 1 for both demos as soon as their states part.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import draccus
import numpy as np
import torch
from scipy import stats

from benchmarks.common import header
from mimicd.config import LiftEvalConfig
from mimicd.envs.lift import LiftEnv
from mimicd.envs.lift_expert import POSE10
from mimicd.lift_evaluation import demo_sides, scene_config, training_dataset
from mimicd.run import load_policy


@dataclass
class Config:
    checkpoint: str = "models/lift_mimicd"
    samples: int = 64  # first plans per placement
    placements: int = 20
    first_placement: int = 1_000_000  # the evaluation's held-out placements by default
    demo_placements: bool = False  # the training demos' own placements instead
    threads: int = 2
    out: Path | None = None  # also write every sample (JSON)
    # frames (comma-separated) at which to plan from both demos of each paired training start
    # instead of from the reset (the first ``placements`` pairs)
    demo_frames: str | None = None
    dim: str = "y"  # the planned action dim measured (x, y, z, r00 … r21, gripper)
    step: int = -1  # at this plan step (-1: the last)

    def __post_init__(self):
        if self.dim not in POSE10:
            raise ValueError(f"--dim must be one of {POSE10}, got {self.dim!r}")

    @property
    def index(self) -> tuple[int, int]:
        return self.step, POSE10.index(self.dim)


def bimodality(x: np.ndarray) -> float:
    """Sarle's bimodality coefficient (sample-size corrected)."""
    n = len(x)
    g, k = stats.skew(x, bias=False), stats.kurtosis(x, bias=False)
    return float((g**2 + 1) / (k + 3 * (n - 1) ** 2 / ((n - 2) * (n - 3))))


@torch.no_grad()
def main(cfg: Config) -> None:
    torch.set_num_threads(cfg.threads)
    header()  # after the thread count is set: it prints it
    policy, run = load_policy(cfg.checkpoint, ema=True)
    root = training_dataset(run)
    if cfg.demo_frames is not None:
        return follow_demos(cfg, policy, run, root)
    if cfg.demo_placements:
        placements = list(demo_sides(root))[: cfg.placements]
    else:
        placements = list(range(cfg.first_placement, cfg.first_placement + cfg.placements))
    env = LiftEnv(scene_config(run, LiftEvalConfig(), root))
    print(f"{cfg.checkpoint}: agent_0's first plan, {cfg.samples} samples per placement")
    measured = f"planned {cfg.dim} at plan step {cfg.step}"
    print(f"placement | {measured}, 5 / 25 / 50 / 75 / 95 % | 5-95 % | BC")
    coefficients, spreads, record = [], [], {}
    for p in placements:
        env.set_seed(p)
        obs = env.reset().unsqueeze(0).expand(cfg.samples).clone()
        plan = policy.plan(0, obs, torch.Generator().manual_seed(p))  # [S, H, D], base frame
        y = plan[:, cfg.index[0], cfg.index[1]].double().numpy()
        q = np.quantile(y, [0.05, 0.25, 0.5, 0.75, 0.95])
        b = bimodality(y)
        coefficients.append(b)
        spreads.append(q[-1] - q[0])
        record[p] = y.tolist()
        print(f"{p} | {' / '.join(f'{v:.3f}' for v in q)} | {q[-1] - q[0]:.3f} | {b:.2f}")
    print(
        f"mean over {len(placements)} placements: 5-95 % spread {np.mean(spreads):.3f}, "
        f"bimodality coefficient {np.mean(coefficients):.2f} (two modes above ~0.56); "
        f"placements above 0.56: {sum(b > 0.56 for b in coefficients)}"
    )
    if cfg.out is not None:
        cfg.out.parent.mkdir(parents=True, exist_ok=True)
        cfg.out.write_text(json.dumps(record))


def follow_demos(cfg: Config, policy, run, root: Path) -> None:
    from mimicd import keys
    from mimicd.data import load, read_info
    from mimicd.data.lerobot_io import read_log

    frames = [int(k) for k in cfg.demo_frames.split(",")]
    data, stride = load(root), run.policy.frame_stride
    # the demo action that the measured plan step stands for, in frames after k
    ahead = (cfg.step % run.policy.diffusion.horizon) * stride
    seeds = {}  # environment seed -> its episodes, from the collection record
    for line in read_log(root, keep_below=read_info(root).num_episodes):
        r = json.loads(line)
        seeds.setdefault(int(r["seed"]), []).append(int(r["episode"]))
    pairs = [(s, e) for s, e in seeds.items() if len(e) == 2][: cfg.placements]
    if not pairs:
        raise ValueError(f"{root}: no start is demonstrated twice (collect with --paired_starts)")
    env = LiftEnv(scene_config(run, LiftEvalConfig(), root))
    state = (keys.AGENTS, keys.OBSERVATION, keys.STATE)
    env_state = (keys.OBSERVATION, keys.ENVIRONMENT_STATE)
    print(f"{cfg.checkpoint}: agent_0 planning from both demos of {len(pairs)} paired starts")
    print("start seed | per frame k: share of samples nearer each demo's own target (demo a / b)")
    shares = {k: [] for k in frames}
    for seed, episodes in pairs:
        env.set_seed(seed)
        reset = env.reset()
        demos = [data[data["episode"] == e] for e in episodes]
        row = []
        for k in frames:
            at = k + ahead
            targets = [d[keys.AGENTS, keys.ACTION][at, 0, cfg.index[1]].item() for d in demos]
            out = []
            for j, d in enumerate(demos):
                obs = reset.clone()
                obs.set(state, d.get(state)[k].to(obs.get(state).dtype))
                obs.set(env_state, d.get(env_state)[k])
                obs = obs.unsqueeze(0).expand(cfg.samples).clone()
                plan = policy.plan(0, obs, torch.Generator().manual_seed(k))
                y = plan[:, cfg.index[0], cfg.index[1]].double()
                own = (y - targets[j]).abs() < (y - targets[1 - j]).abs()
                out.append(own.double().mean().item())
            shares[k].append(out)
            row.append(f"k={k}: {out[0]:.2f} / {out[1]:.2f}")
        print(f"{seed} | " + "  ".join(row), flush=True)
    means = "  ".join(f"k={k}: {np.mean(v):.2f} (min {np.min(v):.2f})" for k, v in shares.items())
    print(f"mean share over both demos of {len(pairs)} starts | {means}")


if __name__ == "__main__":
    main(draccus.parse(Config))
