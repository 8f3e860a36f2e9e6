"""Head-on meetings in the swap: how often the two agents resolve a same-side approach.

    uv run python benchmarks/meetings.py --trajectories outputs/eval/RUN/trajectories.npz
    uv run python benchmarks/meetings.py \
        --trajectories ../shared/reference/mimicd_official/swap_sampled.npz \
        --arrays ours_seed0,vanillaCTDE_seed0
    uv run python benchmarks/meetings.py --checkpoint outputs/lin24k --start_t 30,38,42

With ``--trajectories`` (rollouts ``(episodes, 2, T, 2)``, e.g. what ``evaluate.py`` stores):
of the episodes whose agents are on the same side of the obstacle at ``--side_t`` (sign of y),
how many collide (closer than ``--threshold`` at any step) and in how many one agent gives
way outside (|y| > 5, the rule of the swap's modes 3–6), split into only agent_0, only
agent_1, both and neither, with the collisions of each and the mean first step at which a lone
yielder is out. With several arrays, a last line pools them. The demonstrations resolve every
such meeting; a decentralized policy has to break the symmetry itself.

With ``--checkpoint``: the meeting without the approach. Every demonstration of
``--dataset`` in which the agents pass on the same side is started from its demonstrated
states at each ``--start_t`` and rolled out decentralized (each agent plans from its own
observation, executes h steps, replans; perfect tracking, as the official evaluation) for
``--steps`` steps, ``--repeats`` times with different noise. Printed per start time: the
collision rate, how often each agent gives way, and, teacher-forced at the start states, the
fraction of one agent's sampled plans that give way when the demonstration has that agent give
way, and when it has the other one give way. A policy that reads who should give way from its
observation shows the first fraction well above the second. Also printed, per agent, how
decided its plans are at a start state: the mean of |2p − 1| over the start states, p the
fraction of that state's plans that give way (1: every plan of a state agrees, 0: coin flips).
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
from mimicd.modes import swap_modes

YIELD_Y = 5.0  # |y| beyond which an agent passes outside the other (modes 3–6)


@dataclass
class Config:
    trajectories: str | None = None  # a .npz of (episodes, 2, T, 2) rollouts
    arrays: str | None = None  # comma-separated arrays of --trajectories (default: all)
    checkpoint: str | None = None  # a run folder or checkpoint file (closed-loop meetings)
    dataset: str = "official:swap"  # demonstrations the meetings start from
    start_t: str = "30,38,42"  # comma-separated start times (--checkpoint)
    steps: int = 30  # steps rolled out from each start (--checkpoint)
    repeats: int = 4  # rollouts per start state (--checkpoint)
    samples: int = 20  # plans per start state for the teacher-forced fractions (--checkpoint)
    side_t: int = 35  # the time at which "same side" is read (--trajectories)
    threshold: float = 2.7  # agent-agent collision distance
    seed: int = 0
    threads: int = 2


def stored_meetings(trajs: np.ndarray, side_t: int, threshold: float) -> dict[str, float]:
    """Same-side episodes of ``trajs`` ``(E, 2, T, 2)`` at ``side_t``, and their outcomes: who
    gave way (only agent_0, only agent_1, both, neither), how many collided in each case, and
    how fast a lone yielder went out (mean first step beyond |y| = 5)."""
    same = np.sign(trajs[:, 0, side_t, 1]) == np.sign(trajs[:, 1, side_t, 1])
    gap = np.linalg.norm(trajs[:, 0] - trajs[:, 1], axis=-1).min(-1)
    collided = gap < threshold
    out = np.abs(trajs[..., 1]) > YIELD_Y  # [E, 2, T]
    way = out.any(-1)  # [E, 2]
    cases = {
        "agent0": way[:, 0] & ~way[:, 1],
        "agent1": way[:, 1] & ~way[:, 0],
        "both": way.all(1),
        "neither": ~way.any(1),
    }
    r: dict[str, float] = {
        "episodes": len(trajs),
        "same_side": int(same.sum()),
        "same_side_collided": int((same & collided).sum()),
        "same_side_gave_way": int((same & way.any(1)).sum()),
        "collided": int(collided.sum()),
    }
    for name, case in cases.items():
        r[f"same_side_{name}_gave_way"] = int((same & case).sum())
        r[f"same_side_{name}_gave_way_collided"] = int((same & case & collided).sum())
    lone = same & (cases["agent0"] | cases["agent1"])
    who = np.where(cases["agent0"], 0, 1)[lone]
    first_out = out[lone, who].argmax(-1)  # the yielder's first step beyond |y| = 5
    r["lone_yielder_first_out_t"] = float(first_out.mean()) if lone.any() else float("nan")
    return r


def closed_loop(cfg: Config) -> dict[int, dict[str, float]]:
    policy, _ = load_policy(cfg.checkpoint)
    data = load(resolve_dataset(cfg.dataset))
    state = data[keys.AGENTS, keys.OBSERVATION, keys.STATE]  # [F, 2, 2]
    episode, frame = data[keys.EPISODE].numpy(), data[keys.FRAME].numpy()
    if state.shape[1] != 2:
        raise ValueError(f"--dataset: meetings need a two-agent swap, got {state.shape[1]} agents")
    ids = np.unique(episode)
    modes = np.array([swap_modes(*state[episode == e].numpy().transpose(1, 0, 2)) for e in ids])
    same = ids[modes >= 3]
    if len(same) == 0:
        raise ValueError(f"--dataset {cfg.dataset}: no demonstration passes on the same side")
    yielder = np.where(np.isin(modes[modes >= 3], (3, 4)), 0, 1)  # who gives way in the demo
    out = {}
    for t0 in [int(t) for t in cfg.start_t.split(",") if t.strip()]:
        rows = [np.flatnonzero((episode == e) & (frame == t0)) for e in same]
        if any(len(r) == 0 for r in rows):
            raise ValueError(f"--start_t {t0}: a same-side demonstration is shorter than that")
        rows = np.concatenate(rows)
        obs = data[torch.from_numpy(rows)]
        # teacher-forced: the fraction of sampled plans that give way, per agent
        policy.reset(seed=cfg.seed)
        many = obs.unsqueeze(0).expand(cfg.samples, len(rows)).reshape(-1).clone()
        tf = {}
        with torch.no_grad():
            for i in range(2):
                plan = policy.plan_agents(many, [i])[i]  # [S·n, h', 2], agent i's own noise
                way = (plan[..., 1].abs() > YIELD_Y).any(-1).reshape(cfg.samples, -1).float()
                way = way.mean(0).numpy()  # per start state
                tf[f"tf_agent{i}_when_it_yields"] = float(way[yielder == i].mean())
                tf[f"tf_agent{i}_when_other_yields"] = float(way[yielder != i].mean())
                # 1: every start state gives one answer in all its plans; 0: coin flips
                tf[f"tf_agent{i}_decisiveness"] = float(np.abs(2 * way - 1).mean())
        # closed loop from the demonstrated states
        policy.reset(seed=cfg.seed + 1)
        roll = obs.unsqueeze(0).expand(cfg.repeats, len(rows)).reshape(-1).clone()
        s = roll[keys.AGENTS, keys.OBSERVATION, keys.STATE].clone()
        gap = (s[:, 0] - s[:, 1]).norm(dim=-1)
        far = s[..., 1].abs()
        with torch.no_grad():
            for _ in range(cfg.steps):
                roll[keys.AGENTS, keys.OBSERVATION, keys.STATE] = s
                s = policy.select_action(roll)[keys.AGENTS, keys.ACTION].clone()
                gap = torch.minimum(gap, (s[:, 0] - s[:, 1]).norm(dim=-1))
                far = torch.maximum(far, s[..., 1].abs())
        gives_way = (far > YIELD_Y).float().mean(0)
        out[t0] = {
            "meetings": len(rows) * cfg.repeats,
            "collided": float((gap < cfg.threshold).float().mean()),
            "agent0_gave_way": float(gives_way[0]),
            "agent1_gave_way": float(gives_way[1]),
            **tf,
        }
        r = out[t0]
        print(
            f"t = {t0}: {r['meetings']} meetings, collided {r['collided']:.2f}, gave way "
            f"agent_0 {r['agent0_gave_way']:.2f} / agent_1 {r['agent1_gave_way']:.2f}; "
            f"teacher-forced plans giving way, when the demo has that agent give way / the "
            f"other: agent_0 {r['tf_agent0_when_it_yields']:.2f} / "
            f"{r['tf_agent0_when_other_yields']:.2f}, agent_1 "
            f"{r['tf_agent1_when_it_yields']:.2f} / {r['tf_agent1_when_other_yields']:.2f}; "
            f"decisiveness (mean |2p - 1| over start states) agent_0 "
            f"{r['tf_agent0_decisiveness']:.2f} / agent_1 {r['tf_agent1_decisiveness']:.2f}",
            flush=True,
        )
    return out


def main(cfg: Config) -> dict:
    torch.set_num_threads(cfg.threads)
    if (cfg.trajectories is None) == (cfg.checkpoint is None):
        raise ValueError("give exactly one of --trajectories and --checkpoint")
    if cfg.checkpoint is not None:
        return closed_loop(cfg)
    with np.load(cfg.trajectories) as z:
        names = cfg.arrays.split(",") if cfg.arrays else list(z.files)
        missing = [n for n in names if n not in z.files]
        if missing:
            raise ValueError(f"--arrays: {missing} not in {cfg.trajectories} ({z.files[:6]}…)")
        out = {}
        arrays = {}
        for name in names:
            trajs = z[name]
            if trajs.ndim != 4 or trajs.shape[1] != 2 or trajs.shape[2] <= cfg.side_t:
                need = f"(episodes, 2, T > {cfg.side_t}, 2)"
                raise ValueError(f"{name}: need {need}, got {trajs.shape}")
            arrays[name] = trajs
        if len(names) > 1:  # every array together, as one set of episodes
            arrays["(all arrays)"] = np.concatenate([arrays[n] for n in names])
        for name, trajs in arrays.items():
            r = out[name] = stored_meetings(trajs, cfg.side_t, cfg.threshold)
            print(
                f"{name}: {r['same_side']} of {r['episodes']} episodes on the same side at "
                f"t = {cfg.side_t}; of those, {r['same_side_collided']} collided and "
                f"{r['same_side_gave_way']} had an agent give way (all collisions: "
                f"{r['collided']})"
            )
            print(
                "  gave way (collided): "
                + ", ".join(
                    f"{k} {r[f'same_side_{k}_gave_way']} ({r[f'same_side_{k}_gave_way_collided']})"
                    for k in ("agent0", "agent1", "both", "neither")
                )
                + f"; a lone yielder first beyond |y| = {YIELD_Y:g} at t = "
                f"{r['lone_yielder_first_out_t']:.1f}"
            )
    return out


if __name__ == "__main__":
    try:
        main(draccus.parse(Config))
    except (DatasetError, FileNotFoundError, ValueError) as e:
        sys.exit(f"error: {e}")
