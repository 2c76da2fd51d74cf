"""Velocity commands: uniform draws with a standing share, per-env resample timers, and the safety-box
sampler the paper uses to collect data on the real robot (rwm-u.tex, "Real-World Data Collection").

A command is (c_x, c_y, c_yaw): base-frame linear velocity in m/s and yaw rate in rad/s. Every
function takes an optional ``torch.Generator`` (on the same device as the tensors) so that a seed
fixes the draws; timers are passed in and returned.
"""

from __future__ import annotations

import torch

from rwmu_rl.tasks.velocity.config import CommandConfig, SafeCommandConfig


def sample_commands(cfg: CommandConfig, num_envs: int, *, generator: torch.Generator | None = None,
                    device: torch.device | str | None = None) -> torch.Tensor:
    """Draw commands uniformly in the configured ranges; a ``standing_share`` of them are exactly zero.

    Returns:
        Commands. Shape: (num_envs, 3).
    """
    ranges = (cfg.lin_vel_x_range, cfg.lin_vel_y_range, cfg.ang_vel_z_range)
    low = torch.tensor([r[0] for r in ranges], device=device)
    high = torch.tensor([r[1] for r in ranges], device=device)
    u = torch.rand(num_envs, 3, generator=generator, device=device)
    standing = torch.rand(num_envs, generator=generator, device=device) < cfg.standing_share
    command = low + (high - low) * u
    return torch.where(standing[:, None], torch.zeros_like(command), command)


def sample_resample_steps(cfg: CommandConfig, num_envs: int, *, generator: torch.Generator | None = None,
                          device: torch.device | str | None = None) -> torch.Tensor:
    """Draw how many control steps each new command is held, uniform in ``resample_interval_steps`` (inclusive).

    Returns:
        Steps left. Shape: (num_envs,) int64.
    """
    lo, hi = cfg.resample_interval_steps
    return torch.randint(lo, hi + 1, (num_envs,), generator=generator, device=device)


