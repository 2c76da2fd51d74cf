"""Reach-Franka: track a commanded end-effector pose with a 7-DoF arm (rwm-u.tex benchmark "Reach-Franka").

State, quaternion helpers and reward terms are pure batched functions of tensors, shared by the MuJoCo env
and world-model imagination; quaternions are (x, y, z, w) as the franka_reach profile.
"""

from rwmu_rl.tasks.reach.commands import sample_target_poses
from rwmu_rl.tasks.reach.config import ReachRewardWeights, ReachTaskConfig, TargetConfig
from rwmu_rl.tasks.reach.rewards import (
    ReachState,
    action_rate_l2,
    compute_rewards,
    joint_vel_l2,
    orientation_error,
    position_error_l2,
    position_tracking_exp,
    quat_canonical,
    quat_geodesic_angle,
    quat_mul,
)

__all__ = [
    "ReachRewardWeights",
    "ReachState",
    "ReachTaskConfig",
    "TargetConfig",
    "action_rate_l2",
    "compute_rewards",
    "joint_vel_l2",
    "orientation_error",
    "position_error_l2",
    "position_tracking_exp",
    "quat_canonical",
    "quat_geodesic_angle",
    "quat_mul",
    "sample_target_poses",
]
