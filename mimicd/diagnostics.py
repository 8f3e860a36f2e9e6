"""Diagnostics of trained swap policies beyond the paper's metrics (``recipes/diagnose.py``).

* :func:`stored_meetings`: in stored rollouts, the episodes whose agents approach on the same
  side of the obstacle, and who gives way (only agent_0, only agent_1, both, neither);
* :func:`closed_loop_meetings`: the meeting without the approach: demonstrations that pass on
  the same side are restarted from their states at a time t and rolled out decentralized; plus,
  teacher-forced at those states, how often each agent's sampled plans give way;
* :func:`next_waypoint_error`: teacher-forced, how far each agent's first planned waypoint lands
  from the demonstrated next position (and, per time step, its signed along-track error);
* :func:`emd_by_mode`: the cost each generated trajectory carries in the exact Fréchet-EMD,
  split by swap coordination mode.
"""

from __future__ import annotations

import numpy as np
import ot
import torch

from mimicd import keys
from mimicd.metrics import frechet_matrix
from mimicd.modes import swap_modes

YIELD_Y = 5.0  # |y| beyond which an agent passes outside the other (modes 3–6)
GAVE_WAY = ("agent0", "agent1", "both", "neither")


def stored_meetings(trajs: np.ndarray, side_t: int, threshold: float) -> dict[str, float]:
    """Same-side episodes of ``trajs`` ``(E, 2, T, 2)`` at ``side_t``, and their outcomes: who
    gave way, how many collided (closer than ``threshold``) in each case, and how fast a lone
    yielder went out (mean first step beyond |y| = :data:`YIELD_Y`)."""
    if trajs.ndim != 4 or trajs.shape[1] != 2 or trajs.shape[2] <= side_t:
        raise ValueError(f"meetings need (episodes, 2, T > {side_t}, 2), got {trajs.shape}")
    same = np.sign(trajs[:, 0, side_t, 1]) == np.sign(trajs[:, 1, side_t, 1])
    collided = np.linalg.norm(trajs[:, 0] - trajs[:, 1], axis=-1).min(-1) < threshold
    out = np.abs(trajs[..., 1]) > YIELD_Y  # [E, 2, T]
    way = out.any(-1)  # [E, 2]
    cases = dict(
        zip(
            GAVE_WAY,
            (way[:, 0] & ~way[:, 1], way[:, 1] & ~way[:, 0], way.all(1), ~way.any(1)),
            strict=True,
        )
    )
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


def same_side_demos(data) -> tuple[np.ndarray, np.ndarray]:
    """The episodes of a two-agent swap dataset that pass on the same side, and which agent
    gives way in each (0 or 1)."""
    state = data[keys.AGENTS, keys.OBSERVATION, keys.STATE]  # [F, 2, 2]
    if state.shape[1] != 2:
        raise ValueError(f"meetings need a two-agent swap, got {state.shape[1]} agents")
    episode = data[keys.EPISODE].numpy()
    ids = np.unique(episode)
    modes = np.array([swap_modes(*state[episode == e].numpy().transpose(1, 0, 2)) for e in ids])
    if not (modes >= 3).any():
        raise ValueError("no demonstration of the dataset passes on the same side")
    return ids[modes >= 3], np.where(np.isin(modes[modes >= 3], (3, 4)), 0, 1)


@torch.no_grad()
def plans_giving_way(policy, obs, yielder: np.ndarray, samples: int, seed: int) -> dict:
    """Teacher-forced at the start states ``obs``: per agent, the fraction of ``samples`` plans
    that give way when the demonstration has that agent give way / the other, and how decided
    its plans are (mean |2p − 1| over the start states: 1 = every plan agrees)."""
    policy.reset(seed=seed)
    many = obs.unsqueeze(0).expand(samples, obs.batch_size[0]).reshape(-1).clone()
    out = {}
    for i in range(2):
        plan = policy.plan_agents(many, [i])[i]  # [S·n, h', 2], agent i's own noise
        way = (plan[..., 1].abs() > YIELD_Y).any(-1).reshape(samples, -1).float().mean(0).numpy()
        out[f"tf_agent{i}_when_it_yields"] = float(way[yielder == i].mean())
        out[f"tf_agent{i}_when_other_yields"] = float(way[yielder != i].mean())
        out[f"tf_agent{i}_decisiveness"] = float(np.abs(2 * way - 1).mean())
    return out


@torch.no_grad()
def closed_loop_meetings(
    policy, data, t0: int, steps: int, repeats: int, samples: int, threshold: float, seed: int
) -> dict[str, float]:
    """The same-side demonstrations of ``data`` restarted from their states at ``t0`` and
    rolled out decentralized for ``steps`` steps (perfect tracking), ``repeats`` times each."""
    same, yielder = same_side_demos(data)
    episode, frame = data[keys.EPISODE].numpy(), data[keys.FRAME].numpy()
    rows = [np.flatnonzero((episode == e) & (frame == t0)) for e in same]
    if any(len(r) == 0 for r in rows):
        raise ValueError(f"start time {t0}: a same-side demonstration is shorter than that")
    obs = data[torch.from_numpy(np.concatenate(rows))]
    tf = plans_giving_way(policy, obs, yielder, samples, seed)
    policy.reset(seed=seed + 1)
    roll = obs.unsqueeze(0).expand(repeats, len(rows)).reshape(-1).clone()
    s = roll[keys.AGENTS, keys.OBSERVATION, keys.STATE].clone()  # [R·n, 2, 2]
    gap, far = (s[:, 0] - s[:, 1]).norm(dim=-1), s[..., 1].abs()
    for _ in range(steps):
        roll[keys.AGENTS, keys.OBSERVATION, keys.STATE] = s
        s = policy.select_action(roll)[keys.AGENTS, keys.ACTION].clone()
        gap = torch.minimum(gap, (s[:, 0] - s[:, 1]).norm(dim=-1))
        far = torch.maximum(far, s[..., 1].abs())
    gives_way = (far > YIELD_Y).float().mean(0)
    return {
        "meetings": len(rows) * repeats,
        "collided": float((gap < threshold).float().mean()),
        "agent0_gave_way": float(gives_way[0]),
        "agent1_gave_way": float(gives_way[1]),
        **tf,
    }


