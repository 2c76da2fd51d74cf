"""Configuration of the Reach-Franka task (rwm-u.tex benchmark task "Reach-Franka").

The paper names the task but not its terms; weights, command ranges and timing follow Isaac Lab's
``Isaac-Reach-Franka-v0`` (``manipulation/reach/reach_env_cfg.py``), which the authors' benchmarks build on,
except that the fine-grained position term is an exp kernel (as this repo's velocity tracking terms) where
Isaac Lab uses 1 - tanh(d / 0.1). The end effector is the TCP, so the command box is Isaac Lab's hand box
lowered by about the 0.1 m TCP offset at its top.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

from rwmu_rl.robots.arm import ARM_DEFAULT_JOINT_POS
from rwmu_rl.tasks.velocity.config import TaskError


def _check_range(name: str, value: tuple[float, float]) -> tuple[float, float]:
    if len(value) != 2 or not value[0] <= value[1]:
        raise TaskError(f"`{name}` must be a (low, high) pair with low <= high, got {value!r}")
    return (float(value[0]), float(value[1]))


@dataclass(kw_only=True)
class ReachRewardWeights:
    """Weight of each reward term, named as the term is logged; 0.0 switches a term off."""

    position_error: float = -0.2
    """|p - p*|_2 (m); Isaac Lab ``end_effector_position_tracking``."""
    position_tracking: float = 0.1
    """exp(-|p - p*|^2 / sigma); Isaac Lab's fine-grained term, as an exp kernel."""
    orientation_error: float = -0.1
    """Geodesic angle between the end-effector and target orientations (rad)."""
    action_rate: float = -1e-4
    """|a - a_prev|^2; Isaac Lab's start value (its curriculum raises it to -5e-3)."""
    joint_vel: float = -1e-4
    """|qd|^2 (rad^2/s^2)."""

    def items(self) -> list[tuple[str, float]]:
        """(term name, weight) pairs in declaration order."""
        return [(f.name, getattr(self, f.name)) for f in fields(self)]


@dataclass(kw_only=True)
class TargetConfig:
    """Target end-effector poses, world frame, drawn uniformly per env and resampled on a timer."""

    pos_x_range_m: tuple[float, float] = (0.35, 0.65)
    """Target x (m), in front of the base; Isaac Lab's."""
    pos_y_range_m: tuple[float, float] = (-0.2, 0.2)
    """Target y (m); Isaac Lab's."""
    pos_z_range_m: tuple[float, float] = (0.15, 0.45)
    """Target z of the TCP (m); Isaac Lab's hand box (0.15, 0.5) with its top lowered for the TCP offset."""
    yaw_range_rad: tuple[float, float] = (-math.pi / 2, math.pi / 2)
    """Rotation of the target about world z, after pointing the TCP down (rad)."""
    tilt_range_rad: tuple[float, float] = (-0.2, 0.2)
    """Rotation about world x and about world y away from pointing down, each drawn in this range (rad)."""
    resample_interval_s: float = 4.0
    """A target is held this long before a new one is drawn; Isaac Lab's resampling time."""

    def __post_init__(self) -> None:
        for name in ("pos_x_range_m", "pos_y_range_m", "pos_z_range_m", "yaw_range_rad", "tilt_range_rad"):
            setattr(self, name, _check_range(name, getattr(self, name)))
        if not self.resample_interval_s > 0:
            raise TaskError(f"`resample_interval_s` must be > 0, got {self.resample_interval_s}")


@dataclass(kw_only=True)
class ReachTaskConfig:
    """The Reach-Franka task: reward weights, targets, episode length. No failure terminations: time-outs only."""

    weights: ReachRewardWeights = field(default_factory=ReachRewardWeights)
    targets: TargetConfig = field(default_factory=TargetConfig)
    default_joint_pos: tuple[float, ...] = ARM_DEFAULT_JOINT_POS
    """Joint angles (rad) that a zero action commands: ``joint target = default + action_scale * action``."""
    position_tracking_sigma_m2: float = 0.01
    """sigma of the position exp kernel (m^2): 0.1 m error scores exp(-1)."""
    dt_s: float = 0.02
    """Control period (s), 50 Hz as the franka_reach profile."""
    episode_length_s: float = 12.0
    """Episode length (s); Isaac Lab's."""
    scale_rewards_by_dt: bool = True
    """Multiply each weighted term by dt, as Isaac Lab's reward manager does."""

    def __post_init__(self) -> None:
        self.default_joint_pos = tuple(float(q) for q in self.default_joint_pos)
        for name in ("position_tracking_sigma_m2", "dt_s", "episode_length_s"):
            if not getattr(self, name) > 0:
                raise TaskError(f"`{name}` must be > 0, got {getattr(self, name)!r}")

    @property
    def episode_length_steps(self) -> int:
        """Control steps per episode."""
        return max(1, round(self.episode_length_s / self.dt_s))

    @property
    def resample_interval_steps(self) -> int:
        """Control steps a target is held."""
        return max(1, round(self.targets.resample_interval_s / self.dt_s))


__all__ = ["ReachRewardWeights", "ReachTaskConfig", "TargetConfig"]
