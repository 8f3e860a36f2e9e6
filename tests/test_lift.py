"""Two-arm lift in robosuite: specs, rotations, the scripted expert, and the success rules."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
import torch
from conftest import TINY, cli, needs_renderer, recipe
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from scipy.spatial.transform import Rotation
from torchrl.envs.utils import check_env_specs

from mimicd.collect import collect
from mimicd.config import CollectConfig
from mimicd.data import load
from mimicd.envs.experts import make_expert
from mimicd.envs.lift import (
    GRASP_ORIENTATION,
    LiftConfig,
    LiftEnv,
    arm_poses,
    matrix_from_rot6d,
    rot6d_from_matrix,
)
from mimicd.envs.lift_expert import MODES, ExpertConfig, LiftExpert
from mimicd.metrics import LiftRules, lift_success, swing_intents


@pytest.fixture(scope="module")
def env():
    env = LiftEnv(LiftConfig())
    yield env
    env.close()


def test_check_env_specs_homogeneous_and_heterogeneous(env):
    check_env_specs(env)
    td = env.reset()
    assert td["agents", "observation", "state"].shape == (2, 10)
    assert td["observation", "environment_state"].shape == (6,)
    start = td["observation", "environment_state"].clone()
    assert torch.equal(td["observation", "environment_start"], start)
    td["agents", "action"] = td["agents", "observation", "state"].clone()
    td["agents", "action"][:, 2] += 0.05  # move both arms up: the pot stays, its start too
    for _ in range(3):
        td = env.step(td)["next"]
        td["agents", "action"] = td["agents", "observation", "state"].clone()
    assert torch.equal(td["observation", "environment_start"], start)
    again = env.reset()  # a new placement: a new start
    assert torch.equal(
        again["observation", "environment_start"], again["observation", "environment_state"]
    )
    assert not torch.equal(again["observation", "environment_start"], start)
    mixed = LiftEnv(LiftConfig(rotation=("6d", "none"), steps=6))
    try:
        check_env_specs(mixed)
        td = mixed.reset()
        assert "agents" not in td.keys()
        assert td["agent_0", "observation", "state"].shape == (10,)
        assert td["agent_1", "observation", "state"].shape == (4,)
        assert mixed.full_action_spec["agent_1", "action"].shape == (4,)
    finally:
        mixed.close()


def test_rot6d_round_trip_and_projection():
    mats = Rotation.random(50, random_state=0).as_matrix()
    assert np.allclose(matrix_from_rot6d(rot6d_from_matrix(mats)), mats, atol=1e-9)
    noisy = rot6d_from_matrix(mats) + np.random.default_rng(0).normal(0, 0.2, (50, 6))
    out = matrix_from_rot6d(noisy)  # any 6 numbers give a proper rotation
    assert np.allclose(out @ np.swapaxes(out, -1, -2), np.eye(3), atol=1e-9)
    assert np.allclose(np.linalg.det(out), 1.0)


def test_seed_fixes_the_pot_placement_and_holding_keeps_the_pose(env):
    env.set_seed(7)
    a = env.reset()["scene", "pot_pos"]
    env.set_seed(8)
    b = env.reset()["scene", "pot_pos"]
    env.set_seed(7)
    td = env.reset()
    assert torch.equal(td["scene", "pot_pos"], a) and not torch.equal(a, b)
    assert abs(float(a[0]) - 0.3) <= 0.05 + 1e-6 and abs(float(a[1])) <= 0.05 + 1e-6
    state = td["agents", "observation", "state"].clone()
    # the arms start in the home orientation [[0,1,0],[1,0,0],[0,0,-1]] (joint noise aside)
    home = matrix_from_rot6d(state[:, 3:9].numpy())
    assert np.allclose(home[:, :, :2], [[[0, 1], [1, 0], [0, 0]]] * 2, atol=0.1)
    for _ in range(10):  # commanding the measured pose holds the arms still
        td["agents", "action"] = state
        td = env.step(td)["next"]
    drift = td["agents", "observation", "state"][:, :3] - state[:, :3]
    assert float(drift.abs().max()) < 0.01


# -- the success rules on constructed episodes ----------------------------------------------
def _episode(t=120, side=+1.0):
    """A clean episode: grasp at 10, lift by 30, pass the box at x = 0 on ``side`` (y sign) at
    60, set down at (−0.3, 0) by 100, let go at 105."""
    s = np.linspace(0, 1, t)
    x = np.interp(s, [0, 0.25, 0.75, 1], [0.3, 0.3, -0.3, -0.3])
    y = np.interp(s, [0, 0.25, 0.5, 0.75, 1], [0, 0, 0.2 * side, 0, 0])
    h = np.interp(np.arange(t), [0, 10, 30, 80, 100, t], [0, 0, 0.2, 0.2, 0.0, 0.0])
    upright = np.tile([0.0, 0.0, 0.0, 1.0], (t, 1))
    grasp = np.zeros((t, 2), bool)
    grasp[10:105] = True
    eef = np.stack([np.c_[x, y - 0.2, h + 0.9], np.c_[x, y + 0.2, h + 0.9]], 1)
    return {
        "pot_pos": np.c_[x, y, h + 0.87],
        "pot_quat": upright.copy(),
        "pot_height": h,
        "box_pos": np.tile([0.0, 0.0, 0.975], (t, 1)),
        "box_quat": upright.copy(),
        "eef_pos": eef,
        "grasping": grasp,
    }


def test_lead_nudge_leans_the_leader_alone_while_the_pot_rises(env):
    env.set_seed(3)
    env.reset()
    cfg = ExpertConfig(lead_nudge=0.05)
    rise = range(2, 2 + cfg.rise_waypoints)  # after the reach and the grasp
    swing_end = rise.stop + cfg.shift_waypoints - 1
    for mode, (side0, _) in MODES.items():
        plain, lead = LiftExpert(env, mode), LiftExpert(env, mode, cfg)
        plain.plan()
        lead.plan()
        assert len(lead.waypoints) == len(plain.waypoints)
        pairs = list(zip(lead.waypoints, plain.waypoints, strict=True))
        dx = np.array([a.pos[:, 0] - b.pos[:, 0] for a, b in pairs])
        dyz = [a.pos[:, 1:] - b.pos[:, 1:] for a, b in pairs]
        assert np.abs(dyz).max() == 0.0  # heights and the carry are the plain expert's
        assert np.abs(dx[:, 1]).max() == 0.0  # the follower moves as it would without the cue
        lean = dx[list(rise), 0]  # the leader leans its mode's way, up to the nudge
        assert np.all(np.sign(lean) == side0) and np.all(np.diff(np.abs(lean)) > 0)
        assert abs(lean[-1]) == pytest.approx(0.05)
        assert np.abs(dx[swing_end:, 0]).max() < 1e-12  # the same pass line, the same way back
    env.set_seed(3)
    env.reset()
    plain = LiftExpert(env, "pass near agent_0", ExpertConfig(lead_nudge=0.0))
    plain.plan()
    again = LiftExpert(env, "pass near agent_0")
    again.plan()
    assert all(
        np.array_equal(a.pos, b.pos) for a, b in zip(plain.waypoints, again.waypoints, strict=True)
    )
    with pytest.raises(ValueError, match=r"--expert\.lead_nudge: lift settings, not 'swap'"):
        CollectConfig(env="swap", expert=ExpertConfig(lead_nudge=0.05))
    with pytest.raises(ValueError, match="expert settings are the lift's, not 'swap'"):
        make_expert("swap", expert=ExpertConfig(lead_nudge=0.05))


def _plain_and_cued(env, cfg: ExpertConfig):
    """Per mode: the plain expert's and the cued expert's waypoint plans from seed 3's start."""
    env.set_seed(3)
    env.reset()
    for mode, (side0, _) in MODES.items():
        plain, cue = LiftExpert(env, mode), LiftExpert(env, mode, cfg)
        plain.plan()
        cue.plan()
        yield side0, plain, cue


