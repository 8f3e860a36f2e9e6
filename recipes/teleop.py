"""Record teleoperated demonstrations (swap, road or the two-arm lift) into a multi-agent LeRobot
dataset, or drive one agent beside trained decentralized policies.

    uv run python recipes/teleop.py --env swap --out outputs/teleop_swap
    uv run python recipes/teleop.py --env lift --out outputs/teleop_lift --camera frontview
    # add episodes to it later (indices continue; also after a crash or a kill)
    uv run python recipes/teleop.py --env lift --out outputs/teleop_lift --camera frontview \
        --resume true
    # a person drives agent_0, the shipped policy drives agent_1 from its own observation
    uv run python recipes/teleop.py --env swap --policy models/swap_mimicd --human agent_0 \
        --out outputs/human_beside_policy
    # two people at once, a device each: agent_0 on the arrows, agent_1 on w/a/s/d (or a
    # SpaceMouse: agent_1=spacemouse), recorded into the same episodes
    uv run python recipes/teleop.py --env swap --devices agent_0=keyboard,agent_1=wasd \
        --out outputs/teleop_two
    # no desktop: a virtual X server (the keys then come from xdotool, as in the tests)
    xvfb-run -a uv run python recipes/teleop.py --env swap --out outputs/teleop_swap

Keys (printed at the start): Enter starts recording and, pressed again, saves the episode; x
discards it; n draws a new scene; m picks the task (mode) of the episode; = switches the driven
agent; c couples the two arms (lift: both follow the pot's frame); space closes / opens the
gripper; Esc quits. Motion: the arrows (and, for the arms, "." / ";" down / up, e-r, y-h, o-p
to rotate) move the driven agent for as long as they are held. With ``--devices`` each agent
has its own device and all move at once; the second key set (``wasd``) is w/a/s/d (and, for
an arm, q / z down / up, g its gripper).

The planar tasks show a live plot, the lift the MuJoCo viewer (``--view false``: none; the
keyboard listener hears the keys in any window). Every saved episode is scored
(``mimicd.metrics``: collisions and mode, or lift and overall success) and its seed logged, so
``recipes/replay.py`` replays it and ``recipes/train.py --dataset DIR`` trains on it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

ENVS = ("swap", "road", "lift")


@dataclass
class TeleopConfig:
    env: str = "swap"  # swap | road | lift
    out: Path = Path("outputs/teleop")  # the dataset folder (new, or existing with --resume)
    device: str = "keyboard"  # keyboard | spacemouse (needs `uv sync --extra spacemouse`)
    # one device per agent, all driven at once, e.g. agent_0=keyboard,agent_1=wasd: keyboard
    # (the arrow keys ...), wasd (a second key set on the same keyboard) or spacemouse
    devices: str | None = None
    resume: bool = False  # add episodes to the dataset at --out
    seed: int = 0  # base seed of the scenes: episode i, scene r is episode_seed(seed, i, r)
    policy: str | None = None  # a trained run, pretrained folder or Hub id: drives all but --human
    human: str | None = None  # with --policy: the agent the person drives (agent_0, ...)
    amp: str = "auto"  # with --policy: planning auto (bf16 where native) | bf16 | none
    view: bool = True  # the window: a live plot (swap, road) or the MuJoCo viewer (lift)
    realtime: bool = True  # pace the steps at the control rate (swap, road 10 Hz; lift 20 Hz)
    max_episodes: int | None = None  # stop after saving this many episodes (default: until Esc)
    speed: float | None = None  # top speed: planar, of the step limit (1); lift, m/s (0.15)
    turn: float = 0.8  # lift: top rotation rate (rad/s)
    camera: str | None = None  # lift: also record this robosuite camera as a video feature
    image_size: int = 128  # lift: camera frame size (pixels, square)
    steps: int | None = None  # the episode horizon (default: the task's, as the scripted demos)

    def __post_init__(self):
        if self.env not in ENVS:
            raise ValueError(f"--env must be one of {ENVS}, got {self.env!r}")
        if self.device not in ("keyboard", "spacemouse"):
            raise ValueError(f"--device must be keyboard or spacemouse, got {self.device!r}")
        if self.devices is not None:
            self.device_map()  # a clear error now for a malformed list
            if self.device != "keyboard" or self.policy is not None:
                raise ValueError("--devices gives every agent its device: no --device, --policy")
        if (self.policy is None) != (self.human is None):
            raise ValueError("--policy and --human go together: the person drives --human")
        if self.camera is not None and self.env != "lift":
            raise ValueError("--camera records the lift only")
        if self.max_episodes is not None and self.max_episodes < 1:
            raise ValueError(f"--max_episodes must be >= 1, got {self.max_episodes}")
        if self.steps is not None and self.steps < 2:
            raise ValueError(f"--steps must be >= 2, got {self.steps}")

    def device_map(self) -> dict[str, str] | None:
        """``--devices`` as agent name -> device kind (None without it)."""
        if self.devices is None:
            return None
        pairs = [p.partition("=") for p in self.devices.split(",")]
        if any(not a or not eq or not d for a, eq, d in pairs):
            raise ValueError(
                f"--devices {self.devices!r}: give agent=device pairs, e.g. "
                "agent_0=keyboard,agent_1=wasd"
            )
        out = {a.strip(): d.strip() for a, _, d in pairs}
        if len(out) != len(pairs):
            raise ValueError(f"--devices {self.devices!r} names an agent twice")
        return out


def make_driver(cfg: TeleopConfig):
    from mimicd.teleop.drivers import LiftDriver, PlanarDriver

    if cfg.env == "lift":
        from mimicd.envs.lift import LiftConfig

        scene = {"camera": cfg.camera, "image_size": cfg.image_size}
        if cfg.steps is not None:
            scene["steps"] = cfg.steps
        speed = 0.15 if cfg.speed is None else cfg.speed
        return LiftDriver(LiftConfig(**scene), speed, cfg.turn)
    return PlanarDriver(cfg.env, 1.0 if cfg.speed is None else cfg.speed, cfg.steps)


def open_devices(cfg: TeleopConfig, driver, kinds: dict[str, str] | None):
    """``(keyboard, device, devices)``: the keyboard (session keys) and what moves the agents,
    the active one's device, or with ``--devices`` one device per agent name."""
    from mimicd.teleop.devices import make_device, make_devices

    if kinds is None:
        keyboard, device = make_device(cfg.device, driver.device_env, driver.motion_keys)
        return keyboard, device, None
    index = {a: driver.agent_names.index(a) for a in kinds}
    keyboard, made = make_devices(
        {index[a]: k for a, k in kinds.items()}, driver.device_env, driver.motion_keys
    )
    return keyboard, keyboard, {a: made[index[a]] for a in kinds}


