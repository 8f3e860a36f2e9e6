"""Swap and road environments: specs, dynamics, reported distances and collisions, rendering."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.envs.utils import check_env_specs

from mimicd.envs import make_env, task_config
from mimicd.envs.render import render_mp4, render_png
from mimicd.metrics import count_collisions

STATE = ("agents", "observation", "state")
GOAL = ("agents", "observation", "goal")
ACTION = ("agents", "action")


@pytest.mark.parametrize(
    ("env", "dynamics"), [("swap", "integrator"), ("road", "integrator"), ("road", "unicycle")]
)
def test_check_env_specs(env, dynamics):
    check_env_specs(make_env(env, 4, dynamics=dynamics))


def _reset_at(env, pos, goal=None):
    e, n = pos.shape[:2]
    obs = {"state": pos, "goal": pos if goal is None else goal}
    agents = TensorDict({"observation": obs}, batch_size=[e, n])
    return env.reset(TensorDict({"agents": agents}, batch_size=[e]))


def test_crafted_positions_give_hand_computed_distances_and_collisions():
    e = 100
    env = make_env("swap", e)
    idx = torch.arange(e, dtype=torch.float32)
    pos = torch.zeros(e, 2, 2)
    pos[:, 0] = torch.stack([torch.full((e,), 10.0), 3.505 + 0.01 * idx], -1)  # above the disc
    pos[:, 1] = pos[:, 0] + torch.stack([0.025 + 0.05 * idx, torch.zeros(e)], -1)  # d to the right
    td = _reset_at(env, pos)
    pair = td["agents", "pair_distance"]
    assert torch.allclose(pair[:, 0, 1], 0.025 + 0.05 * idx, atol=1e-5) and torch.equal(
        pair[:, 0, 0], torch.zeros(e)
    )
    obstacle = td["agents", "obstacle_distance"][:, 0, 0]
    assert torch.allclose(obstacle, 3.505 + 0.01 * idx, atol=1e-5)
    # hold position for the whole episode
    hold = TensorDictModule(lambda state: pos.clone(), in_keys=[STATE], out_keys=[ACTION])
    roll = env.rollout(99, policy=hold, tensordict=td, auto_reset=False)
    trajs = env.trajectories(roll)
    assert trajs.shape == (e, 2, 100, 2) and bool(roll["next", "truncated"][:, -1].all())
    # pairs closer than 2.7: 0.025 + 0.05·e < 2.7 for e = 0..53 (0.5: e = 0..9);
    # obstacle: 3.505 + 0.01·e < 3.9 for e = 0..39
    summary = env.summarize(trajs, thresholds=(2.7, 0.5), obstacle_radius=3.9)
    assert summary[2.7] == {"agent": 54, "obstacle": 40, "total": 54}
    assert summary[0.5] == {"agent": 10, "obstacle": 40, "total": 40}
    assert count_collisions(trajs.numpy(), 2.7)["obstacle"] == 0  # no obstacles given


def test_single_integrator_moves_at_most_max_step_toward_the_waypoint():
    env = make_env("swap", 3)
    pos = torch.tensor([[[0.0, 0.0], [20.0, 0.0]]]).repeat(3, 1, 1)
    td = _reset_at(env, pos)
    target = pos.clone()
    target[:, 0] += torch.tensor([[0.2, 0.0], [10.0, 0.0], [3.0, 4.0]])  # near, far, diagonal
    td["agents", "action"] = target
    out = env.step(td)["next"]
    moved = out[STATE] - pos
    assert torch.allclose(moved[0, 0], torch.tensor([0.2, 0.0]))  # reached
    assert torch.allclose(moved[1, 0], torch.tensor([0.51, 0.0]))  # clipped to the limit
    assert torch.allclose(moved[2, 0], torch.tensor([0.306, 0.408]), atol=1e-6)  # 0.51·(3, 4)/5
    assert torch.equal(moved[:, 1], torch.zeros(3, 2))  # agent 1 held its position
    assert torch.allclose(out["agents", "reward"][:, 1, 0], -(pos[:, 1] - pos[:, 1]).norm(dim=-1))


def test_unicycle_turns_within_its_rate_limit():
    env = make_env("road", 2, dynamics="unicycle")
    td = env.reset()
    heading0 = td["agents", "heading"].clone()
    pos = td[STATE]
    target = pos + torch.tensor([1.0, 0.0])  # due +x: agent 0 faces −y, agent 2 faces +x
    td["agents", "action"] = target
    out = env.step(td)["next"]
    turn = (out["agents", "heading"] - heading0).abs()
    assert float(turn.max()) <= 1.2 * 0.1 + 1e-6
    step = (out[STATE] - pos).norm(dim=-1)
    assert float(step.max()) <= 0.114 + 1e-6
    assert float(step[:, 2].min()) > 0.1  # aligned agent drives at the limit
    assert math.isclose(float(turn[0, 2]), 0.0, abs_tol=1e-6)


def test_reset_draws_the_configured_noise():
    env = make_env("road", 500, "paper", seed=3)
    starts = env.reset()[STATE]
    nominal = torch.tensor(task_config("road", "paper").starts)
    assert float((starts - nominal).abs().max()) <= 0.6
    d = (starts.unsqueeze(-2) - starts.unsqueeze(-3)).norm(dim=-1) + torch.eye(3) * 9
    assert float(d.min()) > 0.75 and float(nominal[1, 0]) == 0.75
    swap = make_env("swap", 2000, "paper", seed=1).reset()[STATE]
    noise = swap - torch.tensor(task_config("swap").starts)
    assert abs(float(noise.std()) - 0.4) < 0.02
    again = make_env("swap", 2000, "paper", seed=1).reset()[STATE]
    assert torch.equal(swap, again)


def test_render_png_and_mp4(tmp_path):
    cfg = task_config("swap")
    t = np.linspace(0, 1, 30)
    paths = np.stack(
        [
            np.stack([20 * t, 5 * np.sin(np.pi * t)], -1),
            np.stack([20 - 20 * t, -5 * np.sin(np.pi * t)], -1),
        ]
    )
    png = render_png(paths, cfg.scene, tmp_path / "ep.png", title="crafted")
    mp4 = render_mp4(paths, cfg.scene, tmp_path / "ep.mp4")
    assert png.stat().st_size > 10_000 and mp4.stat().st_size > 5_000
    import av

    with av.open(str(mp4)) as c:
        assert sum(1 for _ in c.decode(video=0)) == 30