def test_grasp_cue_shifts_the_leaders_whole_path_along_its_handle_by_the_mode(env):
    for side0, plain, cue in _plain_and_cued(env, ExpertConfig(grasp_cue=0.025)):
        assert len(cue.waypoints) == len(plain.waypoints)
        d = np.array([a.pos - b.pos for a, b in zip(cue.waypoints, plain.waypoints, strict=True)])
        assert np.abs(d[:, 1]).max() == 0.0  # the follower's path is the plain expert's
        assert np.abs(d[:, 0, [0, 2]]).max() == 0.0  # the leader's x and z too
        # from the reach to the release, the leader holds its handle 2.5 cm off centre, on the
        # mode's side: the two modes' grasps are 5 cm apart along the bar
        assert np.allclose(d[:, 0, 1], side0 * 0.025, rtol=0, atol=1e-12)
        assert [a.gripper for a in cue.waypoints] == [b.gripper for b in plain.waypoints]
    with pytest.raises(ValueError, match=r"--expert\.grasp_cue: lift settings, not 'road'"):
        CollectConfig(env="road", expert=ExpertConfig(grasp_cue=0.025))


def test_reach_cue_sends_the_leader_through_a_point_beside_its_handle_first(env):
    for side0, plain, cue in _plain_and_cued(env, ExpertConfig(reach_cue=0.1)):
        assert len(cue.waypoints) == len(plain.waypoints) + 1
        pre, rest = cue.waypoints[0], cue.waypoints[1:]
        grasp = plain.waypoints[0].pos
        # the leader 10 cm along its bar on the mode's side and 6 cm short of the handle; the
        # follower's first target is its handle already
        assert np.allclose(pre.pos[0] - grasp[0], (-0.06, side0 * 0.1, 0.0), atol=1e-12)
        assert np.array_equal(pre.pos[1], grasp[1]) and pre.gripper == -1.0
        assert all(np.array_equal(a.pos, b.pos) for a, b in zip(rest, plain.waypoints, strict=True))
        assert rest[0].tol == ExpertConfig().set_down_tol  # all the way in before closing


