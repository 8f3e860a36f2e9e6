"""Teleoperation input: robosuite's keyboard and SpaceMouse devices, read as one command a step.

Every device gives a :class:`Command` per control step: a translation rate and a rotation rate,
each in [−1, 1] per axis (full scale = the driver's top speed), and whether the gripper is
closed. The session keys (record, save, discard, ...) always come from the keyboard, whichever
device moves the robot.

robosuite's ``Keyboard`` moves its target one fixed step per key *press*. A key held down then
moves it only as fast as the X server's auto-repeat, and not at all where there is none (a
virtual X server; ``xdotool keydown``). :func:`keyboard_class` subclasses it so that a held key
moves at a constant rate for as long as it is down, keeping robosuite's bookkeeping (the active
robot, each arm's gripper state) and its motion keys for the arms. Its listener is pynput's,
which needs an X display: importing robosuite's devices without one fails, so this module
imports them on first use and says what to do.
"""

from __future__ import annotations

import contextlib
import io
import os
import queue
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

# Session keys -> events (none of them is a robosuite keyboard key, so both work side by side).
SESSION_KEYS: dict[str, str] = {
    "enter": "record",  # start recording an episode; pressed while recording: save it
    "x": "discard",  # drop the episode being recorded (a re-record starts from a new scene)
    "n": "new_scene",  # reset to a new scene without recording
    "m": "next_task",  # the task (mode) of the next episode, cycling through the dataset's tasks
    "=": "switch",  # the agent (arm) the device drives: robosuite's "switch active robot" key
    "c": "couple",  # lift: both arms follow the pot's frame, keeping their grasp offsets
    "space": "grasp",  # close / open the active gripper (both, when coupled)
    "esc": "quit",  # leave; saved episodes stay, an unsaved one is dropped
}
# Motion keys -> (axis, sign): axes 0-2 translate along x, y, z, 3-5 rotate about them. The arms
# keep robosuite's keyboard layout and signs (arrows in the base frame's x-y plane, "." / ";"
# down / up; e-r, y-h and o-p rotate about x, y and z); the planar agents move as the plot
# shows them.
ARM_MOTION_KEYS: dict[str, tuple[int, int]] = {
    "up": (0, -1),
    "down": (0, +1),
    "left": (1, -1),
    "right": (1, +1),
    ".": (2, -1),
    ";": (2, +1),
    "r": (3, +1),
    "e": (3, -1),
    "y": (4, +1),
    "h": (4, -1),
    "o": (5, +1),
    "p": (5, -1),
}
PLANE_MOTION_KEYS: dict[str, tuple[int, int]] = {
    "right": (0, +1),
    "left": (0, -1),
    "up": (1, +1),
    "down": (1, -1),
}
# A second person's keys on the same keyboard (the "wasd" device, one agent of its own): none
# of them is a session key or one of the first set's. Translation only, and "g" toggles its
# gripper (the lift).
SECOND_ARM_KEYS: dict[str, tuple[int, int]] = {
    "w": (0, -1),
    "s": (0, +1),
    "a": (1, -1),
    "d": (1, +1),
    "q": (2, -1),
    "z": (2, +1),
}
SECOND_PLANE_KEYS: dict[str, tuple[int, int]] = {
    "d": (0, +1),
    "a": (0, -1),
    "w": (1, +1),
    "s": (1, -1),
}
SECOND_GRASP_KEY = "g"
DEVICES = ("keyboard", "wasd", "spacemouse")


@dataclass
class Command:
    """One control step of operator input."""

    translation: np.ndarray  # [3] rates in [−1, 1] along x, y, z (the driver's frame)
    rotation: np.ndarray  # [3] rates in [−1, 1] about x, y, z
    grasp: bool  # the active gripper should be closed


def key_name(key) -> str:
    """pynput's key -> the names of :data:`SESSION_KEYS` / the motion maps (``"up"``, ``"x"``)."""
    char = getattr(key, "char", None)
    if char is not None:
        return char.lower()
    return str(getattr(key, "name", key)).lower()


def require_display() -> None:
    """A clear error where pynput would fail on import (no X display to listen to)."""
    if not os.environ.get("DISPLAY"):
        raise RuntimeError(
            "keyboard teleop listens to an X display, and DISPLAY is not set: run it in a "
            "desktop session, or under a virtual one (xvfb-run -a uv run python "
            "recipes/teleop.py ...)"
        )


