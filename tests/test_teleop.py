"""Teleop: the real recipe under a virtual X server (Xvfb), driven by xdotool key presses that
reach robosuite's keyboard listener (pynput), as a person's would; and the pieces in process."""

from __future__ import annotations

import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import REPO, needs_x

TIMEOUT = 120  # s, per wait: generous, a loaded 2-core machine imports robosuite slowly


@pytest.fixture(scope="module")
def display():
    """A virtual X server for this module: its DISPLAY (``.ci/run`` installs Xvfb, xdotool)."""
    if (mark := needs_x.mark).args[0]:
        pytest.skip(mark.kwargs["reason"])
    read, write = os.pipe()
    server = subprocess.Popen(
        ["Xvfb", "-displayfd", str(write), "-screen", "0", "1024x768x24", "-nolisten", "tcp"],
        pass_fds=(write,),
        stderr=subprocess.DEVNULL,
    )
    os.close(write)
    with os.fdopen(read) as f:
        number = f.readline().strip()
    assert number, "Xvfb did not start"
    yield f":{number}"
    server.terminate()
    server.wait()


class Operator:
    """``recipes/teleop.py`` in a subprocess, and a person at its keyboard (xdotool)."""

    def __init__(self, display: str, *args):
        self.env = {**os.environ, "DISPLAY": display, "HF_HUB_OFFLINE": "1"}
        self.proc = subprocess.Popen(
            [sys.executable, "recipes/teleop.py", *map(str, args)],
            cwd=REPO,
            env=self.env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        self.lines: queue.Queue[str] = queue.Queue()
        self.seen: list[str] = []
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()

    def _read(self):
        for line in self.proc.stdout:
            self.lines.put(line.rstrip("\n"))

    def wait_for(self, text: str | tuple[str, ...]) -> str:
        """The next output line that holds ``text`` (or any of several). A wait that fails (or
        is cut by the suite's timeout) kills the recipe, so a hung one cannot hold the suite."""
        try:
            return self._wait_for(text)
        except BaseException:
            self.proc.kill()
            raise

    def _wait_for(self, text: str | tuple[str, ...]) -> str:
        texts = (text,) if isinstance(text, str) else text
        deadline = time.time() + TIMEOUT
        while time.time() < deadline:
            try:
                line = self.lines.get(timeout=0.5)
            except queue.Empty:
                assert self.proc.poll() is None, "teleop exited:\n" + "\n".join(self.seen[-20:])
                continue
            self.seen.append(line)
            if any(t in line for t in texts):
                return line
        raise AssertionError(f"no {text!r} in time:\n" + "\n".join(self.seen[-20:]))

    def xdotool(self, *args):
        subprocess.run(["xdotool", *args], env=self.env, check=True)

    def key(self, name: str, then: str | tuple[str, ...] | None = None) -> str | None:
        self.xdotool("key", name)
        return self.wait_for(then) if then is not None else None

    def hold(self, name: str, seconds: float):
        self.xdotool("keydown", name)
        time.sleep(seconds)
        self.xdotool("keyup", name)

    def record(self, *holds: tuple[str, float], save: bool = True):
        """Enter, the key holds, then Enter (save) or x (discard). On a loaded machine the
        simulator may not have stepped twice during the holds; the recipe then refuses to save
        ("too short"), and the operator drives on and saves again, as a person would."""
        self.key("Return", then="RECORDING")
        for _ in range(3):
            for name, seconds in holds:
                self.hold(name, seconds)
            if not save:
                self.key("x", then="discarded")
                break
            if "saved episode" in self.key("Return", then=("saved episode", "too short")):
                break
        else:
            raise AssertionError("three tries, and every one too short to save")
        self.wait_for("ready (Enter records)")

    def quit(self) -> str:
        self.key("Escape")
        self.proc.wait(timeout=TIMEOUT)
        self.reader.join(timeout=TIMEOUT)
        while not self.lines.empty():
            self.seen.append(self.lines.get())
        assert self.proc.returncode == 0, "\n".join(self.seen[-30:])
        return "\n".join(self.seen)


def _episodes(root: Path):
    from mimicd.data import load

    td = load(root)
    return [td[td["episode"] == e] for e in td["episode"].unique().tolist()]


def test_lift_records_two_episodes_and_drops_the_discarded_one(display, tmp_path):
    out = tmp_path / "lift"
    op = Operator(display, "--env", "lift", "--out", out, "--steps", 400)
    op.wait_for("ready (Enter records)")
    # holds of 2 s: once in a CI run the simulator stalled for most of a 1.2 s hold, and the
    # episode saved two frames without motion
    op.record(("Down", 2.0))  # agent_0 reaches out: its base frame's +x
    op.record(("semicolon", 1.0), save=False)  # up: discarded
    op.key("equal")  # drive agent_1
    op.record(("Right", 2.0))  # agent_1's +y
    text = op.quit()
    assert "2 episodes (2 saved now, 1 discarded)" in text

    first, second = _episodes(out)
    a0 = first["agents", "action"][:, 0].numpy()  # [T, 10]
    steps = np.diff(a0[:, 0])
    assert (steps >= -1e-6).all() and a0[-1, 0] - a0[0, 0] > 0.005  # +x while held
    assert np.ptp(a0[:, 1:], axis=0).max() < 1e-6  # nothing else moved
    assert np.ptp(first["agents", "action"][:, 1].numpy(), axis=0).max() < 1e-6  # agent_1 held
    a1 = second["agents", "action"][:, 1].numpy()
    assert a1[-1, 1] - a1[0, 1] > 0.005 and np.ptp(a1[:, [0, 2]], axis=0).max() < 1e-6
    # the discarded episode raised agent_0's target: no saved episode did
    for ep in (first, second):
        z = ep["agents", "action"][:, 0, 2].numpy()
        assert z.max() - z[0] < 1e-6
    log = [json.loads(x) for x in (out / "meta/mimicd_collect.jsonl").read_text().splitlines()]
    assert [r["episode"] for r in log] == [0, 1]
    assert all(r["task"] == "pass near agent_1" and "lift" in r["info"] for r in log)

    # the recorded seed and actions replay the episode's states (the simulation is
    # deterministic, and every episode starts at a reset)
    from mimicd.envs.lift import LiftEnv, collected_config, rollout_states

    env = LiftEnv(collected_config(out))
    try:
        rollout = env.replay(log[0]["seed"], first["agents", "action"].numpy())
        states = rollout_states(rollout, ("agents", "observation", "state"))[:-1]
        np.testing.assert_allclose(states, first["agents", "observation", "state"], atol=1e-5)
    finally:
        env.close()


def test_swap_sigkill_keeps_saved_episodes_and_resume_continues(display, tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from mimicd.data import recover

    out = tmp_path / "swap"
    op = Operator(display, "--env", "swap", "--out", out, "--view", "true")
    op.wait_for("ready (Enter records)")
    op.record(("Right", 0.8))
    op.key("m", then="swap mode 2")  # the next episode's task
    op.record(("Up", 0.6))
    op.key("Return", then="RECORDING")  # the third episode: killed while it records
    op.hold("Left", 0.5)
    op.proc.send_signal(signal.SIGKILL)
    op.proc.wait()

    ds = LeRobotDataset("local/swap", root=out)  # as the kill left it: every save is flushed
    assert ds.num_episodes == 2
    assert recover(out) == 0  # nothing saved was waiting in mimicd's journal
    first, second = _episodes(out)
    x = first["agents", "action"][:, 0, 0].numpy()
    assert (np.diff(x) >= -1e-6).all() and x[-1] - x[0] > 0.5  # +x (right) while held
    y = second["agents", "action"][:, 0, 1].numpy()
    assert (np.diff(y) >= -1e-6).all() and y[-1] - y[0] > 0.5
    # a waypoint is the next state: the recorded action is where the agent went
    s = first["agents", "observation", "state"][:, 0].numpy()
    np.testing.assert_allclose(first["agents", "action"][:-1, 0].numpy(), s[1:], atol=1e-5)
    tasks = [ds.meta.episodes[i]["tasks"][0] for i in range(2)]
    assert tasks[0].startswith("swap mode 1") and tasks[1].startswith("swap mode 2")

    op = Operator(display, "--env", "swap", "--out", out, "--resume", "true", "--view", "false")
    op.wait_for("episode 2 | ")  # indices continue
    op.record(("Down", 0.5))
    assert "3 episodes (1 saved now" in op.quit()
    log = [json.loads(x) for x in (out / "meta/mimicd_collect.jsonl").read_text().splitlines()]
    assert [r["episode"] for r in log] == [0, 1, 2] and log[0]["info"]["mode"] in range(1, 7)


def test_a_person_beside_a_trained_policy(display, tmp_path, trained):
    """The person (keys) drives agent_0, the policy drives agent_1 from its own observation:
    agent_1's recorded actions are the policy's, re-planned from the recorded observations."""
    from mimicd.policy import MultiAgentPolicy

    out = tmp_path / "beside"
    run = trained.output_dir
    args = ("--env", "swap", "--out", out, "--policy", run, "--human", "agent_0", "--amp", "none")
    op = Operator(display, *args)
    op.wait_for("ready (Enter records)")
    op.record(("Right", 1.0))
    text = op.quit()
    assert "driving agent_0 + policy" in text and "'total':" in text  # scored

    (ep,) = _episodes(out)
    x = ep["agents", "action"][:, 0, 0].numpy()
    assert x[-1] - x[0] > 0.5  # the person's agent went right
    seed = json.loads((out / "meta/mimicd_collect.jsonl").read_text())["seed"]
    policy = MultiAgentPolicy.from_pretrained(run).eval()
    policy.reset(seed=seed)
    for t in range(ep.shape[0]):
        td = ep[t : t + 1].select(("agents", "observation"))
        (a,) = policy.select_agent_actions(td, [1])
        torch.testing.assert_close(a[0], ep["agents", "action"][t, 1], rtol=0, atol=1e-6)


def test_two_devices_record_one_episode_each_driving_its_own_agent(display, tmp_path):
    """agent_0 on the arrow keys and agent_1 on the second key set (wasd), held at the same
    time: one two-agent episode in which each agent went where its own keys sent it."""
    out = tmp_path / "two"
    devices = "agent_0=keyboard,agent_1=wasd"
    op = Operator(display, "--env", "swap", "--out", out, "--view", "false", "--devices", devices)
    op.wait_for("ready (Enter records)")
    op.key("Return", then="RECORDING")
    for _ in range(3):  # a loaded machine may step less than twice: drive on, as a person would
        op.xdotool("keydown", "Right", "keydown", "w")
        time.sleep(1.0)
        op.xdotool("keyup", "Right", "keyup", "w")
        if "saved episode" in op.key("Return", then=("saved episode", "too short")):
            break
    op.wait_for("ready (Enter records)")
    assert "driving agent_0 + agent_1 (a device each)" in op.quit()

    (ep,) = _episodes(out)
    first, second = ep["agents", "action"][:, 0].numpy(), ep["agents", "action"][:, 1].numpy()
    assert first[-1, 0] - first[0, 0] > 0.5 and abs(first[-1, 1] - first[0, 1]) < 1e-4  # right
    assert second[-1, 1] - second[0, 1] > 0.5 and abs(second[-1, 0] - second[0, 0]) < 1e-4  # up
    card = json.loads((out / "meta/mimicd_card.json").read_text())
    assert devices in card["provenance"]["collect"]["generator"]


def test_teleop_says_what_is_missing(monkeypatch):
    from conftest import recipe

    from mimicd.teleop.devices import require_display

    monkeypatch.delenv("DISPLAY", raising=False)
    with pytest.raises(RuntimeError, match=r"DISPLAY is not set.*xvfb-run"):
        require_display()
    config = recipe("recipes/teleop.py")["TeleopConfig"]
    with pytest.raises(ValueError, match="--policy and --human go together"):
        config(policy="models/swap_mimicd")
    with pytest.raises(ValueError, match="--camera records the lift only"):
        config(env="swap", camera="frontview")
    with pytest.raises(ValueError, match="give agent=device pairs"):
        config(devices="agent_0:keyboard")
    with pytest.raises(ValueError, match="names an agent twice"):
        config(devices="agent_0=keyboard,agent_0=wasd")
    with pytest.raises(ValueError, match="no --device, --policy"):
        config(devices="agent_0=keyboard,agent_1=wasd", device="spacemouse")
    from mimicd.teleop.session import check_devices

    with pytest.raises(ValueError, match=r"one device to each of the task's agents"):
        check_devices(["agent_0", "agent_1"], {"agent_0": object()}, None)


# -- in process --------------------------------------------------------------------------------
def test_spacemouse_state_maps_to_rates():
    from mimicd.teleop.devices import spacemouse_command

    state = {"dpos": [0.004, -0.02, 0.0], "raw_drotation": [0.01, -0.002, 0.004], "grasp": 1.0}
    c = spacemouse_command(state)
    np.testing.assert_allclose(c.translation, [0.5, -1.0, 0.0])  # x 125, clipped to [-1, 1]
    np.testing.assert_allclose(c.rotation, [-0.1, 0.5, -0.2])  # (pitch, roll, -yaw) x 50
    assert c.grasp is True and spacemouse_command(state, grasp=False).grasp is False


def test_held_keys_move_at_a_constant_rate(display, monkeypatch):
    monkeypatch.setenv("DISPLAY", display)
    from pynput.keyboard import Key, KeyCode

    from mimicd.teleop.devices import PLANE_MOTION_KEYS, keyboard_class, robots_standin

    kb = keyboard_class()(robots_standin(2), PLANE_MOTION_KEYS)
    try:
        kb.on_press(Key.right)
        kb.on_press(Key.right)  # X auto-repeat: still one held key, no event
        kb.on_press(Key.up)
        np.testing.assert_array_equal(kb.command().translation, [1, 1, 0])
        kb.on_press(Key.left)  # opposite keys cancel
        np.testing.assert_array_equal(kb.command().translation, [0, 1, 0])
        for key in (Key.right, Key.up, Key.left):
            kb.on_release(key)
        np.testing.assert_array_equal(kb.command().translation, [0, 0, 0])
        kb.on_press(Key.space)
        kb.on_press(KeyCode.from_char("="))
        kb.on_press(KeyCode.from_char("M"))  # shifted letters are the same key
        assert kb.poll() == ["grasp", "switch", "next_task"] and kb.poll() == []
        assert kb.active_robot == 1 and kb.grasp_states[0][0] is True
        assert kb.command().grasp is False  # agent_1's gripper is open
    finally:
        kb.close()


def test_coupled_arms_move_as_one_rigid_body():
    from mimicd.envs.lift import matrix_from_rot6d
    from mimicd.teleop.devices import Command
    from mimicd.teleop.drivers import LiftDriver

    d = LiftDriver()
    try:
        d.reset(0)

        def world():
            out = []
            for i in range(2):
                _, base_pos, base_rot, *_ = d.layout[i]
                a = d.hold_action(i)
                out.append((base_rot @ a[:3] + base_pos, base_rot @ matrix_from_rot6d(a[3:9])))
            return out

        before = world()
        turn = Command(np.array([0.3, -1.0, 0.5]), np.array([0.0, 0.0, 1.0]), True)
        for _ in range(10):
            moved = d.human_actions(0, turn, coupled=True)
        assert sorted(moved) == [0, 1] and all(a[-1] == 1.0 for a in moved.values())
        after = world()
        gap = [np.linalg.norm(w[0][0] - w[1][0]) for w in (before, after)]
        assert abs(gap[0] - gap[1]) < 1e-6  # the grasp offsets are kept (float32 actions)
        relative = [w[0][1].T @ w[1][1] for w in (before, after)]
        np.testing.assert_allclose(relative[0], relative[1], atol=1e-5)
        assert np.linalg.norm(after[0][0] - before[0][0]) > 0.01
        one = d.human_actions(1, Command(np.array([1.0, 0, 0]), np.zeros(3), False), False)
        assert list(one) == [1]  # one arm at a time: only the active one moves
    finally:
        d.close()


def test_scripted_and_teleoperated_episodes_stay_in_their_own_datasets(tmp_path):
    """Resuming is for more of the same: a teleop session does not append to a scripted
    collection, nor a scripted collection to a teleop dataset; the folder is left as it was."""
    from mimicd.collect import collect, collect_provenance
    from mimicd.config import CollectConfig
    from mimicd.teleop.drivers import PlanarDriver
    from mimicd.teleop.session import open_dataset

    scripted = tmp_path / "scripted"
    collect(CollectConfig("swap", 1, scripted, progress=False))
    before = sorted(p.relative_to(scripted) for p in scripted.rglob("*"))
    driver = PlanarDriver("swap")
    with pytest.raises(ValueError, match=r"holds scripted episodes \(SwapExpert\).*merge"):
        open_dataset(scripted, driver, "keyboard", 0, resume=True)
    assert sorted(p.relative_to(scripted) for p in scripted.rglob("*")) == before

    teleop = tmp_path / "teleop"
    open_dataset(teleop, driver, "keyboard", 0, resume=False).close()
    assert collect_provenance(teleop)["generator"] == "teleop (keyboard)"
    with pytest.raises(ValueError, match=r"holds teleoperated episodes \(teleop \(keyboard\)\)"):
        collect(CollectConfig("swap", 1, teleop, resume=True, progress=False))