def test_start_hold_keeps_both_arms_still_first_and_alike_in_either_mode(env):
    cued = ExpertConfig(grasp_cue=0.025, reach_cue=0.1)
    held = replace(cued, start_hold=12)
    first_actions = []
    for _, _, hold in _plain_and_cued(env, held):
        here = np.stack([p for p, _ in arm_poses(env.scene)])  # seed 3's reset
        cue = LiftExpert(env, hold.mode, cued)
        cue.plan()
        first, rest = hold.waypoints[0], hold.waypoints[1:]
        # the hold is at the reset poses, open, for 12 steps, outside the grasp cue's shift
        assert np.array_equal(first.pos, here) and first.gripper == (-1.0, -1.0)
        assert first.hold == 12
        assert all(np.array_equal(a.pos, b.pos) for a, b in zip(rest, cue.waypoints, strict=True))
        actions = hold.act()
        assert np.allclose(actions[:, :3], here, atol=1e-12)  # no arm is sent anywhere yet
        first_actions.append(actions)
    assert np.array_equal(*first_actions)  # nothing in the first step shows the mode


def test_start_signal_closes_the_leaders_empty_gripper_in_one_mode_only(env):
    with pytest.raises(ValueError, match="set start_hold"):
        ExpertConfig(start_signal=True)
    with pytest.raises(ValueError, match="start_hold must be >= 0"):
        ExpertConfig(start_hold=-1)
    signalled = ExpertConfig(reach_cue=0.1, start_hold=12, start_signal=True)
    for side0, _, hold in _plain_and_cued(env, signalled):
        first = hold.waypoints[0]
        assert first.gripper == ((1.0 if side0 > 0 else -1.0), -1.0) and first.hold == 12
        # the signal is agent_0's gripper alone, and only the first step's target shows it
        grip = hold.act()[:, -1]
        assert list(grip) == [1.0 if side0 > 0 else -1.0, -1.0]
        assert hold.waypoints[1].gripper == -1.0  # open again on the way to the handle


def test_pass_shift_near_agent_0_widens_that_modes_swing_alone(env):
    wide = ExpertConfig(pass_shift_near_agent_0=0.28)
    for side0, plain, cue in _plain_and_cued(env, wide):
        d = np.array([a.pos - b.pos for a, b in zip(cue.waypoints, plain.waypoints, strict=True)])
        if side0 > 0:  # "pass near agent_1": the plain expert's plan, waypoint for waypoint
            assert np.abs(d).max() == 0.0
            continue
        assert np.abs(d[:, :, 1:]).max() == 0.0  # heights and the carry along y are unchanged
        # both arms swing 8 cm further, each along its own x, so the pot moves one way: the
        # leader draws back, the follower reaches out; start, way back and set-down unchanged
        far = np.abs(d[:, 0, 0]).argmax()
        assert d[far, 0, 0] == pytest.approx(-0.08) and d[far, 1, 0] == pytest.approx(0.08)
        assert np.allclose(d[:, 0, 0], -d[:, 1, 0], rtol=0, atol=1e-12)
        assert np.abs(d[0]).max() == 0.0 and np.abs(d[-6:]).max() < 1e-12
    with pytest.raises(ValueError, match=r"pass_shift_near_agent_0 must be in \(0, 0.4\]"):
        ExpertConfig(pass_shift_near_agent_0=0.0)
    with pytest.raises(ValueError, match=r"--expert\.pass_shift_near_agent_0: lift settings"):
        CollectConfig(env="swap", expert=ExpertConfig(pass_shift_near_agent_0=0.28))