def robots_standin(n: int) -> SimpleNamespace:
    """What robosuite's ``Device`` reads of an environment (its robots' arms), for the planar
    tasks, which have no robosuite robots: one single-arm robot per agent."""
    return SimpleNamespace(robots=[SimpleNamespace(arms=["right"]) for _ in range(n)])


def drain(events: queue.SimpleQueue) -> list:
    """Everything queued in ``events`` now, in order."""
    out = []
    while True:
        try:
            out.append(events.get_nowait())
        except queue.Empty:
            return out


def held_command(held: set[str], motion_keys: dict[str, tuple[int, int]], grasp: bool) -> Command:
    """The held motion keys as rates (opposite keys cancel), with the gripper's state."""
    rates = np.zeros(6)
    for name in tuple(held):
        if name in motion_keys:
            axis, sign = motion_keys[name]
            rates[axis] += sign
    rates = np.clip(rates, -1.0, 1.0)
    return Command(rates[:3], rates[3:], grasp)


def keyboard_class():
    """:class:`HeldKeyboard`, a subclass of ``robosuite.devices.Keyboard`` built on first use."""
    global HeldKeyboard
    if "HeldKeyboard" in globals():
        return HeldKeyboard
    require_display()
    with contextlib.redirect_stdout(io.StringIO()):  # robosuite prints a notice without hidapi
        from robosuite.devices import Keyboard

    class HeldKeyboard(Keyboard):
        """robosuite's keyboard with held-key motion and the session keys.

        Args:
            env: a robosuite environment (its robots are the agents), or
                :func:`robots_standin` for the planar tasks.
            motion_keys: :data:`ARM_MOTION_KEYS` or :data:`PLANE_MOTION_KEYS`.
        """

        def __init__(self, env, motion_keys: dict[str, tuple[int, int]] = ARM_MOTION_KEYS):
            self.motion_keys = motion_keys
            self.held: set[str] = set()
            self.events: queue.SimpleQueue[str] = queue.SimpleQueue()
            super().__init__(env)  # starts pynput's listener thread
            self.listener.wait()  # listening before the first frame is shown

        @staticmethod
        def _display_controls():  # the session prints its own key map (mimicd.teleop.keymap)
            pass

        def on_press(self, key):
            name = key_name(key)
            if name in self.held:  # X auto-repeat: one event per press
                return
            self.held.add(name)
            event = SESSION_KEYS.get(name)
            if event == "grasp":
                robot, arm = self.active_robot, self.active_arm_index
                self.grasp_states[robot][arm] = not self.grasp_states[robot][arm]
            elif event == "switch":
                self.active_robot = (self.active_robot + 1) % self.num_robots
            if event is not None:
                self.events.put(event)

        def on_release(self, key):
            self.held.discard(key_name(key))

        def poll(self) -> list[str]:
            """The session events since the last call, in order."""
            return drain(self.events)

        def command(self) -> Command:
            return held_command(self.held, self.motion_keys, bool(self.grasp))

        def close(self) -> None:
            self.listener.stop()
            self.listener.join(timeout=5)  # its last X call done before the display goes

    return HeldKeyboard


def spacemouse_command(state: dict, grasp: bool | None = None) -> Command:
    """robosuite's SpaceMouse controller state (``get_controller_state()``: ``dpos``,
    ``raw_drotation`` roll-pitch-yaw, ``grasp``) -> a :class:`Command`.

    The scaling is robosuite 1.5.2's own for this device (its ``input2action``: position × 125,
    rotation × 50, each clipped to [−1, 1]; roll and pitch swapped and yaw negated, so a twist
    of the cap turns the gripper the same way), so the rates match what robosuite's own
    teleoperation demo commands at full deflection. ``grasp`` overrides the device's button."""
    dpos = np.asarray(state["dpos"], dtype=np.float64)
    roll, pitch, yaw = np.asarray(state["raw_drotation"], dtype=np.float64)
    translation = np.clip(dpos * 125.0, -1.0, 1.0)
    rotation = np.clip(np.array([pitch, roll, -yaw]) * 50.0, -1.0, 1.0)
    return Command(translation, rotation, bool(state["grasp"]) if grasp is None else grasp)