def main(cfg: TeleopConfig):
    from mimicd.hardware import resolve_amp
    from mimicd.teleop.devices import keymap, require_display
    from mimicd.teleop.session import Session, check_devices, check_pairing, open_dataset

    def echo(text: str) -> None:
        print(text, flush=True)

    require_display()
    policy = None
    if cfg.policy is not None:
        from mimicd.policy import MultiAgentPolicy

        policy = MultiAgentPolicy.from_pretrained(cfg.policy).eval()
    driver = make_driver(cfg)
    check_pairing(driver, policy, cfg.human)  # before anything is written
    kinds = cfg.device_map()
    if kinds is not None:
        check_devices(driver.agent_names, kinds, policy)
    writer = open_dataset(cfg.out, driver, cfg.devices or cfg.device, cfg.seed, cfg.resume)
    try:
        keyboard, device, devices = open_devices(cfg, driver, kinds)
    except BaseException:
        writer.close()
        raise
    view = None
    if cfg.view:
        from mimicd.teleop.views import LiftView, PlanarView

        view = LiftView(driver) if cfg.env == "lift" else PlanarView(driver)
    echo(keymap(driver.motion_keys, coupled=driver.coupled_mode, second=kinds is not None))
    session = Session(
        driver,
        writer,
        keyboard,
        device,
        seed=cfg.seed,
        policy=policy,
        human=cfg.human,
        view=view,
        realtime=cfg.realtime,
        max_episodes=cfg.max_episodes,
        amp=resolve_amp(cfg.amp),
        echo=echo,
        devices=devices,
    )
    try:
        summary = session.run()
    finally:
        keyboard.close()
        if view is not None:
            view.close()
        driver.close()
    echo(str(summary))
    return summary


if __name__ == "__main__":
    from _cli import run  # recipes/_cli.py: one error line, exit status 2

    run(main, TeleopConfig, also=(RuntimeError,))  # no X display, no SpaceMouse