def test_success_rules_on_a_clean_episode_and_each_failure():
    ok = lift_success(_episode())
    assert ok["lift"] and ok["overall"] and ok["side"] == "agent_1" and ok["drops"] == 0
    assert ok["time_to_lift"] == pytest.approx(np.argmax(np.arange(120) > 20) / 20, abs=0.1)
    assert lift_success(_episode(side=-1.0))["side"] == "agent_0"  # the other side
    assert ok["eef_spread"] == pytest.approx(0.0, abs=1e-12)  # the arms move as one

    split = _episode()  # mid-carry the arms pull apart (each chose its own side): 0.15 m
    split["eef_pos"][50:, 1, 1] += np.minimum(np.arange(70) * 0.01, 0.15)
    assert lift_success(split)["eef_spread"] == pytest.approx(0.15)
    never = _episode()
    never["pot_height"][:] = 0.0
    assert lift_success(never)["eef_spread"] is None

    dropped = _episode()  # let go at 50, 0.2 m up, far from the goal: the pot falls
    dropped["grasping"][50:] = False
    dropped["pot_height"][50:] = np.maximum(0.2 - 4.9 * (np.arange(70) / 20) ** 2, 0.0)
    r = lift_success(dropped)
    assert r["lift"] and r["drops"] == 1 and not r["overall"] and r["grasp_losses"] == 1

    missed = _episode()  # one arm's contact test fails mid-carry while the pot stays up
    missed["grasping"][50:104, 1] = False
    r = lift_success(missed)
    assert r["overall"] and r["drops"] == 0 and r["grasp_losses"] == ok["grasp_losses"] + 1

    set_aside = _episode()  # lowered gently, but onto the table before the far side
    set_aside["pot_height"][50:60] = np.linspace(0.2, 0.0, 10)
    set_aside["pot_height"][60:70] = 0.0
    r = lift_success(set_aside)
    assert r["drops"] == 1 and not r["overall"]

    at_goal = _episode()  # falls from 0.2 m onto the goal: a drop, though it lands there
    at_goal["pot_height"][82:100] = np.maximum(0.2 - 4.9 * (np.arange(18) / 20) ** 2, 0.0)
    r = lift_success(at_goal)
    assert r["drops"] == 1 and not r["overall"]
    assert lift_success(at_goal, LiftRules(max_descent=10.0))["overall"]  # a fall, not lowering

    tilted = _episode()
    tilted["pot_quat"][:] = Rotation.from_euler("x", 40, degrees=True).as_quat()
    r = lift_success(tilted)
    assert not r["lift"] and not r["overall"]

    knocked = _episode()
    knocked["box_quat"][70:] = Rotation.from_euler("y", 80, degrees=True).as_quat()
    r = lift_success(knocked)
    assert r["lift"] and not r["overall"] and r["box_tilt"] == pytest.approx(80, abs=0.01)

    short = _episode()  # set down before the far side: never passed the box
    short["pot_pos"][:, 0] = np.maximum(short["pot_pos"][:, 0], 0.1)
    r = lift_success(short)
    assert r["lift"] and r["side"] is None and not r["overall"]

    one_hand = _episode()
    one_hand["grasping"][:, 1] = False  # only one arm holds: never a lift
    assert not lift_success(one_hand)["lift"]

    low = _episode()
    low["pot_height"] = np.minimum(low["pot_height"], 0.09)
    assert not lift_success(low)["lift"]
    assert lift_success(low, LiftRules(lift_height=0.05))["lift"]


@needs_renderer
def test_offscreen_camera_renders_the_scene():
    cam = LiftEnv(LiftConfig(camera="frontview", image_size=64, steps=4))
    try:
        check_env_specs(cam)
        pixels = cam.reset()["pixels"]
        assert pixels.shape == (64, 64, 3) and pixels.dtype == torch.uint8
        assert float(pixels.float().std()) > 5.0  # a scene, not a blank frame
        red = (pixels[..., 0].int() - pixels[..., 1:].int().amax(-1)) > 60
        assert int(red.sum()) > 10  # the red box is in view
    finally:
        cam.close()


