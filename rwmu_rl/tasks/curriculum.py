"""The penalty curriculum every task shares: its negative-weight reward terms scaled by a factor that ramps to 1.

legged_gym and our behaviour runs start the penalties low so that PPO learns to move before it learns to move
cheaply (the quadruped stood at full penalties and walked from 275-350 iterations with a ramp from 0.1, README).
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


__all__ = ["penalty_ramp", "scale_penalties"]
