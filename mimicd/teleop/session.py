"""A teleoperation session: record episodes into a multi-agent LeRobot dataset, live.

A session holds one scene at a time. A fresh scene waits, paused at its reset state, until the
operator starts recording (Enter): from then on every control step is recorded and executed, in
real time, until the operator saves it (Enter again), discards it (x) or the episode reaches
its horizon (then it waits for save or discard). After a save or a discard the next scene is
drawn. So every recorded episode starts at a reset, and its seed and actions replay it
(``recipes/replay.py``).

Episode i's scenes are drawn from ``episode_seed(seed, i, r)`` (:mod:`mimicd.collect`), r
counting the scenes shown for it, and the seed of each saved episode is logged in
``meta/mimicd_collect.jsonl`` as the scripted collections log theirs. Frames go through
:class:`~mimicd.data.MultiAgentDatasetWriter`, flushed after every save: a session killed at
any point leaves every saved episode in a folder the stock ``LeRobotDataset`` opens
(``--resume true`` continues it with the next index; mimicd's own reader asks for
``mimicd.data.recover`` first, which completes the interrupted writing session).

With a policy (``policy`` and ``human``), the person drives one agent and the trained
decentralized policies drive every other agent, each from its own observation
(:meth:`~mimicd.policy.MultiAgentPolicy.select_agent_actions`); the episode is recorded and
scored the same way.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mimicd.data.lerobot_io import read_log, write_log
from mimicd.data.provenance import (
    TELEOP_GENERATOR,
    check_resumed_kind,
    collect_provenance,
    episode_seed,
)
from mimicd.data.writer import MultiAgentDatasetWriter
from mimicd.hardware import autocast


def open_dataset(out: Path, driver, device: str, seed: int, resume: bool):
    """The session's writer: a new dataset at ``out``, or the one there (``resume``), which
    must have been recorded from the same task."""
    out = Path(out)
    if out.exists() and not resume:
        raise FileExistsError(f"{out} already exists: pass --resume true to add to it")
    if resume and out.exists():
        made = collect_provenance(out)
        check_resumed_kind(out, made, teleoperated=True)
        if made.get("env") != driver.name:
            raise ValueError(
                f"{out} holds {made.get('env')!r} episodes; resume it with --env {made.get('env')}"
            )
        writer = MultiAgentDatasetWriter.resume(out)
        if writer.spec.cameras != driver.spec.cameras:
            writer.close()
            raise ValueError(
                f"{out} was recorded with other cameras; resume with the same --camera"
            )
        return writer
    card = {
        "description": f"Teleoperated {driver.name} demonstrations recorded with mimicd.",
        "provenance": {
            "collect": {
                "env": driver.name,
                "seed": seed,
                "generator": f"{TELEOP_GENERATOR} ({device})",
                "episode_seeds": "mimicd.collect.episode_seed(seed, episode, scene); each "
                "episode's seed is in meta/mimicd_collect.jsonl",
                "config": driver.config(),
            }
        },
        "license": "apache-2.0",
        "tags": ["mimic-d", driver.name, "teleop"],
    }
    return MultiAgentDatasetWriter.create(out, driver.spec, tasks=driver.tasks, card=card)


def check_pairing(driver, policy, human: str | None) -> None:
    """A policy comes with the agent the person drives, one of the task's agents, and the
    policy's agents are the task's."""
    names = driver.agent_names
    if (policy is None) != (human is None):
        raise ValueError("a policy needs --human (the agent the person drives), and back")
    if human is not None and human not in names:
        raise ValueError(f"--human must be one of {names}, got {human!r}")
    if policy is not None and list(policy.agents) != list(names):
        raise ValueError(
            f"the policy's agents {list(policy.agents)} are not the {driver.name} task's {names}"
        )


def check_devices(names: list[str], devices: dict, policy) -> None:
    """One device per agent: every agent of the task, none named twice, and no policy."""
    if policy is not None:
        raise ValueError("--devices drives every agent itself: leave out --policy and --human")
    if sorted(devices) != sorted(names):
        raise ValueError(
            f"--devices names {sorted(devices)}; give one device to each of the task's agents "
            f"{names}, e.g. {names[0]}=keyboard,{names[-1]}=wasd"
        )


@dataclass
class SessionSummary:
    root: Path
    episodes: int  # in the dataset at the end
    saved: list[int] = field(default_factory=list)  # indices saved by this session
    discarded: int = 0
    scores: list[dict] = field(default_factory=list)  # one per saved episode

    def __str__(self) -> str:
        return (
            f"{self.root}: {self.episodes} episodes ({len(self.saved)} saved now, "
            f"{self.discarded} discarded)"
        )


class Session:
    """The record / save / discard loop over a driver (:mod:`mimicd.teleop.drivers`).

    Args:
        driver: a ``PlanarDriver`` or ``LiftDriver``.
        writer: from :func:`open_dataset`.
        keyboard: the session keys (:func:`mimicd.teleop.devices.make_device`).
        device: what moves the agents (the keyboard, or a SpaceMouse): the active one.
        devices: instead, one device per agent, all driven at once (agent name -> device, every
            agent; :func:`mimicd.teleop.devices.make_devices`).
        seed: the base seed of the scenes.
        policy, human: the trained policy driving every agent but ``human`` (an agent name).
        view: called with the status line after every step (a window, or None).
        realtime: pace the steps at the driver's control rate (off: as fast as it runs).
        max_episodes: stop once this many episodes were saved in this session.
        amp: the policy's planning precision, ``"bf16"`` (autocast) or ``"none"`` (fp32). The
            policy plans between two steps: where that takes longer than a control period, the
            episode runs slower than real time (no step is skipped).
    """

    def __init__(
        self,
        driver,
        writer: MultiAgentDatasetWriter,
        keyboard,
        device,
        seed: int = 0,
        policy=None,
        human: str | None = None,
        view=None,
        realtime: bool = True,
        max_episodes: int | None = None,
        amp: str = "none",
        echo=print,
        devices: dict | None = None,
    ):
        self.driver, self.writer, self.keyboard, self.device = driver, writer, keyboard, device
        self.seed, self.policy, self.view, self.realtime = seed, policy, view, realtime
        self.max_episodes, self.echo = max_episodes, echo
        self.autocast = autocast(amp, "cpu")
        names = driver.agent_names
        check_pairing(driver, policy, human)
        self.human = None if human is None else names.index(human)
        self.robots = [i for i in range(len(names)) if i != self.human] if policy else []
        self.devices = None
        if devices is not None:
            check_devices(names, devices, policy)
            self.devices = {names.index(a): d for a, d in devices.items()}
        self.task = 0
        self.coupled = False
        self.state = "idle"
        self.scene_count = 0  # scenes drawn for the next episode index
        self.log_lines = read_log(writer.root, keep_below=writer.num_episodes)
        self.summary = SessionSummary(writer.root, writer.num_episodes)

    # -- scenes -----------------------------------------------------------------------------
    @property
    def scene_seed(self) -> int:
        return episode_seed(self.seed, self.writer.num_episodes, self.scene_count)

    def new_scene(self) -> None:
        self.current_seed = self.scene_seed
        self.scene_count += 1
        self.driver.reset(self.current_seed)
        if self.policy is not None:
            self.policy.reset(seed=self.current_seed)
        self.state = "idle"

    @property
    def active(self) -> int:
        return self.human if self.human is not None else self.keyboard.active_robot

    def status(self) -> str:
        d = self.driver
        what = {"idle": "ready (Enter records)", "recording": "RECORDING", "full": "FULL"}
        drive = d.agent_names[self.active] + (" + policy" if self.policy else "")
        drive += " (coupled)" if self.coupled else ""
        if self.devices is not None:
            drive = " + ".join(d.agent_names[i] for i in sorted(self.devices)) + " (a device each)"
        return (
            f"episode {self.writer.num_episodes} | task: {d.tasks[self.task]} | "
            f"{what[self.state]} t={d.count}/{d.steps - 1} | driving {drive}"
        )

    # -- events -----------------------------------------------------------------------------
    def handle(self, event: str) -> bool:
        """Apply one session event; False ends the session."""
        if event == "quit":
            return False
        if event == "record":
            if self.state == "idle":
                self.state = "recording"
            else:
                self.save()
        elif event == "discard" and self.state != "idle":
            self.writer.clear_episode()
            self.summary.discarded += 1
            self.echo(f"discarded the episode ({self.driver.count} steps)")
            self.new_scene()
        elif event == "new_scene" and self.state == "idle":
            self.new_scene()
        elif event == "next_task":
            self.task = (self.task + 1) % len(self.driver.tasks)
        elif event == "couple" and self.driver.coupled_mode and self.human is None:
            if self.devices is not None:  # each agent follows its own device
                return True
            self.coupled = not self.coupled
        else:
            return True
        self.echo(self.status())
        return True

    def save(self) -> None:
        if self.driver.count < 2:  # a dataset episode has at least 2 frames
            self.echo("too short to save (2 steps at least): drive, then Enter saves")
            return
        task = self.driver.tasks[self.task]
        score = self.driver.score()
        index = self.writer.save_episode(task=task)
        line = {"episode": index, "seed": self.current_seed, "attempts": 1, "task": task}
        self.log_lines.append(json.dumps(line | {"info": score}))
        write_log(self.writer.root, self.log_lines)
        self.writer.flush()  # complete on disk now: a kill from here on loses nothing saved
        self.summary.saved.append(index)
        self.summary.scores.append(score)
        self.echo(f"saved episode {index} ({self.driver.count} frames, {task}): {score}")
        self.scene_count = 0
        self.new_scene()

    # -- the loop ---------------------------------------------------------------------------
    def actions(self) -> list[np.ndarray]:
        d, n = self.driver, len(self.driver.agent_names)
        out = {i: d.hold_action(i) for i in range(n)}
        if self.devices is None:  # one device: the active agent (both arms, coupled)
            out.update(d.human_actions(self.active, self.device.command(), self.coupled))
        else:  # every agent its own device, all at once
            for i, device in sorted(self.devices.items()):
                out.update(d.human_actions(i, device.command(), False))
        if self.robots:
            with self.autocast:
                planned = self.policy.select_agent_actions(d.observation(), self.robots)
            for i, a in zip(self.robots, planned, strict=True):
                out[i] = a[0].float().numpy()
        return [out[i] for i in range(n)]

    def step(self) -> None:
        d = self.driver
        actions = self.actions()
        frame = d.frame()
        frame["action"] = dict(zip(d.agent_names, actions, strict=True))
        self.writer.add_frame(**frame)
        d.step(actions)
        if d.done:
            self.state = "full"
            self.echo(f"episode full ({d.steps} frames): Enter saves it, x discards it")

    def run(self) -> SessionSummary:
        self.new_scene()
        self.echo(self.status())
        period, next_t = 1.0 / self.driver.fps, time.perf_counter()
        try:
            while True:
                if not all(self.handle(e) for e in self.keyboard.poll()):
                    break
                if self.max_episodes is not None and len(self.summary.saved) >= self.max_episodes:
                    break
                if self.state == "recording":
                    self.step()
                if self.view is not None:
                    self.view(self.status())
                next_t += period
                wait = next_t - time.perf_counter()
                if self.realtime and wait > 0:
                    time.sleep(wait)
                else:
                    next_t = time.perf_counter()
        finally:
            if self.state != "idle":
                self.echo(f"left with an unsaved episode ({self.driver.count} steps): dropped")
            self.writer.close()
        self.summary.episodes = self.writer.num_episodes
        return self.summary


__all__ = ["Session", "SessionSummary", "check_pairing", "open_dataset"]
