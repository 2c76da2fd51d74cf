"""Implicit Q-Learning (Kostrikov, Nair, Levine 2021, arXiv:2110.06169): offline RL that never queries an action
outside the dataset.

    L_V  = E[ |tau - 1(Q'(s,a) - V(s) < 0)| (Q'(s,a) - V(s))^2 ]              expectile tau of Q under the data
    L_Q  = E[ (r + gamma (1 - terminated) V(s') - Q_j(s,a))^2 ], j = 1, 2     Q' = min of the target twins
    L_pi = E[ min(exp(beta (Q'(s,a) - V(s))), w_max) * |pi(s) - a|^2 ]       advantage-weighted regression

The actor is the behaviour-cloning actor (:mod:`rwmu_rl.algorithms.bc`, our PPO policy format): with
beta = 0 IQL's policy is BC. Time-outs (``truncated``) bootstrap; failures (``terminated``) do not.
"""

from __future__ import annotations

import copy
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
from torch import nn

from rwmu_rl.algorithms.bc import _save, fitted_actor, mean_action
from rwmu_rl.algorithms.sac import SACError, check_finite_losses
from rwmu_rl.behaviour.ppo import PPOConfig


@dataclass(kw_only=True)
class IQLConfig:
    """The paper's locomotion settings (its Table 4: tau 0.7, beta 3), our network widths."""

    expectile: float = 0.7
    beta: float = 3.0
    max_weight: float = 100.0
    gamma: float = 0.99
    target_tau: float = 0.005
    """Polyak rate of the target Q networks."""
    lr: float = 3e-4
    batch_size: int = 256
    hidden_dims: tuple[int, ...] = (256, 256)
    """Q and V networks (ReLU)."""
    seed: int = 0
    log_interval: int = 500

    def __post_init__(self):
        if not 0.5 <= self.expectile < 1.0:
            raise SACError(f"`expectile` must be in [0.5, 1), got {self.expectile!r}")
        if self.beta < 0 or self.max_weight <= 0 or not 0 < self.gamma < 1:
            raise SACError(f"IQL needs beta >= 0, max_weight > 0 and gamma in (0, 1), got {asdict(self)}")


def _mlp(in_dim: int, out_dim: int, hidden: tuple[int, ...]) -> nn.Sequential:
    layers, d = [], in_dim
    for h in hidden:
        layers += [nn.Linear(d, h), nn.ReLU()]
        d = h
    return nn.Sequential(*layers, nn.Linear(d, out_dim))


def train_iql(transitions: dict[str, torch.Tensor], config: IQLConfig, steps: int, *, meta: dict,
              out: str | Path | None = None, device: str = "cpu") -> list[dict]:
    """Train IQL for ``steps`` gradient steps on the dataset's transitions; no environment is stepped.

    Returns:
        The curve (every ``log_interval`` steps and the last): value, critic and actor losses, mean advantage.
        With ``out``, writes ``policy.pt`` (the actor, PPO policy format, algorithm "IQL") and ``curve.jsonl``.
    """
    b = {k: v.to(device) for k, v in transitions.items()}
    obs, act = b["obs"].float(), b["action"].float()
    rew, nxt = b["reward"].float(), b["next_obs"].float()
    not_done = 1.0 - b["terminated"].float()
    n = obs.shape[0]
    if n == 0:
        raise SACError("no transitions to train IQL on (episodes of one frame only?)")
    torch.manual_seed(config.seed)
    ppo = PPOConfig()
    actor = fitted_actor(obs, act.shape[1], ppo, device)
    # Q and V see observations normalised like the actor's (dataset mean and std), so the widths need no tuning.
    mu, sd = obs.mean(0), obs.std(0).clamp_min(1e-3)
    q = nn.ModuleList([_mlp(obs.shape[1] + act.shape[1], 1, config.hidden_dims) for _ in range(2)]).to(device)
    q_target = copy.deepcopy(q).requires_grad_(False)
    v = _mlp(obs.shape[1], 1, config.hidden_dims).to(device)
    opt_q, opt_v = torch.optim.Adam(q.parameters(), lr=config.lr), torch.optim.Adam(v.parameters(), lr=config.lr)
    opt_pi = torch.optim.Adam(actor.parameters(), lr=config.lr)
    gen = torch.Generator(device=device).manual_seed(config.seed)
    curve, sums, count = [], {}, 0
    for step in range(1, steps + 1):
        i = torch.randint(n, (config.batch_size,), generator=gen, device=device)
        s, a, s2 = (obs[i] - mu) / sd, act[i], (nxt[i] - mu) / sd
        sa = torch.cat([s, a], dim=1)
        with torch.no_grad():
            q_min = torch.minimum(q_target[0](sa), q_target[1](sa)).squeeze(-1)
        diff = q_min - v(s).squeeze(-1)
        loss_v = ((config.expectile - (diff < 0).float()).abs() * diff.square()).mean()
        opt_v.zero_grad(set_to_none=True)
        loss_v.backward()
        opt_v.step()
        with torch.no_grad():
            target = rew[i] + config.gamma * not_done[i] * v(s2).squeeze(-1)
            adv = q_min - v(s).squeeze(-1)
            weight = torch.exp(config.beta * adv).clamp(max=config.max_weight)
        loss_q = sum((qj(sa).squeeze(-1) - target).square().mean() for qj in q)
        opt_q.zero_grad(set_to_none=True)
        loss_q.backward()
        opt_q.step()
        loss_pi = (weight * (mean_action(actor, obs[i]) - a).square().sum(dim=1)).mean()
        opt_pi.zero_grad(set_to_none=True)
        loss_pi.backward()
        opt_pi.step()
        with torch.no_grad():
            for p, pt in zip(q.parameters(), q_target.parameters()):
                pt.lerp_(p, config.target_tau)
        for key, val in (("loss/value", loss_v), ("loss/critic", loss_q), ("loss/actor", loss_pi),
                         ("advantage/mean", adv.mean())):
            sums[key] = sums.get(key, 0.0) + float(val.detach())
        check_finite_losses(sums, step, "IQL")
        count += 1
        if step % config.log_interval == 0 or step == steps:
            curve.append({"step": step, **{k: val / count for k, val in sums.items()}})
            sums, count = {}, 0
    if out is not None:
        _save(Path(out), actor, {**meta, "algorithm": "IQL", "ppo": asdict(ppo), "iql": asdict(config),
                                 "transitions": n}, curve)
    return curve


__all__ = ["IQLConfig", "train_iql"]
