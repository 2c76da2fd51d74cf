"""A velocity task running on a batch of envs: its per-env state (commands, their timers, reward timers) and its step.

One home for what the task does each control step, whatever moved the robot: the MuJoCo env
(:class:`~rwmu_rl.envs.velocity_env.VelocityEnv`) and world-model imagination
(:class:`~rwmu_rl.imagination.tasks.ImaginedVelocity`) are dynamics backends that hand it the state they reached.
"""

from __future__ import annotations

import torch

from rwmu_rl.tasks.curriculum import scale_penalties
from rwmu_rl.tasks.state import RobotState
from rwmu_rl.tasks.velocity.commands import sample_commands, sample_resample_steps, update_commands
from rwmu_rl.tasks.velocity.config import VelocityTaskConfig
from rwmu_rl.tasks.velocity.rewards import RewardTimers, compute_rewards
from rwmu_rl.tasks.velocity.terminations import compute_terminations


class VelocityTask:
    """Commands, reward timers and the step of a :class:`VelocityTaskConfig` on ``num_envs`` envs.

    Commands come from ``generator``, drawn at construction and at every :meth:`advance` (for every env, so the
    draws do not depend on which envs resample); a backend that draws other numbers from the same generator keeps
    its own order around these calls.
    """

    def __init__(self, cfg: VelocityTaskConfig, num_envs: int, generator: torch.Generator,
                 device: torch.device | str) -> None:
        self.cfg, self._gen = cfg, generator
        self.command = sample_commands(cfg.commands, num_envs, generator=generator, device=device)
        """(num_envs, 3) the commanded base velocity (c_x, c_y m/s, c_yaw rad/s), base frame."""
        self.command_steps_left = sample_resample_steps(cfg.commands, num_envs, generator=generator, device=device)
        """(num_envs,) steps each command is still held."""
        self.timers = RewardTimers.zeros(num_envs, len(cfg.foot_ids), device=device)
        self.penalty_scale = 1.0
        """Factor on the negative-weight terms in the reward (a training curriculum ramps it up to 1); the logged
        terms stay unscaled."""

    def step(self, now: RobotState, prev: RobotState, action: torch.Tensor, prev_action: torch.Tensor,
             episode_step: torch.Tensor, *, base_contact: torch.Tensor | None = None, **feet: torch.Tensor
             ) -> tuple[torch.Tensor, dict[str, torch.Tensor], torch.Tensor, torch.Tensor, dict[str, torch.Tensor]]:
        """Score the step ``prev`` -> ``now`` under the current commands and advance the reward timers.

        Args:
            now: The state the step reached (rewards and failures read the true one).
            prev: The state before it.
            action: This step's policy action; ``prev_action`` the one before (num_envs, num_joints).
            episode_step: Steps taken in the episode, this one included. Shape: (num_envs,) int.
            base_contact: A backend's own undesired-contact flag (the simulator's), or None.
            **feet: ``foot_height_m`` and ``foot_speed_mps`` (num_envs, num_feet) where the task pays clearance.

        Returns:
            Reward (num_envs,), its weighted terms, terminated and truncated (num_envs,) bool, and each failure
            cause (num_envs,) bool.
        """
        reward, terms, self.timers = compute_rewards(self.cfg, now, prev, self.command, action, prev_action,
                                                     self.timers, **feet)
        if self.penalty_scale != 1.0:
            reward = scale_penalties(terms, dict(self.cfg.weights.items()), self.penalty_scale)
        terminated, truncated, why = compute_terminations(self.cfg, now, episode_step, base_contact=base_contact)
        return reward, terms, terminated, truncated, why

    def reset(self, mask: torch.Tensor) -> None:
        """Zero the reward timers of the envs in ``mask`` (num_envs,) bool."""
        self.timers = self.timers.reset(mask)

    def advance(self, dones: torch.Tensor) -> torch.Tensor:
        """Count the command timers down; new commands where they ran out or the env was reset (``dones``).

        Returns:
            The envs whose command was drawn anew. Shape: (num_envs,) bool.
        """
        self.command, self.command_steps_left, resampled = update_commands(
            self.cfg.commands, self.command, self.command_steps_left, force=dones, generator=self._gen)
        return resampled


__all__ = ["VelocityTask"]
