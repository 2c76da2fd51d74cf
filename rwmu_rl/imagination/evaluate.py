"""Scoring policies in imagination, and the gate: does imagination rank policies as the true robot does?

Before a policy's budget is spent in imagination, the imagination must tell good policies from bad ones
(DESIGN: Policies). :func:`evaluate_in_imagination` runs each policy's mean action for one imagined
episode per env, every policy from the same dataset start histories and commands, and scores it with the
normaliser of ``rwmu-eval policy`` (episode task return / the return of perfect tracking at zero penalty
over a full episode): the imagined normalized return, the imagined failure rate (task rules on the
predicted state or the termination head) and the mean epistemic uncertainty along the way.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from pathlib import Path

import torch

from rwmu_rl.behaviour.ppo import load_policy
from rwmu_rl.imagination.env import ImaginationConfig, ImaginationEnv, ImaginationError


@dataclass
class ImaginedScore:
    policy: str
    normalized_return: float
    normalized_return_std: float
    failure_rate: float
    epistemic: float
    """Mean epistemic uncertainty per imagined step (the model's definition, unscaled)."""
    mean_length_s: float
    episodes: int
    steps: int
    """Steps per episode, the task's episode length unless given (quadruped 1000 = 20 s, arm 600 = 12 s)."""
    reward_per_step: float = float("nan")
    """Mean task reward per imagined step (no penalty), in the reward's own units (times dt where the task scales by
    it)."""
    penalty_per_step: float = float("nan")
    """Mean raw penalty per imagined step at lambda 1: u times dt (where the task scales by dt)."""

    @property
    def break_even_lambda(self) -> float:
        """The lambda at which this policy's imagined step nets nothing: above it every step costs more than it
        earns, so ending an episode (a fall) pays and PPO learns to fall. 0 where the task reward itself is <= 0."""
        if not self.penalty_per_step > 0:
            return float("inf")
        return max(self.reward_per_step, 0.0) / self.penalty_per_step

    def as_dict(self) -> dict:
        """The fields and the break-even lambda, JSON-ready: an infinite lambda (no penalty) is None."""
        even = self.break_even_lambda
        return asdict(self) | {"break_even_lambda": even if even != float("inf") else None}


@torch.no_grad()
def evaluate_in_imagination(policies: list[str | Path], config: ImaginationConfig, *, episodes: int = 256,
                            steps: int | None = None, env: ImaginationEnv | None = None) -> list[ImaginedScore]:
    """One imagined episode per env for each policy; every policy sees the same starts and commands.

    Args:
        policies: policy checkpoints of the config's task.
        config: imagination settings (world model, dataset, observation noise, seed); the penalty, restarts and
            env count are set here (no penalty: the score is the task's return).
        episodes: imagined episodes per policy (= envs).
        steps: steps per episode; None: the task's episode length (quadruped 1000 = 20 s, arm 600), as
            ``rwmu-eval policy``.
        env: a built env to take the world model and start histories from (tests); None: load them once.

    Raises:
        ImaginationError: a policy does not fit the task.
    """
    cfg = replace(config, num_envs=episodes, penalty_lambda=0.0, restart_every=0, max_episode_length=steps)
    base = env or ImaginationEnv(cfg)  # fills in the dataset's task where the config leaves it open
    task = base.task
    length = steps or task.episode_length_steps
    cfg = replace(cfg, task=task, action_scale=base.cfg.action_scale, max_episode_length=length)
    best = base.r_max * length  # the return of perfect tracking, as ``rwmu-eval policy`` normalises
    scores = []
    for path in policies:
        policy = load_policy(path, device=str(base.device))
        if policy.meta.get("obs_dim") != base.num_obs or policy.meta.get("num_actions") != base.num_actions:
            raise ImaginationError(f"{path}: a policy for {policy.meta.get('obs_dim')} observations / "
                                   f"{policy.meta.get('num_actions')} actions, the imagined task has "
                                   f"{base.num_obs} / {base.num_actions}")
        # The same seed for every policy: the same start histories, heads, commands and sensor noise draws.
        e = ImaginationEnv(cfg, model=base.model, histories=base.histories, profile=base.profile)
        ret = torch.zeros(episodes, device=e.device)
        alive = torch.ones(episodes, dtype=torch.bool, device=e.device)
        failed = torch.zeros_like(alive)
        alive_steps = torch.zeros(episodes, device=e.device)
        epistemic = torch.zeros(episodes, device=e.device)
        obs = e.get_observations()["policy"]
        for _ in range(length):
            obs, reward, dones, _ = e.step(policy(obs))
            obs = obs["policy"]
            ret += torch.where(alive, reward, 0.0)
            epistemic += torch.where(alive, torch.nan_to_num(e.last_prediction["epistemic"]), 0.0)
            alive_steps += alive.float()
            failed |= alive & e.last_terminated
            alive &= ~dones
            if not alive.any():
                break
        norm = (ret / best).cpu().numpy()
        n = alive_steps.sum().clamp(min=1)
        u = float((epistemic.sum() / n).item())
        scores.append(ImaginedScore(policy=str(path), normalized_return=float(norm.mean()),
                                    normalized_return_std=float(norm.std()),
                                    failure_rate=float(failed.float().mean()),
                                    epistemic=u, mean_length_s=float(alive_steps.mean() * task.dt_s),
                                    episodes=episodes, steps=length, reward_per_step=float((ret.sum() / n).item()),
                                    penalty_per_step=u * cfg.penalty_unit))
    return scores


def to_dict(scores: list[ImaginedScore]) -> dict:
    return {"policies": [s.as_dict() for s in scores]}


__all__ = ["ImaginedScore", "evaluate_in_imagination", "to_dict"]
