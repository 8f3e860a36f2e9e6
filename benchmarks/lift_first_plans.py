"""Where the lift's side is chosen: agent_0's first plans, sampled many times from the reset.

    uv run python -m benchmarks.lift_first_plans --checkpoint models/lift_mimicd
    uv run python -m benchmarks.lift_first_plans --checkpoint RUN --demo_placements true

On the grasp-cue demos (``collect.py --expert.grasp_cue 0.025``) agent_0's whole path, from its
first action on, is shifted 2.5 cm one way or the other along its handle's bar (its base-frame y) by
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
(e.g. ``--dim gripper --step 1`` for the start signal, ``collect.py --expert.start_signal``).

``--demo_frames 0,5,10`` asks instead how fast a plan follows a side once the demos show it.
For each start demonstrated on both sides (``collect.py --paired_starts``), agent_0 plans from
each of the two demos' states at frame k (both arms and the handles, as recorded), and the
script prints the share of samples whose target lies nearer that demo's own target (its
action k + H·stride frames on) than its partner's. At frame 0 the two observations are one, so
the shares add up to 1; a policy that has learned the side as a choice at the start gives
about 0.5 there, and then 1 for both demos as soon as their states part.

``--denoise_sigmas 0.3,1,2,3,5`` looks inside the sampler at the same paired starts (frame
``--demo_frames``, default 0). It adds noise of each σ (normalised plan units) to one demo's
plan, runs agent_0's trained denoiser once on it, and prints how far the result lies from the
pair's midpoint towards that demo's own plan, along the line between the two: +1 all the way
to it, 0 at the blend of the two. Beside it is what the ideal denoiser of a two-point
distribution gives for the same noisy plans, tanh(<x − m, Δ> / σ²). A denoiser that falls
short of it at the σ where the two modes part (about half their distance, 3 here) pulls
every sample towards the blend: the first plan comes out as one blob.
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
from mimicd.lift_evaluation import demo_sides, scene_config, training_datasets
from mimicd.policy import load_policy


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
    # noise levels (comma-separated) at which to test agent_0's denoiser at the paired starts
    denoise_sigmas: str | None = None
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
    root = next(iter(training_datasets(run)), None)
    if cfg.denoise_sigmas is not None:
        return denoise_at_start(cfg, policy, run, root)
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


def paired_starts(root: Path, limit: int) -> list[tuple[int, list[int]]]:
    """(environment seed, its two episodes) of the first ``limit`` starts demonstrated twice,
    from the collection record."""
    from mimicd.data import read_info
    from mimicd.data.lerobot_io import read_log

    if root is None:
        raise ValueError("the run's training dataset is not at hand: it holds the paired starts")
    seeds = {}  # environment seed -> its episodes
    for line in read_log(root, keep_below=read_info(root).num_episodes):
        r = json.loads(line)
        seeds.setdefault(int(r["seed"]), []).append(int(r["episode"]))
    pairs = [(s, e) for s, e in seeds.items() if len(e) == 2][:limit]
    if not pairs:
        raise ValueError(f"{root}: no start is demonstrated twice (collect with --paired_starts)")
    return pairs


def denoise_at_start(cfg: Config, policy, run, root: Path) -> None:
    from mimicd import edm, keys
    from mimicd.data import WindowSampler, load
    from mimicd.observation import agent_entry
    from mimicd.policy import STATE_KEY

    if not hasattr(policy, "heads"):
        raise ValueError(f"--denoise_sigmas needs a diffusion policy; {cfg.checkpoint} is not one")
    sigmas = [float(v) for v in cfg.denoise_sigmas.split(",")]
    frame = int(cfg.demo_frames.split(",")[0]) if cfg.demo_frames else 0
    pairs = paired_starts(root, cfg.placements)
    data = load(root)
    windows = WindowSampler(data, run.policy.horizon, 2, stride=run.policy.frame_stride)
    head, agents = policy.heads[0], policy.agents
    gen = torch.Generator().manual_seed(0)
    print(
        f"{cfg.checkpoint}: agent_0's denoiser at frame {frame} of {len(pairs)} paired starts, "
        f"{cfg.samples} noisy copies of each demo's plan per σ"
    )
    starts = []  # per pair: both demos' normalised plans [2, H, D] and observations [2, Do]
    for _, episodes in pairs:
        rows = [
            int(torch.nonzero((data[keys.EPISODE] == e) & (data[keys.FRAME] == frame)))
            for e in episodes
        ]
        batch = windows.sample(torch.tensor(rows))
        state = agent_entry(batch, agents, 0, STATE_KEY)
        y = head.clean_plan(agent_entry(batch, agents, 0, (keys.ACTION,)), state)
        starts.append((y, head.obs_norm(policy.obs_fns[0](batch))))
    print("σ | denoised: share of the way from the blend to the demo's own plan | ideal")
    for sigma in sigmas:
        got, ideal = [], []
        for y, obs in starts:
            mid, half = (y[0] + y[1]) / 2, (y[0] - y[1]) / 2
            for j, sign in ((0, 1.0), (1, -1.0)):
                x = y[j] + sigma * torch.randn(cfg.samples, *y.shape[1:], generator=gen)
                noise = torch.full((cfg.samples,), sigma)
                o = obs[j : j + 1].expand(cfg.samples, -1)
                d = edm.denoise(head.net, x, noise, o, head.sigma_data)
                got.append(sign * ((d - mid) * half).sum((1, 2)) / half.pow(2).sum())
                ideal.append(sign * torch.tanh(((x - mid) * half).sum((1, 2)) / sigma**2))
        got, ideal = torch.cat(got), torch.cat(ideal)
        print(f"{sigma:g} | {got.mean():+.2f} ± {got.std():.2f} | {ideal.mean():+.2f}", flush=True)


def follow_demos(cfg: Config, policy, run, root: Path) -> None:
    from mimicd import keys
    from mimicd.data import load

    frames = [int(k) for k in cfg.demo_frames.split(",")]
    data, stride = load(root), run.policy.frame_stride
    # the demo action that the measured plan step stands for, in frames after k
    ahead = (cfg.step % run.policy.diffusion.horizon) * stride
    pairs = paired_starts(root, cfg.placements)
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