@torch.no_grad()
def next_waypoint_error(policy, data, n: int, seed: int) -> dict[str, float]:
    """Teacher-forced on ``n`` random frames of ``data``: the distance of each agent's first
    planned waypoint to its demonstrated next position (median, 90th percentile), beside the
    demonstrated step length (median)."""
    state, has_next = _states(data)
    rng = np.random.default_rng(seed)
    frames = torch.from_numpy(rng.choice(np.flatnonzero(has_next.numpy()), n, replace=False))
    policy.reset(seed=seed)
    plan = policy.predict_action_chunk(data[frames])[keys.AGENTS, keys.ACTION]  # [n, N, h, D]
    error = (plan[:, :, 0] - state[frames + 1]).norm(dim=-1).numpy()  # [n, N]
    step = (state[frames + 1] - state[frames]).norm(dim=-1).numpy()
    return {
        "error_median": float(np.median(error)),
        "error_p90": float(np.percentile(error, 90)),
        "step_median": float(np.median(step)),
    }


@torch.no_grad()
def along_track_bias(policy, data, t: int, seed: int) -> list[float]:
    """Per agent, the median signed error of its first waypoint along its demonstrated step
    (positive: the plan runs ahead), over every episode that has frames t and t + 1."""
    state, has_next = _states(data)
    frames = torch.nonzero((data[keys.FRAME] == t) & has_next).squeeze(1)
    if len(frames) == 0:
        raise ValueError(f"no episode has frames {t} and {t + 1}")
    policy.reset(seed=seed)
    plan = policy.predict_action_chunk(data[frames])[keys.AGENTS, keys.ACTION]  # [n, N, h, D]
    step = state[frames + 1] - state[frames]  # [n, N, D]
    length = step.norm(dim=-1, keepdim=True)
    along = ((plan[:, :, 0] - state[frames + 1]) * step / length.clamp(min=1e-9)).sum(-1)
    moving = length.squeeze(-1) > 1e-6
    return [
        round(float(along[moving[:, i], i].median()), 3) if moving[:, i].any() else float("nan")
        for i in range(along.shape[1])
    ]


def _states(data) -> tuple[torch.Tensor, torch.Tensor]:
    """States ``[F, N, D]`` and whether frame f + 1 is in the same episode ``[F]``."""
    episode = data[keys.EPISODE]
    has_next = torch.zeros_like(episode, dtype=torch.bool)
    has_next[:-1] = episode[1:] == episode[:-1]
    return data[keys.AGENTS, keys.OBSERVATION, keys.STATE], has_next


def transport_costs(generated: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """The cost each generated trajectory ``(n, T, 2)`` carries in the exact EMD to
    ``reference`` (their mean is the EMD)."""
    cost = frechet_matrix(generated, reference)
    n, m = cost.shape
    plan = ot.emd(np.full(n, 1.0 / n), np.full(m, 1.0 / m), cost)
    return (plan * cost).sum(1) * n


def emd_by_mode(arrays: list[np.ndarray], reference: np.ndarray) -> dict:
    """Per agent, each array's EMD and the pooled costs split by swap mode: the mode's share of
    the episodes (and of the reference), its mean cost and its contribution (share × mean
    cost; the contributions sum to the pooled EMD)."""
    costs, modes = {0: [], 1: []}, []
    for trajs in arrays:
        trajs = np.asarray(trajs, dtype=np.float64)
        if trajs.ndim != 4 or trajs.shape[1] != 2 or trajs.shape[-1] != 2:
            raise ValueError(f"expected (episodes, 2, T, 2) paths, got {trajs.shape}")
        for a in (0, 1):
            costs[a].append(transport_costs(trajs[:, a], reference[:, a]))
        modes.append(swap_modes(trajs[:, 0], trajs[:, 1]))
    modes = np.concatenate(modes)
    ref_share = np.bincount(swap_modes(reference[:, 0], reference[:, 1]), minlength=7)[1:]
    out = {"emd": {a: [float(c.mean()) for c in costs[a]] for a in (0, 1)}, "modes": {}}
    for a in (0, 1):
        c = np.concatenate(costs[a])
        out["modes"][a] = [
            {
                "mode": m,
                "reference_share": float(ref_share[m - 1] / len(reference)),
                "share": float((modes == m).mean()),
                "mean_cost": float(c[modes == m].mean()) if (modes == m).any() else float("nan"),
                "contribution": float(c[modes == m].sum() / len(c)),
            }
            for m in range(1, 7)
        ]
    return out
