"""Two-arm pot lift around an obstacle in robosuite, as a TorchRL multi-agent environment.

The scene is robosuite's ``TwoArmLift`` with three changes (:class:`ObstacleTwoArmLift`): a
longer table (1.2 × 0.6 m), the pot placed at random around a working point at one end of it,
and a free red box standing at the table centre, between the pot and the far end. Two arms
face each other across the table (robosuite's ``opposed`` configuration), each under an OSC
pose controller that takes **absolute** targets in the robot's **base** frame (20 Hz). Carrying
the pot to the far end means passing the box on one side: both arms must pick the same side,
and both must lift together.

Each arm is one agent. Entries follow TorchRL's multi-agent layout (agents stacked under
``"agents"``; one group per agent name when the arms' dims differ)::

    ("agents", "observation", "state")  [N, Ds]  end-effector position (3) in the arm's base
                                                 frame, its orientation as a continuous 6-D
                                                 rotation (6, the first two columns of the
                                                 rotation matrix), gripper opening (1: −1 open,
                                                 +1 closed)
    ("agents", "action")                [N, Da]  target position (3) and 6-D rotation (6) in
                                                 the base frame, gripper command (1: −1 open,
                                                 +1 close)
    ("agents", "reward")                [N, 1]   robosuite's TwoArmLift reward (sparse: 3 lifted)
    ("agents", "grasping")              [N]      the arm grasps its handle
    ("observation", "environment_state") [6]     both handle positions, world frame
    ("observation", "environment_start") [6]     the same at the reset (the pot placement)
    ("scene", "pot_pos" | "pot_quat" | "box_pos" | "box_quat")   world frame, quaternions xyzw
    ("scene", "pot_height") [1]  pot bottom above the table; ("scene", "eef_pos") [N, 3] world
    "pixels" [H, W, 3] uint8 (with ``LiftConfig.camera``), "step_count", "done", ...

An arm with ``rotation="none"`` is position-controlled: its state and action drop the 6-D
rotation and its orientation target stays at the grasp orientation, so a pair of one of each is
heterogeneous (one group per agent). Rotations go through scipy's ``Rotation``.

Offscreen rendering without a GPU needs OSMesa (``apt-get install libosmesa6``) or Mesa's EGL;
:mod:`mimicd.envs.gl` picks the renderer before robosuite is imported.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from scipy.spatial.transform import Rotation
from tensordict import TensorDict
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from mimicd import keys
from mimicd.envs.gl import missing_renderer  # sets MUJOCO_GL before robosuite is imported

ROTATIONS = ("6d", "none")
# The grasp orientation of both arms in their base frames: the arm's home orientation turned
# about its own axes by Rx(−π/2), then Rz(π/2) (DESIGN.md §7): the gripper points along the
# base's x, fingers closing along its y. Position-only arms hold it.
HOME = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
GRASP_ORIENTATION = (
    Rotation.from_matrix(HOME)
    * Rotation.from_euler("x", -np.pi / 2)
    * Rotation.from_euler("z", np.pi / 2)
)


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


# -- rotations ------------------------------------------------------------------------------
def rot6d_from_matrix(mat: np.ndarray) -> np.ndarray:
    """``[..., 3, 3]`` rotation matrices -> ``[..., 6]``: the first two columns, column-major."""
    return np.concatenate([mat[..., :, 0], mat[..., :, 1]], axis=-1)


def matrix_from_rot6d(v: np.ndarray) -> np.ndarray:
    """``[..., 6]`` -> rotation matrices ``[..., 3, 3]`` by Gram-Schmidt on the two columns (the
    6-D representation of Zhou et al., CVPR 2019), so any 6 numbers (a ≠ 0, b ∦ a) give a
    rotation; on :func:`rot6d_from_matrix`'s output it is the exact inverse."""
    v = np.asarray(v, dtype=np.float64)
    a = v[..., :3] / np.linalg.norm(v[..., :3], axis=-1, keepdims=True).clip(1e-12)
    b = v[..., 3:6] - (a * v[..., 3:6]).sum(-1, keepdims=True) * a
    b = b / np.linalg.norm(b, axis=-1, keepdims=True).clip(1e-12)
    return np.stack([a, b, np.cross(a, b)], axis=-1)