class SecondKeys:
    """A second person's key set on the same keyboard (:data:`SECOND_ARM_KEYS` or
    :data:`SECOND_PLANE_KEYS`, and :data:`SECOND_GRASP_KEY`), read from the keys the keyboard
    holds: the device of one agent of its own (``--devices agent_1=wasd``)."""

    def __init__(self, keyboard, motion_keys: dict[str, tuple[int, int]]):
        self.keyboard, self.motion_keys = keyboard, motion_keys
        self.grasp, self._grasp_held = False, False

    def command(self) -> Command:
        held = set(self.keyboard.held)
        pressed = SECOND_GRASP_KEY in held
        if pressed and not self._grasp_held:  # each press toggles the gripper
            self.grasp = not self.grasp
        self._grasp_held = pressed
        return held_command(held, self.motion_keys, self.grasp)


class SpaceMouseDevice:
    """robosuite's ``SpaceMouse`` for motion and gripper (its left button, held), beside the
    keyboard for the session keys. Needs the ``spacemouse`` extra (hidapi) and the device.
    ``agent``: the agent it drives, where each agent has its own device (else the keyboard's
    active one)."""

    def __init__(self, env, keyboard, agent: int | None = None, **kwargs):
        try:
            from robosuite.devices.spacemouse import SpaceMouse
        except ImportError as e:
            raise RuntimeError(
                f"--device spacemouse needs hidapi: uv sync --extra spacemouse ({e})"
            ) from e
        self.keyboard, self.agent = keyboard, agent
        self.device = SpaceMouse(env, **kwargs)
        self.device.start_control()

    def command(self) -> Command:
        active = self.keyboard.active_robot if self.agent is None else self.agent
        self.device.active_robot = active  # one active agent for both
        return spacemouse_command(self.device.get_controller_state())


def make_device(kind: str, env, motion_keys: dict[str, tuple[int, int]]):
    """``(keyboard, motion device)``: the keyboard always (session keys), and what moves the
    agents: the keyboard itself, or a SpaceMouse."""
    if kind not in ("keyboard", "spacemouse"):
        raise ValueError(f"device must be keyboard or spacemouse, got {kind!r}")
    keyboard = keyboard_class()(env, motion_keys)
    if kind == "keyboard":
        return keyboard, keyboard
    return keyboard, SpaceMouseDevice(env, keyboard)


def make_devices(kinds: dict[int, str], env, motion_keys: dict[str, tuple[int, int]]):
    """``(keyboard, {agent: device})``: one device per agent, all at once (``kinds``: agent
    index -> ``keyboard`` (the first key set), ``wasd`` (the second) or ``spacemouse``)."""
    unknown = sorted(set(kinds.values()) - set(DEVICES))
    if unknown:
        raise ValueError(f"devices must be among {DEVICES}, got {unknown}")
    keyboard = keyboard_class()(env, motion_keys)
    second = SECOND_PLANE_KEYS if motion_keys is PLANE_MOTION_KEYS else SECOND_ARM_KEYS
    made = {"keyboard": lambda i: keyboard, "wasd": lambda i: SecondKeys(keyboard, second)}
    made["spacemouse"] = lambda i: SpaceMouseDevice(env, keyboard, agent=i)
    try:
        return keyboard, {i: made[kind](i) for i, kind in kinds.items()}
    except BaseException:
        keyboard.close()
        raise


def keymap(motion_keys: dict[str, tuple[int, int]], coupled: bool, second: bool = False) -> str:
    """The key map as the session prints it (``second``: the second key set's too)."""
    axes = ("+x", "+y", "+z", "+rx", "+ry", "+rz")
    lines = ["keys:"]
    for key, event in SESSION_KEYS.items():
        if event == "couple" and not coupled:
            continue
        lines.append(f"  {key:<7} {event.replace('_', ' ')}")
    sets = [("", motion_keys)]
    if second:
        arms = motion_keys is not PLANE_MOTION_KEYS
        sets.append(("wasd device: ", SECOND_ARM_KEYS if arms else SECOND_PLANE_KEYS))
        if arms:
            lines.append(f"  wasd device: {SECOND_GRASP_KEY} grasp")
    for prefix, keys_ in sets:
        pairs: dict[int, list[str]] = {}
        for key, (axis, sign) in keys_.items():
            pairs.setdefault(axis, ["", ""])[0 if sign > 0 else 1] = key
        for axis, (plus, minus) in sorted(pairs.items()):
            name = axes[axis]
            held = f"{name} / {name.replace('+', '-')} (while held)"
            lines.append(f"  {prefix}{plus} / {minus}  {held}")
    return "\n".join(lines)
