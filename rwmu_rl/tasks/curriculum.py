"""The penalty curriculum every task shares: its negative-weight reward terms scaled by a factor that ramps to 1.

legged_gym and our behaviour runs start the penalties low so that PPO learns to move before it learns to move
cheaply (the quadruped stood at full penalties and walked from 275-350 iterations with a ramp from 0.1, docs/results/quadruped.md).
Online (``rwmu-train behaviour``) and in imagination (``rwmu-train policy --task-penalty-start``) alike, the task's
step applies the factor (``VelocityTask.penalty_scale``, ``ReachTask.penalty_scale``) and the trainer sets it.
"""

from __future__ import annotations

import torch


def penalty_ramp(start: float, ramp_iterations: int, iteration: int) -> float:
    """The factor at ``iteration``: ``start`` at 0, linear to 1 at ``ramp_iterations``, 1 after (and for a 0 ramp)."""
    if ramp_iterations <= 0:
        return 1.0
    return start + (1.0 - start) * min(1.0, iteration / ramp_iterations)


def scale_penalties(terms: dict[str, torch.Tensor], weights: dict[str, float], scale: float) -> torch.Tensor:
    """The reward of weighted ``terms`` with every negative-weight term times ``scale``. Shape: (num_envs,)."""
    return sum(v * (scale if weights[k] < 0 else 1.0) for k, v in terms.items())


class ForwardsPenaltyScale:
    """An env's ``penalty_scale``, the factor its task's step applies (``self.tracking``): what a trainer sets."""

    @property
    def penalty_scale(self) -> float:
        """Factor on the negative-weight reward terms (``tracking.penalty_scale``; a curriculum ramps it to 1)."""
        return self.tracking.penalty_scale

    @penalty_scale.setter
    def penalty_scale(self, value: float) -> None:
        self.tracking.penalty_scale = float(value)


__all__ = ["ForwardsPenaltyScale", "penalty_ramp", "scale_penalties"]
