"""The robot in 3D: each geom of the profile's MuJoCo model, posed by forward kinematics of the logged joints.

The dataset holds joint positions and projected gravity but no base pose, so the base is drawn at the model's
standing height with zero yaw and the roll and pitch that reproduce the logged gravity
(:func:`base_quat_from_gravity`); the limbs follow the logged joint angles through MuJoCo's forward kinematics of the
profile's model (:data:`ROBOT_MODELS`). Feet may dip into or float above the floor: the base height is not logged.
The arm's base is fixed to the world, so its state needs (and has) no gravity. Only the forward kinematics loops over
frames; the poses go out in one ``send_columns`` call per geom.
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np
import rerun as rr

from rwmu_data.profile import Profile
from rwmu_models.model import STATE_KEY
from rwmu_rl.quat import from_mujoco, to_mujoco
from rwmu_rl.robots.arm import ArmModel
from rwmu_rl.robots.humanoid import HumanoidModel
from rwmu_rl.robots.quadruped import QuadrupedModel
from rwmu_rl.tasks.state import split_features
from rwmu_viz.recording import time_indexes

ROBOT_MODELS = {"anymal_d": QuadrupedModel, "unitree_g1": HumanoidModel, "franka_reach": ArmModel}
"""Profile name -> the robot model whose ``compile()`` gives the MuJoCo model drawn in 3D."""


def base_quat_from_gravity(gravity_b: np.ndarray) -> np.ndarray:
    """Base orientation (x, y, z, w) with zero yaw whose projected gravity is ``gravity_b`` (..., 3).

    With R = Ry(pitch) Rx(roll), R^T (0, 0, -1) = (sin p, -sin r cos p, -cos r cos p).
    """
    g = np.asarray(gravity_b, dtype=np.float64)
    g = g / np.maximum(np.linalg.norm(g, axis=-1, keepdims=True), 1e-9)
    pitch = np.arcsin(np.clip(g[..., 0], -1.0, 1.0))
    roll = np.arctan2(-g[..., 1], -g[..., 2])
    cp, sp, cr, sr = np.cos(pitch / 2), np.sin(pitch / 2), np.cos(roll / 2), np.sin(roll / 2)
    return np.stack([cp * sr, sp * cr, -sp * sr, cp * cr], axis=-1)


class RobotPoser:
    """Poses of a robot's geoms from joint positions (and, for a floating base, projected gravity) by MuJoCo
    kinematics. Works from the compiled robot's data: ``default_qpos`` and ``qpos_adr``, plus ``root_qpos_adr``
    when the base is free (the legged robots; the arm has none, its base is fixed to the world)."""

    def __init__(self, profile: str = "anymal_d"):
        self.robot = ROBOT_MODELS[profile](profile=profile).compile()
        m = self.robot.model
        self.root = getattr(self.robot, "root_qpos_adr", None)
        self.data = mujoco.MjData(m)
        self.geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] != 0]  # not the world's (floor)
        # Entity names: the geom's own, else its body's and its id (most of the humanoid's geoms are unnamed).
        self.names = [m.geom(g).name or f"{m.body(m.geom_bodyid[g]).name}_geom_{g}" for g in self.geoms]

    def poses(self, joint_pos: np.ndarray, gravity_b: np.ndarray | None = None, base_pos: np.ndarray | None = None,
              base_quat: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Geom positions (T, G, 3) and quaternions (T, G, 4) as x, y, z, w, world frame.

        ``base_pos`` (T, 3) and ``base_quat`` (T, 4, x y z w) place a free base where a simulator had it; without
        them it stands at the model's standing height with the roll and pitch of ``gravity_b`` (T, 3), level when
        that is None too. A fixed base ignores all three."""
        r, m, d = self.robot, self.robot.model, self.data
        if base_quat is None and gravity_b is not None:
            base_quat = base_quat_from_gravity(gravity_b)
        pos = np.zeros((len(joint_pos), len(self.geoms), 3))
        quat = np.zeros((len(joint_pos), len(self.geoms), 4))
        q = np.zeros(4)
        for t in range(len(joint_pos)):
            d.qpos[:] = r.default_qpos
            if self.root is not None and base_quat is not None:
                d.qpos[self.root + 3:self.root + 7] = to_mujoco(base_quat[t])
            if self.root is not None and base_pos is not None:
                d.qpos[self.root:self.root + 3] = base_pos[t]
            d.qpos[r.qpos_adr] = joint_pos[t]
            mujoco.mj_kinematics(m, d)
            for i, g in enumerate(self.geoms):
                pos[t, i] = d.geom_xpos[g]
                mujoco.mju_mat2Quat(q, d.geom_xmat[g])
                quat[t, i] = from_mujoco(q)
        return pos, quat

    def log(self, rec: rr.RecordingStream, root: str, steps: np.ndarray, fps: float, joint_pos: np.ndarray,
            gravity_b: np.ndarray | None, *, rgba: Sequence[int] | None = None, offset: Sequence[float] | None = None,
            timeline: str = "frame", base_pos: np.ndarray | None = None,
            base_quat: np.ndarray | None = None) -> None:
        """Log every geom as a static primitive under ``root/<geom>`` and its pose over time."""
        m = self.robot.model
        if offset is not None:
            rec.log(root, rr.Transform3D(translation=offset), static=True)
        pos, quat = self.poses(joint_pos, gravity_b, base_pos, base_quat)
        for i, (g, name) in enumerate(zip(self.geoms, self.names, strict=True)):
            path = f"{root}/{name}"
            color = rgba if rgba is not None else tuple(int(255 * c) for c in m.geom_rgba[g])
            size = m.geom_size[g]
            kind = m.geom_type[g]
            if kind == mujoco.mjtGeom.mjGEOM_BOX:
                shape = rr.Boxes3D(half_sizes=[size], colors=[color], fill_mode="solid")
            elif kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
                shape = rr.Capsules3D(lengths=[2 * size[1]], radii=[size[0]], translations=[[0, 0, -size[1]]],
                                      colors=[color])
            elif kind == mujoco.mjtGeom.mjGEOM_CYLINDER:  # both centred on the origin along z
                shape = rr.Cylinders3D(lengths=[2 * size[1]], radii=[size[0]], colors=[color], fill_mode="solid")
            elif kind == mujoco.mjtGeom.mjGEOM_SPHERE:
                shape = rr.Ellipsoids3D(half_sizes=[[size[0]] * 3], colors=[color], fill_mode="solid")
            else:
                shape = rr.Points3D([[0, 0, 0]], radii=[0.03], colors=[color])
            rec.log(path, shape, static=True)
            rec.send_columns(path, indexes=time_indexes(steps, fps, timeline),
                             columns=rr.Transform3D.columns(translation=pos[:, i], quaternion=quat[:, i]))


