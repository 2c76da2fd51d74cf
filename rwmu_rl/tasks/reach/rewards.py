"""Reach-Franka state and reward terms: pure batched torch functions.

Quaternions are rwmu's (x, y, z, w) (:mod:`rwmu_rl.quat`), and observed ones are sign-canonical in the tool-down
hemisphere (:data:`TOOL_DOWN`, the franka_reach profile's ``quat_reference``). Terms take state tensors, not an
env, so MuJoCo states and world-model predictions are scored alike.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import torch

from rwmu_rl.quat import quat_geodesic_angle
from rwmu_rl.tasks.reach.config import ReachTaskConfig


@dataclass
class ReachState:
    """An arm's state in the franka_reach profile's ``observation.state`` layout; fields (num_envs, dim)."""

    joint_pos: torch.Tensor
    """Joint angles (rad), profile order. Shape: (num_envs, 7)."""
    joint_vel: torch.Tensor
    """Joint velocities (rad/s). Shape: (num_envs, 7)."""
    ee_pos_w: torch.Tensor
    """End-effector (TCP) position, world (m). Shape: (num_envs, 3)."""
    ee_quat_w: torch.Tensor
    """End-effector orientation (x, y, z, w), body to world, w >= 0. Shape: (num_envs, 4)."""

    def join(self) -> torch.Tensor:
        """The ``observation.state`` vector in profile order. Shape: (num_envs, 21)."""
        return torch.cat([getattr(self, f.name) for f in fields(self)], dim=-1)

    @classmethod
    def split(cls, state: torch.Tensor) -> ReachState:
        """The inverse of :meth:`join`, for a (..., 21) tensor (e.g. a world model's prediction)."""
        joint_pos, joint_vel, ee_pos_w, ee_quat_w = torch.split(state, [7, 7, 3, 4], dim=-1)
        return cls(joint_pos=joint_pos, joint_vel=joint_vel, ee_pos_w=ee_pos_w, ee_quat_w=ee_quat_w)


TOOL_DOWN = (1.0, 0.0, 0.0, 0.0)
"""The franka_reach profile's ``quat_reference``: the tool pointing down, where w = 0."""


def position_error_l2(ee_pos_w: torch.Tensor, target_pos_w: torch.Tensor) -> torch.Tensor:
    """|p - p*|_2 (m). Shape: (num_envs,)."""
    return torch.linalg.norm(ee_pos_w - target_pos_w, dim=-1)


def position_tracking_exp(ee_pos_w: torch.Tensor, target_pos_w: torch.Tensor, sigma_m2: float) -> torch.Tensor:
    """exp(-|p - p*|^2 / sigma), 1 on target. Shape: (num_envs,)."""
    return torch.exp(-torch.sum(torch.square(ee_pos_w - target_pos_w), dim=-1) / sigma_m2)


def orientation_error(ee_quat_w: torch.Tensor, target_quat_w: torch.Tensor) -> torch.Tensor:
    """Geodesic angle (rad) between the end-effector and target orientations. Shape: (num_envs,)."""
    return quat_geodesic_angle(ee_quat_w, target_quat_w)


def action_rate_l2(action: torch.Tensor, prev_action: torch.Tensor) -> torch.Tensor:
    """|a - a_prev|^2. Shape: (num_envs,)."""
    return torch.sum(torch.square(action - prev_action), dim=-1)


def joint_vel_l2(joint_vel: torch.Tensor) -> torch.Tensor:
    """|qd|^2 (rad^2/s^2). Shape: (num_envs,)."""
    return torch.sum(torch.square(joint_vel), dim=-1)


def compute_rewards(cfg: ReachTaskConfig, state: ReachState, command: torch.Tensor, action: torch.Tensor,
                    prev_action: torch.Tensor) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Weighted sum of the task's reward terms, each weighted term also returned for logging.

    r = sum_i w_i * f_i * (dt if ``cfg.scale_rewards_by_dt`` else 1); terms with weight 0.0 are skipped.

    Args:
        cfg: Task config (weights, kernel width, dt).
        state: State after the step. Fields (num_envs, dim).
        command: Target pose, position 3 (m, world) then quaternion 4 (x, y, z, w). Shape: (num_envs, 7).
        action: Action of this step. Shape: (num_envs, 7).
        prev_action: Action of the previous step (zeros at an episode start). Shape: (num_envs, 7).

    Returns:
        total (num_envs,) and {term name: weighted term (num_envs,)}.
    """
    w = cfg.weights
    target_pos_w, target_quat_w = command[:, :3], command[:, 3:7]
    raw: dict[str, torch.Tensor] = {}
    if w.position_error:
        raw["position_error"] = position_error_l2(state.ee_pos_w, target_pos_w)
    if w.position_tracking:
        raw["position_tracking"] = position_tracking_exp(state.ee_pos_w, target_pos_w, cfg.position_tracking_sigma_m2)
    if w.orientation_error:
        raw["orientation_error"] = orientation_error(state.ee_quat_w, target_quat_w)
    if w.action_rate:
        raw["action_rate"] = action_rate_l2(action, prev_action)
    if w.joint_vel:
        raw["joint_vel"] = joint_vel_l2(state.joint_vel)
    scale = cfg.dt_s if cfg.scale_rewards_by_dt else 1.0
    terms = {name: getattr(w, name) * scale * value for name, value in raw.items()}
    total = torch.zeros(command.shape[0], dtype=command.dtype, device=command.device)
    for value in terms.values():
        total = total + value
    return total, terms


__all__ = [
    "TOOL_DOWN",
    "ReachState",
    "action_rate_l2",
    "compute_rewards",
    "joint_vel_l2",
    "orientation_error",
    "position_error_l2",
    "position_tracking_exp",
]
