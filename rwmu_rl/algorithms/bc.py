"""Behaviour cloning: the policy that imitates the logged actions (what a user tries first).

The actor is our PPO policy format (rsl_rl ``MLPModel``, its observation normalizer fitted once to the
dataset's observations), so ``rwmu-eval policy``, ``rwmu-export`` and ``collect --policy`` take it as any
other policy. Its mean action regresses the dataset's raw actions (a Gaussian with a fixed std: MSE).
IQL (:mod:`rwmu_rl.algorithms.iql`) extracts its policy with the same regression, advantage-weighted.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
from tensordict import TensorDict

from rwmu_rl.algorithms.sac import SACError, check_finite_losses
from rwmu_rl.behaviour.policy import PPOConfig, build_actor
from rwmu_rl.policy_io import save_policy


@dataclass(kw_only=True)
class BCConfig:
    """Regression of the logged actions."""

    lr: float = 1e-3
    batch_size: int = 1024
    weight_decay: float = 0.0
    seed: int = 0
    log_interval: int = 500

    def __post_init__(self):
        if not (self.lr > 0 and self.batch_size >= 1 and self.log_interval >= 1):
            raise SACError(f"BC needs lr > 0, batch_size >= 1 and log_interval >= 1, got {asdict(self)}")


def fitted_actor(obs: torch.Tensor, num_actions: int, ppo: PPOConfig, device: str = "cpu") -> torch.nn.Module:
    """A fresh PPO-format actor whose observation normalizer holds the mean and std of ``obs`` (T, obs_dim)."""
    actor = build_actor(obs.shape[1], num_actions, ppo).to(device)
    actor.update_normalization(TensorDict({"policy": obs.to(device)}, batch_size=[obs.shape[0]]))
    return actor


def mean_action(actor: torch.nn.Module, obs: torch.Tensor) -> torch.Tensor:
    return actor(TensorDict({"policy": obs}, batch_size=[obs.shape[0]]))


def policy_meta(task: str, obs_dim: int, num_actions: int, action_scale: float, default_pose: list[float],
                ppo: PPOConfig, algorithm: str, extra: dict) -> dict:
    """The metadata ``load_policy`` and ``rwmu-eval policy`` read, as the PPO policies carry it."""
    return {"task": task, "obs_dim": obs_dim, "num_actions": num_actions, "action_scale": action_scale,
            "default_pose": default_pose, "ppo": asdict(ppo), "algorithm": algorithm, **extra}


def train_bc(transitions: dict[str, torch.Tensor], config: BCConfig, steps: int, *, meta: dict,
             out: str | Path | None = None, device: str = "cpu") -> list[dict]:
    """Fit the actor's mean to the dataset's actions for ``steps`` gradient steps; no environment is stepped.

    Args:
        transitions: :func:`rwmu_rl.offline.dataset_transitions` output (``obs``, ``action`` are used).
        meta: task fields of :func:`policy_meta` (task, action_scale, default_pose, ...); ``algorithm`` is set here.
        out: with a folder, writes ``policy.pt`` and ``curve.jsonl`` there.

    Returns:
        The curve: the step and the mean squared action error, every ``log_interval`` steps and the last.
    """
    obs, act = transitions["obs"].float().to(device), transitions["action"].float().to(device)
    if obs.shape[0] == 0:
        raise SACError("no transitions to clone (episodes of one frame only?)")
    ppo = PPOConfig()
    torch.manual_seed(config.seed)
    actor = fitted_actor(obs, act.shape[1], ppo, device)
    opt = torch.optim.Adam(actor.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    gen = torch.Generator(device=device).manual_seed(config.seed)
    curve, running = [], 0.0
    for step in range(1, steps + 1):
        idx = torch.randint(obs.shape[0], (config.batch_size,), generator=gen, device=device)
        loss = (mean_action(actor, obs[idx]) - act[idx]).square().mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        running += float(loss.detach())
        check_finite_losses({"loss/action_mse": running}, step, "BC")
        if step % config.log_interval == 0 or step == steps:
            curve.append({"step": step, "loss/action_mse": running / (step - (curve[-1]["step"] if curve else 0))})
            running = 0.0
    if out is not None:
        _save(Path(out), actor, {**meta, "algorithm": "BC", "ppo": asdict(ppo), "bc": asdict(config),
                                 "transitions": obs.shape[0]}, curve)
    return curve


def _save(out: Path, actor: torch.nn.Module, meta: dict, curve: list[dict]) -> None:
    out.mkdir(parents=True, exist_ok=True)
    save_policy(out / "policy.pt", actor, meta)
    (out / "curve.jsonl").write_text("".join(json.dumps(r) + "\n" for r in curve))


__all__ = ["BCConfig", "fitted_actor", "mean_action", "policy_meta", "train_bc"]