@needs_renderer
def test_collected_lift_demo_loads_and_replays_bit_identically(tmp_path, capsys):
    out = tmp_path / "lift"
    summary = collect(CollectConfig("lift", 1, out, progress=False))
    assert summary.episodes == 1 and summary.tasks == {"pass near agent_1": 1}
    td = load(out)
    assert td["agents", "observation", "state"].shape == (700, 2, 10)
    assert td["agents", "action"].shape == (700, 2, 10)
    assert td["observation", "environment_state"].shape == (700, 6)
    grip = td["agents", "action"][:, 0, -1]
    assert set(grip.unique().tolist()) == {-1.0, 1.0}  # open, closed, open
    log = json.loads((out / "meta/mimicd_collect.jsonl").read_text().splitlines()[0])
    info = log["info"]  # the expert's episode, as the success rules scored it
    assert info["side"] == "agent_1" and info["drops"] == 0 and info["goal_distance"] < 0.05
    assert 5.0 < info["time_to_lift"] < 15.0
    # the grasp orientation is held (within 10°: the loaded wrists sway) while the pot is carried
    rot = matrix_from_rot6d(td["agents", "action"][200:400, :, 3:9].numpy())
    angle = Rotation.from_matrix(rot.reshape(-1, 3, 3)) * GRASP_ORIENTATION.inv()
    assert float(np.degrees(angle.magnitude()).max()) < 10.0
    stock = LeRobotDataset("local/lift", root=out)  # the stock reader, offline
    assert stock.num_episodes == 1 and stock[0]["observation.state.agent_0"].shape == (10,)
    # the replay of a prefix (in process: a subprocess costs its imports again; the whole
    # episode would cost another 700 simulated steps)
    replay = recipe("recipes/replay.py")
    video = tmp_path / "replay.mp4"
    cfg = replay["ReplayConfig"](dataset=str(out), episode=0, out=video, size=64, fps=1, frames=150)
    replay["main"](cfg)
    printed = capsys.readouterr().out
    assert "150 states, 8 filmed; largest state difference from the record 0.00e+00" in printed
    assert video.stat().st_size > 5_000
    with pytest.raises(ValueError, match=r"episodes 0\.\.0"):
        replay["main"](replay["ReplayConfig"](dataset=str(out), episode=5))
    # resuming with other settings is refused before anything is written
    before = sorted(p.relative_to(out) for p in out.rglob("*"))
    with pytest.raises(
        ValueError, match=r"lift\.steps 700 -> 800, expert\.lead_nudge 0\.0 -> 0\.05"
    ):
        collect(
            CollectConfig(
                "lift",
                2,
                out,
                resume=True,
                progress=False,
                lift=LiftConfig(steps=800),
                expert=ExpertConfig(lead_nudge=0.05),
            )
        )
    assert sorted(p.relative_to(out) for p in out.rglob("*")) == before
    assert load(out)["agents", "action"].shape == (700, 2, 10)


@pytest.mark.parametrize("other_states", [True, False])
def test_lift_heads_plan_only_from_their_observation_function(tmp_path, other_states):
    """MIMIC-D's arm sees its own pose, the other arm's pose and the handles (now and at the
    start); Vanilla's sees its own pose and the handles. Each plan is bit-identical when
    anything else changes."""
    from conftest import random_episode

    from mimicd.config import (
        AgentObservationConfig,
        MultiAgentDiffusionConfig,
        MultiAgentPolicyConfig,
    )
    from mimicd.data import MultiAgentDatasetWriter, compute_stats
    from mimicd.envs.lift_expert import LiftDemonstrator
    from mimicd.policy import make_policy

    spec = LiftDemonstrator().spec
    rng = np.random.default_rng(0)
    with MultiAgentDatasetWriter.create(tmp_path / "ds", spec, tasks=list(MODES)) as w:
        for i, n in enumerate((30, 26)):
            ep = random_episode(spec, n, rng)
            w.add_episode(
                ep["state"],
                ep["action"],
                task=list(MODES)[i % 2],
                environment_state=ep["environment_state"],
            )
    data = load(tmp_path / "ds")
    cfg = MultiAgentPolicyConfig(
        method="diffusion",
        observation=AgentObservationConfig(
            other_states=other_states, environment_state=True, environment_start=True
        ),
        diffusion=MultiAgentDiffusionConfig(horizon=6, network=TINY),
    )
    torch.manual_seed(0)
    policy = make_policy(cfg, spec, compute_stats(data), data)
    for p in policy.parameters():  # a trained-looking net, not the zero init
        p.data.add_(0.05 * torch.randn_like(p))
    policy.eval()
    obs = data[:4]
    start = data["observation", "environment_state"][0]
    obs["observation", "environment_start"] = start.expand(4, -1).clone()

    def plan(td, i):
        with torch.no_grad():
            return policy.plan(i, td, torch.Generator().manual_seed(7))

    for i in range(2):
        base = plan(obs, i)
        moved = obs.clone()
        moved["agents", "action"] += 1.0  # never observed
        moved["agents", "observation", "state"][:, 1 - i] += 0.5  # the other arm
        assert torch.equal(plan(moved, i), base) != other_states
        moved = obs.clone()
        moved["agents", "action"] += 1.0
        assert torch.equal(plan(moved, i), base)
        moved["observation", "environment_state"] += 0.1  # the handles: seen by both
        assert not torch.equal(plan(moved, i), base)
        moved = obs.clone()
        moved["observation", "environment_start"] += 0.1  # the pot's start: seen by both
        assert not torch.equal(plan(moved, i), base)
    with pytest.raises(KeyError, match=r"observation\.environment_start"):
        plan(data[:4], 0)  # dataset frames alone do not carry the episode's start


