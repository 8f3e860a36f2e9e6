"""Step time of the lift environment against robosuite's own TwoArmLift, side by side.

    uv run python -m benchmarks.lift_env        # target: LiftEnv adds <= 10 % to the step time

Three environments, same robots (2 × Kinova3, opposed) and the same controller (BASIC composite,
absolute OSC pose in the base frame, kp 300, damping ratio 4), headless, 20 Hz:

* ``TwoArmLift``: robosuite's stock environment, stepped with raw action vectors;
* ``ObstacleTwoArmLift``: the lift scene (longer table, box obstacle), raw action vectors;
* ``LiftEnv``: the TorchRL environment over that scene (per-agent TensorDicts, 6-D rotations
  converted through scipy, observations in the base frames, success entries).

Each holds its arms at their reset pose for ``steps`` steps; the three are timed in turns
(``repeats`` rounds) and the medians reported, so machine noise hits all of them alike. The
wrapper's overhead is LiftEnv over ObstacleTwoArmLift; the scene's own cost (box contacts) is
ObstacleTwoArmLift over TwoArmLift.
"""

from __future__ import annotations

import statistics
import time
from dataclasses import dataclass

import draccus
import numpy as np
import torch

from benchmarks.common import header
from mimicd.envs.lift import (
    LiftConfig,
    LiftEnv,
    arm_states,
    controller_config,
    robosuite_action,
)


@dataclass
class Config:
    steps: int = 700  # one episode
    repeats: int = 3


def _hold_action(scene) -> np.ndarray:
    """The robosuite action that holds every arm at its current pose."""
    rotation = ("6d",) * len(scene.robots)
    return robosuite_action(arm_states(scene, rotation), rotation)


def _time_raw(scene, steps: int) -> float:
    scene.reset()
    action = _hold_action(scene)
    t = time.perf_counter()
    for _ in range(steps):
        scene.step(action)
    return time.perf_counter() - t


def _time_torchrl(env: LiftEnv, steps: int) -> float:
    td = env.reset()
    t = time.perf_counter()
    for _ in range(steps):
        td["agents", "action"] = td["agents", "observation", "state"]
        td = env.step(td)["next"]
    return time.perf_counter() - t


def main(cfg: Config):
    torch.set_num_threads(1)
    header()
    from robosuite.environments.manipulation.two_arm_lift import TwoArmLift

    lift = LiftConfig()
    common = dict(
        robots=list(lift.robots),
        env_configuration="opposed",
        controller_configs=[controller_config(r, lift.kp, lift.damping_ratio) for r in lift.robots],
        has_renderer=False,
        has_offscreen_renderer=False,
        use_camera_obs=False,
        control_freq=20,
        horizon=cfg.steps + 1,
        ignore_done=True,
        hard_reset=False,
    )
    stock = TwoArmLift(**common)
    env = LiftEnv(lift)
    runs = {"TwoArmLift (stock)": [], "ObstacleTwoArmLift (raw)": [], "LiftEnv (TorchRL)": []}
    for _ in range(cfg.repeats):
        runs["TwoArmLift (stock)"].append(_time_raw(stock, cfg.steps))
        runs["ObstacleTwoArmLift (raw)"].append(_time_raw(env.scene, cfg.steps))
        runs["LiftEnv (TorchRL)"].append(_time_torchrl(env, cfg.steps))
    med = {k: statistics.median(v) for k, v in runs.items()}
    print(f"{cfg.steps} steps, median of {cfg.repeats} interleaved rounds")
    for name, s in med.items():
        print(f"  {name:26s} {s:6.2f} s  {cfg.steps / s:6.1f} steps/s")
    wrapper = med["LiftEnv (TorchRL)"] / med["ObstacleTwoArmLift (raw)"] - 1
    scene = med["ObstacleTwoArmLift (raw)"] / med["TwoArmLift (stock)"] - 1
    total = med["LiftEnv (TorchRL)"] / med["TwoArmLift (stock)"] - 1
    print(f"wrapper overhead {100 * wrapper:+.1f} % (target <= 10 %)")
    print(f"scene (box, table) {100 * scene:+.1f} %; LiftEnv against stock {100 * total:+.1f} %")
    env.close()
    stock.close()


if __name__ == "__main__":
    main(draccus.parse(Config))