def robot_inputs(profile: Profile, state: np.ndarray) -> tuple[np.ndarray, np.ndarray | None] | None:
    """(joint positions, projected gravity or None) of raw states (T, S), or None without one position per
    profile joint. The arm's state has no gravity: its base is fixed."""
    rs = split_features(profile, {STATE_KEY: state})
    if rs.joint_pos is None or rs.joint_pos.shape[-1] != len(profile.joints):
        return None
    gravity = None if rs.projected_gravity_b is None else np.asarray(rs.projected_gravity_b)
    return np.asarray(rs.joint_pos), gravity


def poser_for(profile: Profile) -> RobotPoser | None:
    """The profile's robot, or None for a profile with no model to draw."""
    return RobotPoser(profile.name) if profile.name in ROBOT_MODELS else None


def log_target(rec: rr.RecordingStream, path: str, steps: np.ndarray, fps: float, target_pos: np.ndarray,
               timeline: str = "step") -> None:
    """The arm's commanded end-effector position (T, 3) as an orange point that moves with each new target."""
    rec.log(path, rr.Points3D([[0.0, 0.0, 0.0]], radii=[0.02], colors=[(255, 160, 40)]), static=True)
    rec.send_columns(path, indexes=time_indexes(steps, fps, timeline), columns=rr.Transform3D.columns(
        translation=np.asarray(target_pos, dtype=np.float32)))