def test_shipped_lift_demos_lift_and_carry_the_pot_in_both_modes():
    from pathlib import Path

    from mimicd.data import read_info

    root = Path(__file__).resolve().parents[1] / "datasets/lift_expert"
    info = read_info(root)
    td = load(root)  # the seal is checked
    assert info.num_episodes == 100 and set(info.episode_lengths) == {700}
    tasks = list(MODES)
    counts = torch.bincount(td["task"][td["frame"] == 0], minlength=2).tolist()
    assert counts == [50, 50] and list(info.tasks) == tasks
    handles = td["observation", "environment_state"].view(100, 700, 2, 3)  # world frame
    grip = td["agents", "action"][..., -1].view(100, 700, 2)
    rise = handles[..., 2].amax(1) - handles[:, 0, :, 2]  # [E, 2]
    assert float(rise.min()) > 0.10  # both handles lifted in every demo
    start, end = handles[:, 0].mean(1), handles[:, -1].mean(1)  # pot centre between handles
    assert torch.allclose(end[:, 0], -start[:, 0], atol=0.03)  # carried across the box
    assert torch.allclose(end[:, 1], start[:, 1], atol=0.03)
    # the side of the box the pot passed (its y where it crosses x = 0) is the mode's side
    middle = handles.mean(2)  # [E, T, 3]
    crossing = (middle[..., 0] < 0).int().argmax(1)
    y = middle[torch.arange(100), crossing, 1]
    mode = td["task"][td["frame"] == 0]
    side = {tasks.index("pass near agent_0"): -1, tasks.index("pass near agent_1"): 1}
    assert all(float(y[e]) * side[int(mode[e])] > 0.05 for e in range(100))
    closes = (grip[:, 1:] > 0) & (grip[:, :-1] < 0)
    opens = (grip[:, 1:] < 0) & (grip[:, :-1] > 0)
    assert bool((closes.sum(1) == 1).all() and (opens.sum(1) == 1).all())  # one grasp each
    # each arm's own commands mean the mode's side, both at the swing (within 0.1 s), no flip
    x = td["agents", "action"][..., 0].view(100, 700, 2).numpy()
    for e in range(100):
        meant = swing_intents(x[e], grip[e].numpy(), fps=20.0)
        mine = tasks[int(mode[e])].removeprefix("pass near ")
        assert meant["intent"] == [mine, mine] and meant["intent_flips"] == [0, 0], (e, meant)
        assert abs(meant["intent_time"][0] - meant["intent_time"][1]) <= 0.1 + 1e-9


def test_swing_intents_tell_a_split_a_flip_and_no_swing():
    """Constructed commands: the side each arm meant, when, and its changes of mind."""
    t = np.arange(40)
    grip = np.where((t >= 5) & (t < 35), 1.0, -1.0)[:, None].repeat(2, 1)  # hold 5..34
    line = np.array([0.60, 0.62])
    ramp = np.clip((t - 10) / 10, 0, 1)[:, None] * 0.2  # a 0.2 m swing from step 10 to 20
    x = line + np.array([1.0, -1.0]) * ramp  # agent_0 out, agent_1 in: agent_1's side, both
    x[:5] = 0.3  # the reach, before the grasp, is not a swing
    x[35:] = line - 0.08  # nor is the retreat after the release
    meant = swing_intents(x, grip, fps=4.0)
    assert meant["intent"] == ["agent_1", "agent_1"] and meant["intent_flips"] == [0, 0]
    assert meant["intent_time"] == [3.25, 3.25]  # step 13: 0.06 m > 0.05 out of the line
    split = line + np.array([1.0, 1.0]) * ramp  # both reach out: each the other's side
    split[:5] = 0.3
    assert swing_intents(split, grip, fps=4.0)["intent"] == ["agent_1", "agent_0"]
    flip = x.copy()
    flip[25:35, 1] = line[1] + 0.1  # agent_1 turns round: agent_0's side
    meant = swing_intents(flip, grip, fps=4.0)
    assert meant["intent"] == ["agent_1", "agent_1"] and meant["intent_flips"] == [0, 1]
    still = swing_intents(np.full((40, 2), 0.6), grip, fps=4.0)
    assert still == {"intent": [None, None], "intent_time": [None, None], "intent_flips": [0, 0]}
    never = swing_intents(x, -np.ones_like(grip))  # never grasped: no line, no intent
    assert never["intent"] == [None, None]
    with pytest.raises(ValueError, match=r"\[T, 2\]"):
        swing_intents(x[:, :1], grip[:, :1])


