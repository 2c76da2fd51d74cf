"""Reach-Franka state, quaternion helpers and reward terms: pure batched torch functions.

Every quaternion here is (x, y, z, w), the franka_reach profile's order, and observed quaternions are
sign-canonical in the tool-down hemisphere (as the franka_reach profile). Terms take state tensors, not an env, so MuJoCo states and world-model
predictions are scored alike.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import torch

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


def quat_canonical(quat: torch.Tensor, reference: tuple[float, ...] = TOOL_DOWN) -> torch.Tensor:
    """The same rotation in the hemisphere of ``reference`` (q and -q are one rotation), as the ingest
    does for the franka_reach profile. Shape: (..., 4), (x, y, z, w)."""
    ref = torch.tensor(reference, dtype=quat.dtype, device=quat.device)
    return torch.where((quat * ref).sum(dim=-1, keepdim=True) < 0, -quat, quat)


def quat_mul(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Hamilton product a * b (rotate by b, then by a). Shapes: (..., 4), (x, y, z, w)."""
    av, aw = a[..., :3], a[..., 3:]
    bv, bw = b[..., :3], b[..., 3:]
    v = aw * bv + bw * av + torch.cross(av, bv, dim=-1)
    w = aw * bw - (av * bv).sum(dim=-1, keepdim=True)
    return torch.cat([v, w], dim=-1)


def quat_geodesic_angle(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Angle (rad, in [0, pi]) of the rotation between orientations a and b, sign-invariant. Shape: (...,).

    Args:
        a: Unit quaternions (x, y, z, w). Shape: (..., 4).
        b: Unit quaternions (x, y, z, w). Shape: (..., 4).
    """
    conj_a = torch.cat([-a[..., :3], a[..., 3:]], dim=-1)
    err = quat_mul(conj_a, b)
    # 2 atan2(|v|, |w|) rather than 2 acos(|w|): accurate near zero error, and |w| folds q ~ -q.
    return 2 * torch.atan2(torch.linalg.norm(err[..., :3], dim=-1), err[..., 3].abs())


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
    "ReachState",
    "action_rate_l2",
    "compute_rewards",
    "joint_vel_l2",
    "orientation_error",
    "position_error_l2",
    "position_tracking_exp",
    "quat_canonical",
    "quat_geodesic_angle",
    "quat_mul",
]
