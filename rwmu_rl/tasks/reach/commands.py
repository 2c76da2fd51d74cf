"""Reach-Franka targets: end-effector poses drawn in the task's box, shared by the MuJoCo env and imagination."""

from __future__ import annotations

import torch

from rwmu_rl.quat import quat_canonical, quat_mul
from rwmu_rl.tasks.reach.config import TargetConfig
from rwmu_rl.tasks.reach.rewards import TOOL_DOWN


def _axis_quat(axis: int, angle: torch.Tensor) -> torch.Tensor:
    """Rotations by ``angle`` (n,) rad about world axis 0, 1 or 2, as (n, 4) (x, y, z, w)."""
    quat = torch.zeros(angle.shape[0], 4, dtype=angle.dtype, device=angle.device)
    quat[:, axis] = torch.sin(angle / 2)
    quat[:, 3] = torch.cos(angle / 2)
    return quat


def sample_target_poses(cfg: TargetConfig, num_envs: int, *, generator: torch.Generator | None = None,
                        device: torch.device | str | None = None) -> torch.Tensor:
    """Draw target TCP poses: uniform in the box, pointing down, then tilted about world x, y and turned about z.

    q = R_z(yaw) R_y(tilt_y) R_x(tilt_x) R_x(pi), made sign-canonical in the tool-down hemisphere (the
    profile's ``quat_reference``), so that small tilts around the pointing-down pose keep continuous numbers.

    Returns:
        Position 3 (m, world) then quaternion 4 (x, y, z, w). Shape: (num_envs, 7).
    """
    ranges = (cfg.pos_x_range_m, cfg.pos_y_range_m, cfg.pos_z_range_m, cfg.tilt_range_rad, cfg.tilt_range_rad,
              cfg.yaw_range_rad)
    low = torch.tensor([r[0] for r in ranges], device=device)
    high = torch.tensor([r[1] for r in ranges], device=device)
    u = low + (high - low) * torch.rand(num_envs, 6, generator=generator, device=device)
    down = _axis_quat(0, torch.full((num_envs,), torch.pi, device=device))
    quat = quat_mul(_axis_quat(2, u[:, 5]), quat_mul(_axis_quat(1, u[:, 4]), quat_mul(_axis_quat(0, u[:, 3]), down)))
    return torch.cat([u[:, :3], quat_canonical(quat, TOOL_DOWN)], dim=-1)


__all__ = ["sample_target_poses"]