# -- the robosuite scene --------------------------------------------------------------------
def _scene_class():
    """:class:`ObstacleTwoArmLift`, built on first use (importing robosuite takes seconds)."""
    global ObstacleTwoArmLift
    if "ObstacleTwoArmLift" in globals():
        return ObstacleTwoArmLift
    from robosuite.environments.manipulation.two_arm_lift import TwoArmLift
    from robosuite.models.objects import BoxObject
    from robosuite.utils.placement_samplers import UniformRandomSampler

    class ObstacleTwoArmLift(TwoArmLift):
        """robosuite's ``TwoArmLift`` with a free box obstacle at the table centre and the pot
        placed around a working point (see the module docstring)."""

        def __init__(self, cfg: LiftConfig, **kwargs):
            self.cfg = cfg
            table_top = np.array((0.0, 0.0, 0.8))  # TwoArmLift's table offset
            sampler = UniformRandomSampler(
                name="PotSampler",
                x_range=[-cfg.pot_range, cfg.pot_range],
                y_range=[-cfg.pot_range, cfg.pot_range],
                rotation=np.pi,
                ensure_object_boundary_in_range=False,
                ensure_valid_placement=True,
                reference_pos=table_top + np.array((*cfg.pot_offset, 0.0)),
            )
            super().__init__(
                table_full_size=cfg.table_full_size, placement_initializer=sampler, **kwargs
            )

        def _load_model(self):
            super()._load_model()
            self.box = BoxObject(
                name="obstacle", size=list(self.cfg.box_half_size), rgba=[0.85, 0.1, 0.1, 1]
            )
            self.model.merge_objects([self.box])

        def _setup_references(self):
            super()._setup_references()
            self.box_body_id = self.sim.model.body_name2id(self.box.root_body)

        def _reset_internal(self):
            super()._reset_internal()
            if not self.deterministic_reset:  # the box stands upright on the table centre
                z = self.table_offset[2] + self.cfg.box_half_size[2]
                qpos = np.array([0.0, 0.0, z, 1.0, 0.0, 0.0, 0.0])
                self.sim.data.set_joint_qpos(self.box.joints[0], qpos)

        def pot_height(self) -> float:
            """The pot bottom's height above the table top (TwoArmLift's own measure)."""
            bottom = self.sim.data.site_xpos[self.pot_center_id][2] - self.pot.top_offset[2]
            return float(bottom - self.sim.data.site_xpos[self.table_top_id][2])

        def eef_positions(self) -> list[np.ndarray]:
            """Each arm's controlled end-effector site, world frame."""
            return [
                np.array(self.sim.data.site_xpos[r.eef_site_id[r.arms[0]]]) for r in self.robots
            ]

        def grasping(self) -> np.ndarray:
            """``[2]`` bool: arm k grasps handle k (robosuite's finger-pad contact test)."""
            handles = (self.pot.handle0_geoms, self.pot.handle1_geoms)
            return np.array(
                [
                    self._check_grasp(gripper=r.gripper[r.arms[0]], object_geoms=h)
                    for r, h in zip(self.robots, handles, strict=True)
                ]
            )

    return ObstacleTwoArmLift


def controller_config(robot: str, kp: float, damping_ratio: float) -> dict:
    """robosuite's ``BASIC`` composite controller for ``robot`` with its arm switched to
    absolute OSC pose targets in the base frame (no interpolation). Only the robot's own arms
    keep a part (robosuite would warn about every other one, at every reset)."""
    from robosuite.controllers import load_composite_controller_config
    from robosuite.models.robots.robot_model import create_robot

    cfg = load_composite_controller_config(controller="BASIC", robot=robot)
    arms = set(create_robot(robot).arms)
    cfg["body_parts"] = {k: v for k, v in cfg["body_parts"].items() if k in arms}
    for part in cfg["body_parts"].values():  # the arm(s); the gripper config is nested inside
        part.update(
            type="OSC_POSE",
            input_type="absolute",
            input_ref_frame="base",
            kp=kp,
            damping_ratio=damping_ratio,
            impedance_mode="fixed",
            uncouple_pos_ori=True,
            interpolation=None,
            ramp_ratio=0.2,
        )
    return cfg


