"""A reach task running on a batch of envs: its per-env targets, their timers, and its step.

One home for what the task does each control step, whatever moved the arm: the MuJoCo env
(:class:`~rwmu_rl.envs.reach_env.ReachEnv`) and world-model imagination (:class:`~rwmu_rl.imagination.tasks.ImaginedReach`)
hand it the state they reached. The reach task has no failures: its episodes end by time-out only.
"""

from __future__ import annotations

import torch

from rwmu_rl.tasks.curriculum import scale_penalties
from rwmu_rl.tasks.reach.commands import sample_target_poses
from rwmu_rl.tasks.reach.config import ReachTaskConfig
from rwmu_rl.tasks.reach.rewards import ReachState, compute_rewards


class ReachTask:
    """Targets and the step of a :class:`ReachTaskConfig` on ``num_envs`` envs.

    The targets start unset (zero) with their time up: the first :meth:`advance` draws them all, so a backend
    chooses where that first draw falls among its own uses of ``generator``.
    """

    def __init__(self, cfg: ReachTaskConfig, num_envs: int, generator: torch.Generator,
                 device: torch.device | str) -> None:
        self.cfg, self._gen, self.num_envs, self.device = cfg, generator, num_envs, torch.device(device)
        self.command = torch.zeros(num_envs, 7, device=self.device)
        """(num_envs, 7) target TCP pose: position (m, world) then quaternion (x, y, z, w)."""
        self.command_steps_left = torch.zeros(num_envs, dtype=torch.long, device=self.device)
        """(num_envs,) steps each target is still held."""
        self.penalty_scale = 1.0
        """Factor on the negative-weight terms in the reward (a training curriculum ramps it up to 1); the logged
        terms stay unscaled."""

    def step(self, now: ReachState, action: torch.Tensor, prev_action: torch.Tensor
             ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Reward (num_envs,) and its weighted terms of reaching ``now`` under the current targets."""
        reward, terms = compute_rewards(self.cfg, now, self.command, action, prev_action)
        if self.penalty_scale != 1.0:
            reward = scale_penalties(terms, dict(self.cfg.weights.items()), self.penalty_scale)
        return reward, terms

    def advance(self, dones: torch.Tensor) -> None:
        """Count one step down; redraw the targets whose time is up or whose env was reset (``dones``).

        Targets are drawn for every env on every call, so the draws do not depend on which envs resample.
        """
        self.command_steps_left -= 1
        resample = (self.command_steps_left <= 0) | dones
        fresh = sample_target_poses(self.cfg.targets, self.num_envs, generator=self._gen, device=self._gen.device)
        self.command = torch.where(resample[:, None], fresh.to(self.device), self.command)
        self.command_steps_left[resample] = self.cfg.resample_interval_steps


__all__ = ["ReachTask"]
