"""Velocity tracking for ANYmal D and Unitree G1 (rwm-u.tex, Appendix "Reward functions").

Rewards, terminations, commands and the policy observation are pure batched functions of
:class:`~rwmu_rl.tasks.state.RobotState` tensors, so the MuJoCo env and world-model imagination
share them; per-env timers are passed in and returned. :class:`VelocityTask` runs them on a batch of envs (commands,
timers, the step's reward and failures) for both backends.
"""

from rwmu_rl.tasks.velocity.commands import (
    command_toward_origin,
    in_box,
    integrate_command,
    sample_commands,
    sample_resample_steps,
    sample_safe_commands,
    update_commands,
)
from rwmu_rl.tasks.velocity.config import (
    CommandConfig,
    RewardWeights,
    SafeCommandConfig,
    TaskError,
    VelocityTaskConfig,
)
from rwmu_rl.tasks.velocity.observations import observation_dim, observation_slices, policy_observation
from rwmu_rl.tasks.velocity.rewards import RewardTimers, compute_rewards, update_air_time
from rwmu_rl.tasks.velocity.task import VelocityTask
from rwmu_rl.tasks.velocity.terminations import compute_terminations

__all__ = [
    "CommandConfig",
    "RewardTimers",
    "RewardWeights",
    "SafeCommandConfig",
    "TaskError",
    "VelocityTask",
    "VelocityTaskConfig",
    "command_toward_origin",
    "compute_rewards",
    "compute_terminations",
    "in_box",
    "integrate_command",
    "observation_dim",
    "observation_slices",
    "policy_observation",
    "sample_commands",
    "sample_resample_steps",
    "sample_safe_commands",
    "update_air_time",
    "update_commands",
]