# one placement of 10 control steps, in the main process, nothing filmed
TINY_LIFT = {"placements": 1, "workers": 1, "control_steps": 10, "videos": 0}
TINY_LIFT_EVALUATION = [x for k, v in TINY_LIFT.items() for x in (f"--lift.{k}", v)]  # its flags


@needs_renderer
def test_lift_evaluation_runs_held_out_placements_decentralized(tmp_path, capsys, monkeypatch):
    """A (barely trained) policy runs the lift evaluation end to end: its placements are checked
    against the demos' seeds, an episode is a pure function of (placement, seed), the worker
    processes give the same episodes as the main process, and the table, records and video are
    written."""
    from pathlib import Path

    from mimicd.config import EnvRolloutConfig, LiftEvalConfig
    from mimicd.data.provenance import collected_seeds
    from mimicd.lift_evaluation import (
        check_held_out,
        episode_seed,
        evaluate_lift,
        lift_episode,
        scene_config,
        training_datasets,
    )
    from mimicd.policy import load_policy

    root = Path(__file__).resolve().parents[1] / "datasets/lift_expert"
    code, _, err = cli(  # trains MIMIC-D and BC on the shipped demos, 5x subsampled, evaluates
        "recipes/reproduce.py",
        "--env",
        "lift",
        "--methods",
        "mimicd,bc",
        "--overrides",
        "--train.steps 4 --policy.diffusion.network.width 32 "
        "--policy.diffusion.network.obs_token_width 16 --train.compile false",
        *("--seeds", 0, *TINY_LIFT_EVALUATION, "--out", tmp_path / "runs"),
        *("--progress", "false"),
        capsys=capsys,
    )
    assert code == 0, err
    text = (tmp_path / "runs/lift/results.md").read_text()
    assert "| mimicd (lift_expert) | 1 | 1 |" in text and "| bc (lift_expert) | 1 | 1 |" in text
    assert "1 held-out pot placements" in text, text
    run_dir = tmp_path / "runs/lift/lift_expert-mimicd"
    assert (run_dir / "eval/episodes.jsonl").exists()
    demo_seed = json.loads((root / "meta/mimicd_collect.jsonl").read_text().splitlines()[0])
    assert int(demo_seed["seed"]) in collected_seeds(root)
    with pytest.raises(ValueError, match="used to collect the training demos"):
        check_held_out([0, int(demo_seed["seed"])], [root])

    cfg = LiftEvalConfig(placements=2, workers=2, control_steps=30, videos=1, video_size=64)
    policy, run = load_policy(run_dir)
    (trained_on,) = training_datasets(run)
    scene = scene_config(run, cfg, trained_on)
    assert (scene.steps, scene.control_steps, scene.pot_range) == (6, 5, 0.05)
    # without --lift.control_steps an episode is as long as the demos' (their card says)
    longer = tmp_path / "longer_demos/meta"
    longer.mkdir(parents=True)
    card = {"provenance": {"collect": {"config": {"lift": {"steps": 800}}}}}
    (longer / "mimicd_card.json").write_text(json.dumps(card))
    lengths = [scene_config(run, LiftEvalConfig(), d).steps for d in (root, longer.parent, None)]
    assert lengths == [700 // 5, 800 // 5, 700 // 5]
    sim = LiftEnv(scene, offscreen=True)
    try:
        a, _ = lift_episode(policy, sim, cfg.first_placement, 1)
        b, _ = lift_episode(policy, sim, cfg.first_placement, 1)
        c, _ = lift_episode(policy, sim, cfg.first_placement + 1, 1)
    finally:
        sim.close()
    timing = ("plan_seconds", "seconds")
    assert {k: v for k, v in a.items() if k not in timing} == {
        k: v for k, v in b.items() if k not in timing
    }
    assert a["start"] != c["start"]  # another placement
    assert len(a["intent"]) == 2 and len(a["intent_flips"]) == 2  # the side each arm meant
    # every episode draws its own noise: per (seed, placement), not per seed
    drawn = {
        episode_seed(s, p)
        for s in (0, 1, 2)
        for p in range(cfg.first_placement, cfg.first_placement + 20)
    }
    assert len(drawn) == 60 and episode_seed(1, 7) == episode_seed(1, 7)

    out = tmp_path / "eval"
    ev = evaluate_lift(str(run_dir), [1, 2], cfg, EnvRolloutConfig(progress=False), out=out)
    assert len(ev.episodes) == 4 and [r["episodes"] for r in ev.results["mimicd"]] == [2, 2]
    first = next(e for e in ev.episodes if e["placement"] == a["placement"] and e["seed"] == 1)
    assert first["start"] == a["start"] and first["goal_distance"] == a["goal_distance"]
    assert all(e["nearest_demo"] > 0 for e in ev.episodes)  # a held-out start
    assert Path(ev.info["demos"]).resolve() == root and ev.warnings() == []
    assert (out / "videos" / f"placement{cfg.first_placement}_seed1.mp4").stat().st_size > 1000
    assert len(list((out / "videos").iterdir())) == 1

    from mimicd.card_check import check_card
    from mimicd.export import export
    from mimicd.pretrained import CARD

    folder = export(run_dir, tmp_path / "pretrained")  # a shipped-model folder, and its card
    evaluate = recipe("recipes/evaluate.py")  # in process: a subprocess costs its imports again
    capsys.readouterr()
    evaluate["main"](
        evaluate["EvaluateConfig"](
            checkpoint=str(folder),
            seeds="0",
            lift=LiftEvalConfig(**TINY_LIFT),
            rollout=EnvRolloutConfig(progress=False),
            out=str(tmp_path / "recipe"),
            card=True,
        )
    )
    printed = capsys.readouterr().out
    assert "| mimicd | 1 | 1 |" in printed, printed
    records = (tmp_path / "recipe/episodes.jsonl").read_text().splitlines()
    assert len(records) == 1 and json.loads(records[0])["placement"] == 1_000_000
    card = (folder / CARD).read_text()
    assert "1 held-out pot placements" in card and "--lift.control_steps 10" in card
    assert check_card(folder, echo=lambda *_: None).differences == []  # the card again

    # the paper's protocol, as a diagnostic: the training demos' own placements, never a card
    own = evaluate_lift(
        str(folder),
        [0],
        LiftEvalConfig(**TINY_LIFT, demo_placements=True),
        EnvRolloutConfig(progress=False),
    )
    (episode,) = own.episodes
    assert episode["placement"] == int(demo_seed["seed"]) and episode["nearest_demo"] < 1e-6
    assert episode["demo_side"] == demo_seed["info"]["side"]
    (said,) = own.warnings()
    assert "training demos' own" in said and "not held out" in said
    with pytest.raises(ValueError, match="--card true records held-out results"):
        evaluate["main"](
            evaluate["EvaluateConfig"](
                checkpoint=str(folder),
                lift=LiftEvalConfig(**TINY_LIFT, demo_placements=True),
                card=True,
            )
        )
    with pytest.raises(ValueError, match="record the seeds of 100"):
        evaluate_lift(
            str(folder),
            [0],
            LiftEvalConfig(placements=101, demo_placements=True),
            EnvRolloutConfig(progress=False),
        )

    # the folder evaluated where its training demos' path does not resolve: said, not silent
    monkeypatch.chdir(tmp_path)
    away = evaluate_lift(
        str(folder), [0], LiftEvalConfig(**TINY_LIFT), EnvRolloutConfig(progress=False)
    )
    assert away.info["demos"] is None and "nearest_demo" not in away.episodes[0]
    (said,) = away.warnings()
    assert f"training demos ({run.dataset}) are not at hand" in said and "not checked" in said


def test_demo_sides_marks_a_start_demonstrated_on_both_sides(tmp_path):
    import shutil
    from pathlib import Path

    from mimicd.data import seal
    from mimicd.data.lerobot_io import LOG_PATH
    from mimicd.lift_evaluation import demo_sides

    root = tmp_path / "demos"
    shutil.copytree(Path(__file__).resolve().parents[1] / "datasets/lift_expert", root)
    lines = [json.loads(x) for x in (root / LOG_PATH).read_text().splitlines()]
    plain = demo_sides(root)
    assert len(plain) == len(lines) and set(plain.values()) == {"agent_0", "agent_1"}
    lines[1]["seed"] = lines[0]["seed"]  # a paired start: episodes 0 and 1, one per side
    assert lines[0]["info"]["side"] != lines[1]["info"]["side"]
    (root / LOG_PATH).write_text("".join(json.dumps(r) + "\n" for r in lines))
    seal(root)  # an edit on purpose: the checksums accept it
    paired = demo_sides(root)
    assert paired[lines[0]["seed"]] == "both" and len(paired) == len(lines) - 1
    assert next(iter(paired)) == lines[0]["seed"]  # collection order kept
