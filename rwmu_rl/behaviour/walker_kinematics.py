"""Batched forward and inverse kinematics of the humanoid's two 6-joint legs, in the pelvis frame.

Each leg is the chain hip pitch, hip roll, hip yaw, knee, ankle pitch, ankle roll (profile order). Its geometry
is read once from the compiled MJCF (:func:`leg_chain_from_model`: each joint body's offset from its parent and
the joint's axis), so the IK follows the model the simulator steps, and is then plain tensors that travel in a
controller checkpoint. The end frame is the ankle roll link's: its origin (the ankle roll axis) and its rotation
(the sole's, which is axis-aligned with it).

:meth:`LegKinematics.inverse` is damped least squares (Levenberg-Marquardt) on the 6D pose error with the
geometric Jacobian of the revolute chain, a fixed number of iterations from the standing pose, all legs of all
envs at once; no Python loop over envs.
"""

from __future__ import annotations

import mujoco
import numpy as np
import torch

from rwmu_rl.errors import RobotError

LEG_JOINT_SUFFIXES = ("hip_pitch_joint", "hip_roll_joint", "hip_yaw_joint", "knee_joint", "ankle_pitch_joint",
                      "ankle_roll_joint")
"""The six joints of a leg, hip to foot, as the profile names them after ``left_`` / ``right_``."""


def leg_chain_from_model(model: mujoco.MjModel) -> tuple[torch.Tensor, torch.Tensor]:
    """The legs' body offsets and joint axes from a compiled humanoid model.

    Returns:
        ``offsets`` (2, 6, 3): each joint body's position in its parent's frame (m), left leg then right, the first
        relative to the pelvis; ``axes`` (2, 6, 3): each joint's unit axis in its body frame.

    Raises:
        RobotError: a leg joint is missing, sits off its body origin, or a leg body is rotated relative to its
            parent (the chain here assumes the shipped model's axis-aligned bodies).
    """
    offsets, axes = np.zeros((2, 6, 3)), np.zeros((2, 6, 3))
    for leg, side in enumerate(("left", "right")):
        for i, suffix in enumerate(LEG_JOINT_SUFFIXES):
            name = f"{side}_{suffix}"
            jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
            if jid < 0:
                raise RobotError(f"the model has no joint {name!r}; the walker needs the six leg joints "
                                 f"{LEG_JOINT_SUFFIXES} on each side")
            body = model.jnt_bodyid[jid]
            if np.abs(model.jnt_pos[jid]).max() > 1e-9 or np.abs(model.body_quat[body] - [1, 0, 0, 0]).max() > 1e-9:
                raise RobotError(f"joint {name!r}: the walker's leg chain needs joints at their body origins and "
                                 f"bodies aligned with their parents, got jnt_pos {model.jnt_pos[jid]} and body_quat "
                                 f"{model.body_quat[body]}")
            offsets[leg, i] = model.body_pos[body]
            axes[leg, i] = model.jnt_axis[jid]
    return torch.tensor(offsets, dtype=torch.float32), torch.tensor(axes, dtype=torch.float32)