def update_commands(cfg: CommandConfig, command: torch.Tensor, steps_left: torch.Tensor, *,
                    force: torch.Tensor | None = None, generator: torch.Generator | None = None
                    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Count one control step down and resample the commands whose time is up (or that are forced).

    A command drawn with ``steps_left = n`` is held for exactly n calls. Random numbers are drawn for
    every env on every call, so the draws do not depend on which envs resample.

    Args:
        cfg: Command ranges and resample interval.
        command: Current commands. Shape: (num_envs, 3).
        steps_left: Steps each command is still held. Shape: (num_envs,) int.
        force: Envs to resample now regardless of their timer (e.g. just reset). Shape: (num_envs,) bool.
        generator: Random generator on the tensors' device.

    Returns:
        New commands (num_envs, 3), new steps left (num_envs,), and the resampled mask (num_envs,) bool.
    """
    num_envs = command.shape[0]
    steps_left = steps_left - 1
    resample = steps_left <= 0
    if force is not None:
        resample = resample | force
    new_command = sample_commands(cfg, num_envs, generator=generator, device=command.device).to(command.dtype)
    new_steps = sample_resample_steps(cfg, num_envs, generator=generator, device=command.device)
    command = torch.where(resample[:, None], new_command, command)
    steps_left = torch.where(resample, new_steps.to(steps_left.dtype), steps_left)
    return command, steps_left, resample


def integrate_command(pose_w: torch.Tensor, command: torch.Tensor, duration_s: torch.Tensor,
                      substeps: int) -> torch.Tensor:
    """Planar poses reached by holding each command for its duration, by the midpoint rule.

    The base-frame velocity (c_x, c_y) is rotated into the world by the yaw at each substep's midpoint,
    yaw advancing at c_yaw; exact for straight lines and turns in place, second order on arcs.

    Args:
        pose_w: Start poses (x, y, yaw) in the world (odometry) frame, in m and rad. Shape: (num_envs, 3).
        command: Commands (c_x, c_y, c_yaw). Shape: (num_envs, 3).
        duration_s: How long each command is held, in s. Shape: (num_envs,).
        substeps: Integration steps over the duration.

    Returns:
        The path, start pose first and final pose last. Shape: (num_envs, substeps + 1, 3).
    """
    h = (duration_s / substeps)[:, None]  # (num_envs, 1)
    k = torch.arange(substeps, device=pose_w.device, dtype=pose_w.dtype)  # (substeps,)
    yaw_mid = pose_w[:, 2:3] + command[:, 2:3] * h * (k + 0.5)  # (num_envs, substeps)
    cos, sin = torch.cos(yaw_mid), torch.sin(yaw_mid)
    dx = (command[:, 0:1] * cos - command[:, 1:2] * sin) * h
    dy = (command[:, 0:1] * sin + command[:, 1:2] * cos) * h
    zero = torch.zeros_like(pose_w[:, :1])
    x = pose_w[:, 0:1] + torch.cat([zero, torch.cumsum(dx, dim=1)], dim=1)
    y = pose_w[:, 1:2] + torch.cat([zero, torch.cumsum(dy, dim=1)], dim=1)
    yaw = pose_w[:, 2:3] + command[:, 2:3] * h * torch.arange(substeps + 1, device=pose_w.device,
                                                               dtype=pose_w.dtype)
    return torch.stack([x, y, yaw], dim=-1)


def in_box(xy_w: torch.Tensor, half_extent_m: tuple[float, float]) -> torch.Tensor:
    """True where |x| <= half_x and |y| <= half_y. Shape: the leading shape of ``xy_w`` (..., 2)."""
    return (xy_w[..., 0].abs() <= half_extent_m[0]) & (xy_w[..., 1].abs() <= half_extent_m[1])


def command_toward_origin(pose_w: torch.Tensor, duration_s: torch.Tensor, speed_mps: float) -> torch.Tensor:
    """Base-frame command that walks straight at the origin, no turning, stopping there at the latest.

    The speed is min(speed, distance / duration); a robot at the origin gets the zero command.

    Args:
        pose_w: Poses (x, y, yaw) in the world frame. Shape: (num_envs, 3).
        duration_s: How long the command is held, in s. Shape: (num_envs,).
        speed_mps: Walking speed toward the origin.

    Returns:
        Commands (c_x, c_y, 0). Shape: (num_envs, 3).
    """
    to_origin_w = -pose_w[:, :2]
    distance = torch.linalg.vector_norm(to_origin_w, dim=1)
    speed = torch.minimum(torch.full_like(distance, speed_mps), distance / duration_s)
    v_w = to_origin_w * (speed / distance.clamp_min(1e-9))[:, None]
    cos, sin = torch.cos(pose_w[:, 2]), torch.sin(pose_w[:, 2])
    # World to base frame: rotate by -yaw.
    c_x = cos * v_w[:, 0] + sin * v_w[:, 1]
    c_y = -sin * v_w[:, 0] + cos * v_w[:, 1]
    return torch.stack([c_x, c_y, torch.zeros_like(c_x)], dim=1)


def sample_safe_commands(cmd_cfg: CommandConfig, safe_cfg: SafeCommandConfig, pose_w: torch.Tensor,
                         duration_s: torch.Tensor, *, generator: torch.Generator | None = None
                         ) -> tuple[torch.Tensor, torch.Tensor]:
    """Draw commands whose integrated motion stays in the safety box, falling back toward the origin.

    Each env draws from ``cmd_cfg``; a draw is accepted if its integrated path (or final pose only,
    ``safe_cfg.check_full_path=False``) lies in the box; envs without an accepted draw after
    ``max_retries`` redraws get :func:`command_toward_origin`. Re-centre the box by passing poses
    relative to a new origin.

    Args:
        cmd_cfg: Command ranges and standing share.
        safe_cfg: Box, retries, fallback speed, integration.
        pose_w: Current poses (x, y, yaw) relative to the box centre. Shape: (num_envs, 3).
        duration_s: How long each command will be held, in s. Shape: (num_envs,).
        generator: Random generator on the tensors' device.

    Returns:
        Commands (num_envs, 3) and the fallback mask (num_envs,) bool.
    """
    num_envs = pose_w.shape[0]

    def safe(command: torch.Tensor) -> torch.Tensor:
        path = integrate_command(pose_w, command, duration_s, safe_cfg.integration_substeps)
        inside = in_box(path[..., :2], safe_cfg.box_half_extent_m)
        return inside.all(dim=1) if safe_cfg.check_full_path else inside[:, -1]

    command = sample_commands(cmd_cfg, num_envs, generator=generator, device=pose_w.device).to(pose_w.dtype)
    ok = safe(command)
    for _ in range(safe_cfg.max_retries):
        candidate = sample_commands(cmd_cfg, num_envs, generator=generator, device=pose_w.device).to(pose_w.dtype)
        take = ~ok & safe(candidate)
        command = torch.where(take[:, None], candidate, command)
        ok = ok | take
    fallback = ~ok
    toward = command_toward_origin(pose_w, duration_s, safe_cfg.fallback_speed_mps)
    return torch.where(fallback[:, None], toward, command), fallback


__all__ = [
    "command_toward_origin",
    "in_box",
    "integrate_command",
    "sample_commands",
    "sample_resample_steps",
    "sample_safe_commands",
    "update_commands",
]
