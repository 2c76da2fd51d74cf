"""Reach-Franka: track a commanded end-effector pose with a 7-DoF arm (rwm-u.tex benchmark "Reach-Franka").

State and reward terms are pure batched functions of tensors, shared by the MuJoCo env and world-model
imagination; quaternions are rwmu's (x, y, z, w) (:mod:`rwmu_rl.quat`). :class:`ReachTask` runs them on a batch of
envs (targets, their timers, the step's reward) for both backends.
"""

from rwmu_rl.tasks.reach.commands import sample_target_poses
from rwmu_rl.tasks.reach.config import ReachRewardWeights, ReachTaskConfig, TargetConfig
from rwmu_rl.tasks.reach.rewards import (
    TOOL_DOWN,
    ReachState,
    action_rate_l2,
    compute_rewards,
    joint_vel_l2,
    orientation_error,
    position_error_l2,
    position_tracking_exp,
)
from rwmu_rl.tasks.reach.task import ReachTask

__all__ = [
    "TOOL_DOWN",
    "ReachRewardWeights",
    "ReachState",
    "ReachTask",
    "ReachTaskConfig",
    "TargetConfig",
    "action_rate_l2",
    "compute_rewards",
    "joint_vel_l2",
    "orientation_error",
    "position_error_l2",
    "position_tracking_exp",
    "sample_target_poses",
]