def axis_angle_matrix(axis: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
    """Rotation matrices about unit axes (Rodrigues).

    Args:
        axis: Unit axes. Shape: (..., 3).
        angle: Angles (rad). Shape: (...).

    Returns:
        Shape: (..., 3, 3).
    """
    x, y, z = axis.unbind(dim=-1)
    zero = torch.zeros_like(x)
    k = torch.stack([zero, -z, y, z, zero, -x, -y, x, zero], dim=-1).reshape(*axis.shape[:-1], 3, 3)
    s, c = torch.sin(angle)[..., None, None], torch.cos(angle)[..., None, None]
    eye = torch.eye(3, dtype=axis.dtype, device=axis.device)
    return eye + s * k + (1 - c) * (k @ k)


def rotation_xyz(roll: torch.Tensor, pitch: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    """R = Rz(yaw) Ry(pitch) Rx(roll). Shape: (..., 3, 3) for angles of shape (...)."""
    ex = torch.tensor([1.0, 0.0, 0.0], dtype=roll.dtype, device=roll.device).expand(*roll.shape, 3)
    ey = torch.tensor([0.0, 1.0, 0.0], dtype=roll.dtype, device=roll.device).expand(*roll.shape, 3)
    ez = torch.tensor([0.0, 0.0, 1.0], dtype=roll.dtype, device=roll.device).expand(*roll.shape, 3)
    return axis_angle_matrix(ez, yaw) @ axis_angle_matrix(ey, pitch) @ axis_angle_matrix(ex, roll)


class LegKinematics(torch.nn.Module):
    """The two legs' kinematics; ``offsets`` and ``axes`` (2, 6, 3) are buffers (saved with a controller).

    Args:
        offsets: (2, 6, 3) joint body offsets, left leg then right (:func:`leg_chain_from_model`).
        axes: (2, 6, 3) joint axes.
        lower: (2, 6) joint lower limits (rad); the IK clamps to them.
        upper: (2, 6) joint upper limits (rad).
    """

    def __init__(self, offsets: torch.Tensor, axes: torch.Tensor, lower: torch.Tensor, upper: torch.Tensor):
        super().__init__()
        self.register_buffer("offsets", offsets.float())
        self.register_buffer("axes", axes.float())
        self.register_buffer("lower", lower.float())
        self.register_buffer("upper", upper.float())

    def forward_kinematics(self, q: torch.Tensor, *, with_joints: bool = False):
        """Ankle-roll frame of each leg in the pelvis frame.

        Args:
            q: Leg joint angles (rad), hip pitch to ankle roll. Shape: (batch, 2, 6).
            with_joints: also return each joint's position and world axis (the Jacobian's inputs).

        Returns:
            ``pos`` (batch, 2, 3) m and ``rot`` (batch, 2, 3, 3); with ``with_joints`` also ``joint_pos``
            (batch, 2, 6, 3) and ``joint_axis`` (batch, 2, 6, 3), pelvis frame.
        """
        batch = q.shape[0]
        rot = torch.eye(3, dtype=q.dtype, device=q.device).expand(batch, 2, 3, 3)
        pos = torch.zeros(batch, 2, 3, dtype=q.dtype, device=q.device)
        joint_rot = axis_angle_matrix(self.axes.expand(batch, 2, 6, 3), q)  # (batch, 2, 6, 3, 3)
        joint_pos, joint_axis = [], []
        for i in range(6):  # the chain's six links, not envs
            pos = pos + (rot @ self.offsets[:, i, :, None]).squeeze(-1)
            joint_pos.append(pos)
            joint_axis.append((rot @ self.axes[:, i, :, None]).squeeze(-1))
            rot = rot @ joint_rot[:, :, i]
        if not with_joints:
            return pos, rot
        return pos, rot, torch.stack(joint_pos, dim=2), torch.stack(joint_axis, dim=2)

    def inverse(self, pos_target: torch.Tensor, rot_target: torch.Tensor, q_init: torch.Tensor, *,
                iterations: int = 8, damping: float = 1e-4) -> torch.Tensor:
        """Leg joint angles that put each ankle-roll frame at a target pose (pelvis frame).

        Args:
            pos_target: Ankle roll origin (m). Shape: (batch, 2, 3).
            rot_target: Foot rotation. Shape: (batch, 2, 3, 3).
            q_init: Start angles (rad). Shape: (batch, 2, 6).
            iterations: Levenberg-Marquardt steps.
            damping: lambda of (J^T J + lambda I) dq = J^T e.

        Returns:
            Joint angles within the joint limits (rad). Shape: (batch, 2, 6).
        """
        q = q_init
        eye = damping * torch.eye(6, dtype=q.dtype, device=q.device)
        for _ in range(iterations):
            pos, rot, joint_pos, joint_axis = self.forward_kinematics(q, with_joints=True)
            err_pos = pos_target - pos
            # Small-angle orientation error: vee of the skew part of R_t R^T (exact direction, |e| = sin angle).
            m = rot_target @ rot.transpose(-1, -2)
            err_rot = 0.5 * torch.stack([m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0],
                                         m[..., 1, 0] - m[..., 0, 1]], dim=-1)
            err = torch.cat([err_pos, err_rot], dim=-1)  # (batch, 2, 6)
            # Revolute joint i: d pos = a_i x (p_end - p_i) dq_i, d rot = a_i dq_i.
            jac_pos = torch.linalg.cross(joint_axis, pos[:, :, None, :] - joint_pos, dim=-1)
            jac = torch.cat([jac_pos, joint_axis], dim=-1).transpose(-1, -2)  # (batch, 2, 6 errors, 6 joints)
            jt = jac.transpose(-1, -2)
            dq = torch.linalg.solve(jt @ jac + eye, (jt @ err[..., None])).squeeze(-1)
            q = torch.minimum(torch.maximum(q + dq, self.lower), self.upper)
        return q


__all__ = ["LEG_JOINT_SUFFIXES", "LegKinematics", "axis_angle_matrix", "leg_chain_from_model", "rotation_xyz"]