def arm_frames(scene):
    """Per arm of a robosuite scene: the robot, its OSC controller, its base pose (position,
    rotation matrix: the frame its absolute targets are read in) and the site it drives."""
    for robot in scene.robots:
        arm = robot.arms[0]
        ctrl = robot.part_controllers[arm]
        pos, rot = robot.composite_controller.get_controller_base_pose(controller_name=arm)
        yield robot, ctrl, np.asarray(pos), np.asarray(rot)


def arm_layout(scene) -> list[tuple]:
    """Per arm: (controlled site id, base position, base rotation, finger joint qpos address,
    its range) — fixed for a fixed-base robot, so an environment looks them up once a reset."""
    model = scene.sim.model
    out = []
    for robot, ctrl, base_pos, base_rot in arm_frames(scene):
        joint = model.joint_name2id(robot.gripper[robot.arms[0]].joints[0])
        lo, hi = model.jnt_range[joint]
        site = model.site_name2id(ctrl.ref_name)
        out.append((site, base_pos, base_rot, model.jnt_qposadr[joint], lo, hi))
    return out


def arm_poses(scene, layout=None) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per arm: the controlled site's position and rotation matrix in the arm's base frame."""
    data = scene.sim.data
    out = []
    for site, base_pos, base_rot, *_ in layout or arm_layout(scene):
        pos = base_rot.T @ (data.site_xpos[site] - base_pos)
        out.append((pos, base_rot.T @ data.site_xmat[site].reshape(3, 3)))
    return out


def arm_states(scene, rotation: tuple[str, ...], layout=None) -> list[np.ndarray]:
    """Each arm's state vector (position, 6-D rotation unless ``rotation[i] == "none"``,
    gripper opening in [−1, 1] from the first finger joint's range), base frames, float32."""
    layout = layout or arm_layout(scene)
    qpos = scene.sim.data.qpos
    out = []
    for i, ((pos, rot), (*_, adr, lo, hi)) in enumerate(
        zip(arm_poses(scene, layout), layout, strict=True)
    ):
        opening = 2.0 * (qpos[adr] - lo) / max(hi - lo, 1e-9) - 1.0
        parts = [pos, rot6d_from_matrix(rot)] if rotation[i] == "6d" else [pos]
        out.append(np.concatenate([*parts, [opening]]).astype(np.float32))
    return out


def robosuite_action(actions: list[np.ndarray], rotation: tuple[str, ...]) -> np.ndarray:
    """Per-arm mimicd actions -> robosuite's action vector (per arm: position, rotation vector,
    gripper, all in the base frame); position-only arms hold :data:`GRASP_ORIENTATION`."""
    out = []
    for i, a in enumerate(actions):
        a = np.asarray(a, dtype=np.float64)
        if rotation[i] == "6d":
            rotvec = Rotation.from_matrix(matrix_from_rot6d(a[3:9])).as_rotvec()
        else:
            rotvec = GRASP_ORIENTATION.as_rotvec()
        out.append(np.concatenate([a[:3], rotvec, [np.clip(a[-1], -1.0, 1.0)]]))
    return np.concatenate(out)


def _check_renderer():
    """A clear error, before robosuite builds a renderer, when none can be made."""
    if (reason := missing_renderer()) is not None:
        raise RuntimeError(f"LiftConfig.camera: {reason}")


def rollout_states(rollout: TensorDict, key) -> np.ndarray:
    """Entry ``key`` over all T states of a rollout (batch ``[T − 1]``): the first state's,
    then every ``"next"`` one."""
    key = (key,) if isinstance(key, str) else tuple(key)
    return torch.cat([rollout[key][:1], rollout[("next", *key)]]).numpy()


def _xyzw(quats):
    """MuJoCo's wxyz quaternion rows -> a function body id -> xyzw (scipy's order)."""
    return lambda body: np.asarray(quats[body])[[1, 2, 3, 0]]


def collected_config(root, **overrides) -> LiftConfig:
    """The :class:`LiftConfig` a lift dataset at ``root`` was collected with (its card records
    it; the defaults where it does not), with ``overrides``. The camera is not carried over."""
    from mimicd.data.provenance import collect_provenance

    made = (collect_provenance(root).get("config") or {}).get("lift", {})
    fields = {k: v for k, v in made.items() if k not in ("camera", "image_size")}
    return LiftConfig(**{**fields, **overrides})


