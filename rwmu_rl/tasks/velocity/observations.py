"""The policy observation of the velocity task (rwm-u.tex, Table "Policy observation space").

Layout for J joints: lin vel 0:3, ang vel 3:6, gravity 6:9, command 9:12, joint pos 12:12+J,
joint vel 12+J:12+2J, last action 12+2J:12+3J; ANYmal D (J = 12): 48, Unitree G1 (J = 29): 99.
Joint positions are relative to the default pose unless ``cfg.obs_joint_pos_relative`` is False.
No scaling or noise is applied here (the paper lists none); an env may add noise to the result.
"""

from __future__ import annotations

import torch

from rwmu_rl.tasks.state import RobotState
from rwmu_rl.tasks.velocity.config import TaskError, VelocityTaskConfig

_FIELDS = ("base_lin_vel_b", "base_ang_vel_b", "projected_gravity_b", "joint_pos", "joint_vel")


def observation_slices(num_joints: int) -> dict[str, slice]:
    """Where each entry sits in the policy observation of a robot with ``num_joints`` joints."""
    j = num_joints
    return {
        "base_lin_vel_b": slice(0, 3),
        "base_ang_vel_b": slice(3, 6),
        "projected_gravity_b": slice(6, 9),
        "command": slice(9, 12),
        "joint_pos": slice(12, 12 + j),
        "joint_vel": slice(12 + j, 12 + 2 * j),
        "last_action": slice(12 + 2 * j, 12 + 3 * j),
    }


def observation_noise_std(num_joints: int, *, base_lin_vel: float = 0.0, base_ang_vel: float = 0.0,
                          gravity: float = 0.0, joint_pos: float = 0.0, joint_vel: float = 0.0) -> torch.Tensor:
    """Per-entry std of Gaussian observation noise (the command and the last action stay exact).

    Returns:
        Shape: (observation_dim(num_joints),).
    """
    std = torch.zeros(observation_dim(num_joints))
    for name, value in (("base_lin_vel_b", base_lin_vel), ("base_ang_vel_b", base_ang_vel),
                        ("projected_gravity_b", gravity), ("joint_pos", joint_pos), ("joint_vel", joint_vel)):
        std[observation_slices(num_joints)[name]] = value
    return std


def observation_dim(num_joints: int) -> int:
    """Policy observation size: 12 + 3 * num_joints (48 for ANYmal D, 99 for Unitree G1)."""
    return 12 + 3 * num_joints


def policy_observation(cfg: VelocityTaskConfig, state: RobotState, command: torch.Tensor,
                       last_action: torch.Tensor) -> torch.Tensor:
    """Concatenate the policy observation from a robot state, the command and the last action.

    Args:
        cfg: Task config (default joint pose, relative or absolute joint positions).
        state: Robot state; reads velocities, gravity, joint positions and velocities. Fields (num_envs, dim).
        command: Velocity command (c_x, c_y, c_yaw). Shape: (num_envs, 3).
        last_action: Action applied at the previous step. Shape: (num_envs, num_joints).

    Returns:
        The observation. Shape: (num_envs, 12 + 3 * num_joints).

    Raises:
        TaskError: a state field is missing, or the joint count differs from the config's.
    """
    missing = [name for name in _FIELDS if getattr(state, name) is None]
    if missing:
        raise TaskError(f"policy_observation needs state fields {missing}, got None")
    joint_pos = state.joint_pos
    if joint_pos.shape[-1] != cfg.num_joints or last_action.shape[-1] != cfg.num_joints:
        raise TaskError(f"joint_pos has {joint_pos.shape[-1]} joints and last_action {last_action.shape[-1]}, but "
                        f"the {cfg.robot!r} config has {cfg.num_joints}; use the config preset of the robot")
    if cfg.obs_joint_pos_relative:
        joint_pos = joint_pos - torch.as_tensor(cfg.default_joint_pos, dtype=joint_pos.dtype,
                                                device=joint_pos.device)
    return torch.cat([state.base_lin_vel_b, state.base_ang_vel_b, state.projected_gravity_b, command,
                      joint_pos, state.joint_vel, last_action], dim=-1)


__all__ = ["observation_dim", "observation_noise_std", "observation_slices", "policy_observation"]
