"""Policy evaluation on the MuJoCo quadruped, in the ``sim`` or ``real`` world.

Normalized episodic return = episode return / the return of perfect tracking with no penalty over a
full episode, ``(w_lin_xy + w_yaw) * dt * episode_length`` (1.5 * 0.02 * 1000 = 30 for ANYmal D): 1.0
is perfect tracking for 20 s at zero cost; falling early or paying penalties lowers it; it can be
negative. Each of the ``episodes`` envs runs exactly one episode, with seeded commands.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import torch

from rwmu_rl.behaviour.ppo import load_policy
from rwmu_rl.envs.velocity_env import VelocityEnv, world_config


@dataclass
class PolicyScore:
    domain: str
    episodes: int
    normalized_return_mean: float
    normalized_return_std: float
    failure_rate: float
    lin_vel_error_mps: float
    """Mean |c_xy - v_xy| over the steps the robots were alive."""
    yaw_rate_error_radps: float
    mean_length_s: float

    def describe(self) -> str:
        return (f"{self.domain}: normalized return {self.normalized_return_mean:.3f} +- {self.normalized_return_std:.3f} "
                f"over {self.episodes} episodes, failure rate {100 * self.failure_rate:.1f}%, tracking error "
                f"{self.lin_vel_error_mps:.3f} m/s, {self.yaw_rate_error_radps:.3f} rad/s, "
                f"mean length {self.mean_length_s:.1f} s")


def evaluate_policy(policy_path: str | Path, domain: str = "sim", episodes: int = 64, seed: int = 1,
                    steps: int | None = None) -> PolicyScore:
    """Run ``episodes`` episodes with the policy's mean action and score them."""
    policy = load_policy(policy_path)
    env = VelocityEnv(world_config(domain, num_envs=episodes, seed=seed, safe_commands=False))
    task = env.task
    length = steps or task.episode_length_steps
    best = (task.weights.track_lin_vel_xy + task.weights.track_ang_vel_z) * length
    if task.scale_rewards_by_dt:
        best *= task.dt_s
    ret = torch.zeros(episodes)
    alive = torch.ones(episodes, dtype=torch.bool)
    failed = torch.zeros(episodes, dtype=torch.bool)
    alive_steps = torch.zeros(episodes)
    lin_err = torch.zeros(episodes)
    yaw_err = torch.zeros(episodes)
    obs = env.get_observations()["policy"]
    for _ in range(length):
        command = env.command.clone()
        obs, reward, dones, _ = env.step(policy(obs))
        obs = obs["policy"]
        state = env.last_state
        ret += torch.where(alive, reward, 0.0)
        err = (command[:, :2] - state.base_lin_vel_b[:, :2]).norm(dim=1)
        lin_err += torch.where(alive, err, 0.0)
        yaw_err += torch.where(alive, (command[:, 2] - state.base_ang_vel_b[:, 2]).abs(), 0.0)
        alive_steps += alive.float()
        failed |= alive & env.last_terminated
        alive &= ~dones
        if not alive.any():
            break
    norm = (ret / best).numpy()
    n_alive = alive_steps.clamp(min=1)
    return PolicyScore(domain=domain, episodes=episodes, normalized_return_mean=float(norm.mean()),
                       normalized_return_std=float(norm.std()), failure_rate=float(failed.float().mean()),
                       lin_vel_error_mps=float((lin_err / n_alive).mean()),
                       yaw_rate_error_radps=float((yaw_err / n_alive).mean()),
                       mean_length_s=float(alive_steps.mean() * task.dt_s))


def save_score(score: PolicyScore, path: Path, policy: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"policy": str(policy), **asdict(score)}, indent=2))


__all__ = ["PolicyScore", "evaluate_policy", "save_score"]