# -- the TorchRL environment ----------------------------------------------------------------
class LiftEnv(EnvBase):
    """One episode of the two-arm lift (batch ``[]``); see the module docstring.

    ``reset`` places the pot from the environment's seed (``set_seed``): the same seed gives
    the same sequence of placements. Run several environments in parallel processes
    (TorchRL's ``ParallelEnv`` or one process per episode) to evaluate many episodes.
    """

    batch_locked = True

    def __init__(
        self, cfg: LiftConfig | None = None, seed: int = 0, device="cpu", offscreen: bool = False
    ):
        super().__init__(batch_size=torch.Size([]), device=device)
        self.cfg = cfg = cfg or LiftConfig()
        self.agent_names = [f"agent_{k}" for k in range(cfg.n_agents)]
        offscreen = offscreen or cfg.camera is not None  # a renderer, for pixels or render()
        if offscreen:
            _check_renderer()
        scene = _scene_class()
        self.scene = scene(
            cfg,
            robots=list(cfg.robots),
            env_configuration="opposed",
            controller_configs=[
                controller_config(r, cfg.kp, cfg.damping_ratio) for r in cfg.robots
            ],
            initialization_noise={"magnitude": cfg.initialization_noise, "type": "gaussian"},
            has_renderer=False,
            has_offscreen_renderer=offscreen,
            use_camera_obs=cfg.camera is not None,
            camera_names=cfg.camera or "frontview",
            camera_heights=cfg.image_size,
            camera_widths=cfg.image_size,
            control_freq=20,
            horizon=cfg.steps * cfg.control_steps + 1,
            ignore_done=True,
            hard_reset=False,
        )
        self._set_seed(seed)
        self._make_specs()

    # -- specs ----------------------------------------------------------------------------
    def _group_specs(self, dims: list[int]) -> dict[str, Composite]:
        cfg = self.cfg

        def agent_spec(shape):
            d = shape[-1]
            return {
                keys.OBSERVATION: Composite(state=Unbounded(shape=shape), shape=shape[:-1]),
                keys.ACTION: Bounded(-10.0, 10.0, shape=(*shape[:-1], d)),
                keys.REWARD: Unbounded(shape=(*shape[:-1], 1)),
                "grasping": Categorical(2, shape=shape[:-1], dtype=torch.bool),
            }

        if cfg.homogeneous:
            return {
                keys.AGENTS: Composite(agent_spec((cfg.n_agents, dims[0])), shape=(cfg.n_agents,))
            }
        return {
            a: Composite(agent_spec((d,)), shape=())
            for a, d in zip(self.agent_names, dims, strict=True)
        }

    def _make_specs(self):
        cfg = self.cfg
        dims = [cfg.state_dim(i) for i in range(cfg.n_agents)]
        groups = self._group_specs(dims)
        obs, act, rew = {}, {}, {}
        for name, spec in groups.items():
            shape = spec.shape
            obs[name] = Composite(
                {keys.OBSERVATION: spec[keys.OBSERVATION], "grasping": spec["grasping"]},
                shape=shape,
            )
            act[name] = Composite({keys.ACTION: spec[keys.ACTION]}, shape=shape)
            rew[name] = Composite({keys.REWARD: spec[keys.REWARD]}, shape=shape)
        obs[keys.OBSERVATION] = Composite(
            environment_state=Unbounded(shape=(6,)), environment_start=Unbounded(shape=(6,))
        )
        obs["scene"] = Composite(
            pot_pos=Unbounded(shape=(3,)),
            pot_quat=Unbounded(shape=(4,)),
            box_pos=Unbounded(shape=(3,)),
            box_quat=Unbounded(shape=(4,)),
            pot_height=Unbounded(shape=(1,)),
            eef_pos=Unbounded(shape=(cfg.n_agents, 3)),
        )
        obs["step_count"] = Bounded(0, cfg.steps, shape=(1,), dtype=torch.int64)
        if cfg.camera is not None:
            s = cfg.image_size
            obs["pixels"] = Bounded(0, 255, shape=(s, s, 3), dtype=torch.uint8)
        self.full_observation_spec = Composite(obs)
        self.full_action_spec = Composite(act)
        self.full_reward_spec = Composite(rew)
        flag = Categorical(2, shape=(1,), dtype=torch.bool)
        self.full_done_spec = Composite(
            done=flag.clone(), terminated=flag.clone(), truncated=flag.clone()
        )

    # -- frames ---------------------------------------------------------------------------
    def arm_states(self) -> list[np.ndarray]:
        """Each arm's state (see the module docstring), in its base frame."""
        return arm_states(self.scene, self.cfg.rotation, self._layout)

    def robosuite_action(self, actions: list[np.ndarray]) -> np.ndarray:
        """Per-arm mimicd actions -> robosuite's action vector."""
        return robosuite_action(actions, self.cfg.rotation)

    def _observe(self, raw: dict, count: int, reward: float | None = None) -> TensorDict:
        cfg, scene = self.cfg, self.scene
        states = [torch.from_numpy(s) for s in self.arm_states()]
        grasping = torch.from_numpy(scene.grasping())
        groups = {}
        if cfg.homogeneous:
            groups[keys.AGENTS] = TensorDict(
                {
                    keys.OBSERVATION: TensorDict({keys.STATE: torch.stack(states)}, [cfg.n_agents]),
                    "grasping": grasping,
                },
                batch_size=[cfg.n_agents],
            )
        else:
            for k, name in enumerate(self.agent_names):
                groups[name] = TensorDict(
                    {
                        keys.OBSERVATION: TensorDict({keys.STATE: states[k]}, []),
                        "grasping": grasping[k],
                    },
                    batch_size=[],
                )
        if reward is not None:  # a step, not a reset: every arm gets the task's reward
            for group in groups.values():
                group[keys.REWARD] = torch.full((*group.batch_size, 1), float(reward))
        data = scene.sim.data
        handles = self._handles()
        quat = _xyzw(data.body_xquat)
        done = torch.tensor([count >= cfg.steps - 1])
        out = TensorDict(
            {
                **groups,
                keys.OBSERVATION: TensorDict(
                    {
                        keys.ENVIRONMENT_STATE: torch.from_numpy(handles),
                        keys.ENVIRONMENT_START: torch.from_numpy(self._start.copy()),
                    },
                    [],
                ),
                "scene": TensorDict(
                    {
                        "pot_pos": torch.tensor(
                            data.body_xpos[scene.pot_body_id], dtype=torch.float32
                        ),
                        "pot_quat": torch.tensor(quat(scene.pot_body_id), dtype=torch.float32),
                        "box_pos": torch.tensor(
                            data.body_xpos[scene.box_body_id], dtype=torch.float32
                        ),
                        "box_quat": torch.tensor(quat(scene.box_body_id), dtype=torch.float32),
                        "pot_height": torch.tensor([scene.pot_height()], dtype=torch.float32),
                        "eef_pos": torch.tensor(
                            np.stack(scene.eef_positions()), dtype=torch.float32
                        ),
                    },
                    [],
                ),
                "step_count": torch.tensor([count]),
                "done": done,
                "terminated": torch.zeros_like(done),
                "truncated": done.clone(),
            },
            batch_size=[],
        )
        if cfg.camera is not None:
            image = raw[f"{cfg.camera}_image"][::-1].copy()  # MuJoCo renders bottom-up
            out["pixels"] = torch.from_numpy(image)
        return out

    # -- episodes -------------------------------------------------------------------------
    def episode_record(self, rollout: TensorDict) -> dict[str, np.ndarray]:
        """The scene of a rollout (batch ``[T − 1]``) over its T states, as
        :func:`mimicd.metrics.lift_success` reads it."""

        scene = self.full_observation_spec["scene"].keys()
        record = {k: rollout_states(rollout, ("scene", k)) for k in scene}
        record["pot_height"] = record["pot_height"].reshape(-1)
        if self.cfg.homogeneous:
            record["grasping"] = rollout_states(rollout, (keys.AGENTS, "grasping"))
        else:
            grasping = [rollout_states(rollout, (a, "grasping")) for a in self.agent_names]
            record["grasping"] = np.stack(grasping, 1)
        return record

    def render(self, camera: str = "frontview", size: int = 256) -> np.ndarray:
        """The scene now, from a robosuite camera: ``[size, size, 3]`` uint8 (the environment
        must have an offscreen renderer: ``offscreen=True`` or a ``LiftConfig.camera``)."""
        if not self.scene.has_offscreen_renderer:
            raise RuntimeError("LiftEnv.render needs LiftEnv(..., offscreen=True)")
        image = self.scene.sim.render(camera_name=camera, height=size, width=size)
        return np.ascontiguousarray(image[::-1])  # MuJoCo renders bottom-up

    def episode(self, seed: int, act, steps: int | None = None, film: tuple | None = None):
        """Reset with ``seed`` and step ``steps`` times (default: the episode's T − 1), the
        arms' actions from ``act(td, i)`` (one ``[D_i]`` per arm, agent order): the rollout
        (batch ``[steps]``) and, with ``film=(camera, size, every)``, the frames of every
        ``every``-th state (rendering costs ~50 ms a frame with OSMesa, 4× a simulation step;
        otherwise an empty list)."""
        frames = []
        self.set_seed(seed)
        td = self.reset()
        steps = self.cfg.steps - 1 if steps is None else steps
        t = iter(range(steps))

        def policy(td: TensorDict) -> TensorDict:
            i = next(t)
            if film is not None and i % film[2] == 0:
                frames.append(self.render(film[0], film[1]))
            return self.set_actions(td, act(td, i))

        rollout = self.rollout(steps, policy, auto_reset=False, tensordict=td)
        if film is not None and steps % film[2] == 0:
            frames.append(self.render(film[0], film[1]))  # the last state
        return rollout, frames

    def replay(self, seed: int, actions, film: tuple[str, int, int] | None = None):
        """Reset with ``seed`` and execute recorded actions (homogeneous arms: ``[T', N, D]``;
        otherwise one ``[T', D]`` per agent): the rollout, batch ``[T']``. The simulation is
        deterministic, so a demo's own seed and actions reproduce its states.

        ``film=(camera, size, every)`` also returns the frames of every ``every``-th state
        (:meth:`episode`): ``(rollout, frames)``."""
        if self.cfg.homogeneous:  # [T', N, D] -> one [T', D] per arm
            actions = torch.as_tensor(np.asarray(actions), dtype=torch.float32).unbind(1)
        per_arm = [torch.as_tensor(np.asarray(a), dtype=torch.float32) for a in actions]
        steps = per_arm[0].shape[0]
        rollout, frames = self.episode(seed, lambda td, i: [a[i] for a in per_arm], steps, film)
        return rollout if film is None else (rollout, frames)

    # -- EnvBase --------------------------------------------------------------------------
    def _set_seed(self, seed: int | None):
        rng = np.random.default_rng(0 if seed is None else int(seed))
        self.scene.rng = rng  # the arms' initial joint noise
        self.scene.placement_initializer.rng = rng  # the pot placement

    def _handles(self) -> np.ndarray:
        """Both handle positions now, world frame: ``[6]`` float32."""
        scene = self.scene
        return np.concatenate([scene._handle0_xpos, scene._handle1_xpos]).astype(np.float32)

    def _reset(self, tensordict: TensorDict | None = None, **kwargs) -> TensorDict:
        raw = self.scene.reset()
        self._layout = arm_layout(self.scene)
        self._start = self._handles()  # the placement this episode starts from
        return self._observe(raw, 0)

    def set_actions(self, td: TensorDict, actions) -> TensorDict:
        """Write one action per arm (each ``[D_i]``, in agent order) into ``td``, in this
        environment's layout (stacked under ``"agents"``, or one group per agent)."""
        if self.cfg.homogeneous:
            td[keys.AGENTS, keys.ACTION] = torch.stack([torch.as_tensor(a) for a in actions])
        else:
            for name, a in zip(self.agent_names, actions, strict=True):
                td[name, keys.ACTION] = torch.as_tensor(a)
        return td

    def _actions(self, tensordict: TensorDict) -> list[np.ndarray]:
        if self.cfg.homogeneous:
            return list(tensordict[keys.AGENTS, keys.ACTION].detach().cpu().numpy())
        return [tensordict[name, keys.ACTION].detach().cpu().numpy() for name in self.agent_names]

    def _step(self, tensordict: TensorDict) -> TensorDict:
        action = self.robosuite_action(self._actions(tensordict))
        reward = 0.0
        for _ in range(self.cfg.control_steps):
            raw, r, _, _ = self.scene.step(action)
            reward += r
        count = int(tensordict["step_count"]) + 1
        return self._observe(raw, count, reward / self.cfg.control_steps)

    def close(self, *, raise_if_closed: bool = True):
        scene = getattr(self, "scene", None)
        if scene is not None:
            scene.close()
            self.scene = None
        super().close(raise_if_closed=raise_if_closed)
