"""Settings of the robosuite two-arm lift: the scene (:class:`LiftConfig`, used by
:mod:`mimicd.envs.lift`) and its scripted expert (:class:`ExpertConfig`, used by
:mod:`mimicd.envs.lift_expert`). Plain dataclasses, importable without robosuite or numpy: a
recipe parses them before anything heavy is imported.
"""

from __future__ import annotations

from dataclasses import dataclass

ROTATIONS = ("6d", "none")


@dataclass
class LiftConfig:
    """Scene, control and observation settings of the two-arm lift."""

    robots: tuple[str, ...] = ("Kinova3", "Kinova3")
    rotation: tuple[str, ...] = ("6d", "6d")  # per arm: "6d" (pose control) or "none"
    steps: int = 700  # T, states per episode (at 20 Hz / control_steps)
    control_steps: int = 1  # controller steps (20 Hz) per environment step: a held target
    table_full_size: tuple[float, float, float] = (1.2, 0.6, 0.05)
    pot_offset: tuple[float, float] = (0.3, 0.0)  # the pot's working point from the table centre
    pot_range: float = 0.05  # pot x, y ~ U(−r, r) around the working point
    box_half_size: tuple[float, float, float] = (0.07, 0.07, 0.175)
    kp: float = 300.0  # OSC stiffness
    damping_ratio: float = 4.0
    camera: str | None = None  # a robosuite camera ("frontview", "birdview", ...) for "pixels"
    image_size: int = 128  # square pixels
    initialization_noise: float = 0.02  # std of the arms' initial joint noise (rad)

    def __post_init__(self):
        self.robots, self.rotation = tuple(self.robots), tuple(self.rotation)
        if len(self.robots) != 2:
            raise ValueError(f"LiftConfig.robots: the lift needs two arms, got {self.robots}")
        if len(self.rotation) != 2 or any(r not in ROTATIONS for r in self.rotation):
            raise ValueError(
                f"LiftConfig.rotation: one of {ROTATIONS} per arm, got {self.rotation}"
            )
        if self.steps < 2 or self.control_steps < 1 or self.image_size < 8:
            raise ValueError("LiftConfig: need steps >= 2, control_steps >= 1, image_size >= 8")
        if self.pot_range < 0 or min(self.box_half_size) <= 0:
            raise ValueError("LiftConfig: pot_range must be >= 0 and the box half sizes > 0")

    @property
    def n_agents(self) -> int:
        return len(self.robots)

    def state_dim(self, i: int) -> int:
        return 10 if self.rotation[i] == "6d" else 4

    @property
    def homogeneous(self) -> bool:
        return len({self.state_dim(i) for i in range(self.n_agents)}) == 1


@dataclass
class ExpertConfig:
    """The scripted lift expert's waypoints, gains and cues of the side
    (:mod:`mimicd.envs.lift_expert`)."""

    grasp_offset: tuple[float, float, float] = (0.015, 0.0, 0.012)  # handle site -> grasp point
    pass_height: float = 0.40  # base-frame z of the carry
    pass_shift: float = 0.20  # how far each arm moves along its x to swing the pot aside
    # The swing of "pass near agent_0" alone (m; None: pass_shift). With the same swing on
    # both sides the pot passes the box closer on agent_0's: in the start-hold demos the pot's
    # closest approach to the box is 2 mm there (median of 50) against 41 mm on agent_1's
    # side, and policies that copy it knock the box over. 0.28: 75 mm (38 mm at the least).
    pass_shift_near_agent_0: float | None = None
    rise_waypoints: int = 5
    shift_waypoints: int = 10
    gripper_steps: int = 30  # steps to hold still while the gripper closes / opens
    settle_steps: int = 20  # steps at the lowest waypoint before the gripper opens
    retreat: float = 0.08  # after the release: back along x, then up, by this much (m)
    gain: float = 0.3  # fraction of the remaining way commanded per step
    tol: float = 0.05  # waypoint reached (pose distance, see the module docstring)
    set_down_tol: float = 0.01  # the same for the lowest waypoint of the set-down
    patience: int = 400  # steps before a waypoint is abandoned
    # A leader's cue of the side: while the pot rises, agent_0 alone moves up to this far (m)
    # along its x the way its mode swings; agent_1 holds its x until the swing, so it can read
    # the side from the pot and the leader before it moves itself. 0: no cue.
    lead_nudge: float = 0.0
    # A cue of the side held from the grasp on: agent_0 grasps its handle this far (m) off the
    # handle's centre along the bar (its base y), one way or the other by the mode, and keeps
    # that grasp to the release; both arms observe the handles and agent_0's gripper, so the
    # side can be read from the grasp before either arm swings. 0: no cue. The handle bar is
    # 0.09 m long, so a few centimetres leave the fingers on it.
    grasp_cue: float = 0.0
    # A cue of the side in the reach: agent_0 first goes to a point this far (m) along its
    # handle's bar (its base y), one way or the other by the mode, and ``reach_cue_back``
    # short of the handle towards its base, and only then in to the grasp, so its path shows
    # the side from the first steps on, by a margin a planner resolves (the grasp cue's 5 cm
    # is a fifth of the demos' spread of plan offsets along y). 0: no cue.
    reach_cue: float = 0.0
    reach_cue_back: float = 0.06
    # Steps both arms first hold still at their reset poses (gripper open, turning to the grasp
    # orientation), the same in either mode: the demos then show many states from which both
    # modes follow, not one, so a policy learns the side as a choice at the start rather than
    # as a blend of the two reaches. 0: no hold.
    start_hold: int = 0
    # During the start hold, agent_0 closes its empty gripper when its mode is "pass near
    # agent_1" and keeps it open otherwise (it opens again on the way to the handle): a signal
    # of the side two units apart on the gripper's −1 … +1 scale, where the modes of a reach are
    # a fraction of the plans' spread. Needs start_hold. False: no signal.
    start_signal: bool = False

    def __post_init__(self):
        if self.lead_nudge < 0:
            raise ValueError(f"ExpertConfig.lead_nudge must be >= 0 (m), got {self.lead_nudge}")
        if not 0 <= self.grasp_cue < 0.04:
            raise ValueError(
                "ExpertConfig.grasp_cue must be in [0, 0.04) m (the handle bar is 0.09 m long), "
                f"got {self.grasp_cue}"
            )
        if not 0 <= self.reach_cue <= 0.2:
            raise ValueError(f"ExpertConfig.reach_cue must be in [0, 0.2] m, got {self.reach_cue}")
        if self.start_hold < 0:
            raise ValueError(f"ExpertConfig.start_hold must be >= 0 steps, got {self.start_hold}")
        if self.pass_shift_near_agent_0 is not None and not 0 < self.pass_shift_near_agent_0 <= 0.4:
            raise ValueError(
                "ExpertConfig.pass_shift_near_agent_0 must be in (0, 0.4] m, got "
                f"{self.pass_shift_near_agent_0}"
            )
        if self.start_signal and self.start_hold < 1:
            raise ValueError(
                "ExpertConfig.start_signal is given during the start hold: set start_hold"
            )
