"""Running sums of imagined steps, for the trainer's curve."""

from __future__ import annotations

import torch


class ImaginationStats:
    """Running sums over imagined steps (as device tensors, no sync per step), drained by the trainer.

    With ``bucket_steps`` set (a PPO iteration's rollout length), every that many steps the sums are
    drained into ``completed``: one record per iteration, even when the runner learns several at once.
    """

    def __init__(self, device: torch.device, bucket_steps: int | None = None):
        self.device = device
        self.bucket_steps = bucket_steps
        self.completed: list[dict[str, float]] = []
        self.clear()

    def clear(self) -> None:
        z = torch.zeros((), dtype=torch.float64, device=self.device)
        self.steps = 0
        self.transitions = 0
        self.reward, self.penalty, self.epistemic = z.clone(), z.clone(), z.clone()
        self.episodes, self.return_sum, self.length_sum = z.clone(), z.clone(), z.clone()

    def add(self, reward: torch.Tensor, penalty: torch.Tensor, epistemic: torch.Tensor, dones: torch.Tensor,
            episode_return: torch.Tensor, episode_length: torch.Tensor) -> None:
        self.steps += 1
        self.transitions += reward.shape[0]
        self.reward += reward.sum(dtype=torch.float64)
        self.penalty += penalty.sum(dtype=torch.float64)
        self.epistemic += epistemic.sum(dtype=torch.float64)
        self.episodes += dones.sum(dtype=torch.float64)
        self.return_sum += (episode_return * dones).sum(dtype=torch.float64)
        self.length_sum += (episode_length * dones).sum(dtype=torch.float64)
        if self.bucket_steps and self.steps >= self.bucket_steps:
            self.completed.append(self.drain())

    def drain(self) -> dict[str, float]:
        """Per-transition means since the last drain (reward includes the penalty), and finished episodes'
        mean return and length (None when none finished); then clear."""
        n = max(self.transitions, 1)
        eps = float(self.episodes)
        out = {"steps": self.steps, "transitions": self.transitions,
               "mean_step_reward": float(self.reward) / n, "mean_step_penalty": float(self.penalty) / n,
               "mean_epistemic": float(self.epistemic) / n, "episodes": int(eps),
               "mean_return": float(self.return_sum) / eps if eps else None,
               "mean_length": float(self.length_sum) / eps if eps else None}
        self.clear()
        return out


__all__ = ["ImaginationStats"]
