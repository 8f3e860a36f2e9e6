"""robosuite's side of the two-arm lift: the TwoArmLift scene with a box between the arms, the
arms' controllers, their frames and end-effector poses, and the continuous 6-D rotation that
observations and actions use. :mod:`mimicd.envs.lift` wraps it as a TorchRL environment.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from mimicd.config.lift import ROTATIONS, LiftConfig  # noqa: F401  (importable from here)

# The grasp orientation of both arms in their base frames: the arm's home orientation turned
# about its own axes by Rx(−π/2), then Rz(π/2) (DESIGN.md §7): the gripper points along the
# base's x, fingers closing along its y. Position-only arms hold it.
HOME = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


GRASP_ORIENTATION = (
    Rotation.from_matrix(HOME)
    * Rotation.from_euler("x", -np.pi / 2)
    * Rotation.from_euler("z", np.pi / 2)
)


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
def pot_sampler(cfg: LiftConfig):
    """robosuite's sampler of the pot placement: uniform within ``pot_range`` of the working
    point ``pot_offset`` on the table top, the pot turned by π."""
    from robosuite.utils.placement_samplers import UniformRandomSampler

    table_top = np.array((0.0, 0.0, 0.8))  # TwoArmLift's table offset
    return UniformRandomSampler(
        name="PotSampler",
        x_range=[-cfg.pot_range, cfg.pot_range],
        y_range=[-cfg.pot_range, cfg.pot_range],
        rotation=np.pi,
        ensure_object_boundary_in_range=False,
        ensure_valid_placement=True,
        reference_pos=table_top + np.array((*cfg.pot_offset, 0.0)),
    )


def _scene_class():
    """:class:`ObstacleTwoArmLift`, built on first use (importing robosuite takes seconds)."""
    global ObstacleTwoArmLift
    if "ObstacleTwoArmLift" in globals():
        return ObstacleTwoArmLift
    from robosuite.environments.manipulation.two_arm_lift import TwoArmLift
    from robosuite.models.objects import BoxObject

    class ObstacleTwoArmLift(TwoArmLift):
        """robosuite's ``TwoArmLift`` with a free box obstacle at the table centre and the pot
        placed around a working point (see the module docstring)."""

        def __init__(self, cfg: LiftConfig, **kwargs):
            self.cfg = cfg
            super().__init__(
                table_full_size=cfg.table_full_size,
                placement_initializer=pot_sampler(cfg),
                **kwargs,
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
