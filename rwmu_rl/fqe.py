"""Fitted-Q evaluation (Le, Voloshin, Yue 2019, arXiv:1903.08738): a policy's value from logged transitions alone.

    Q_{k+1} = argmin_Q  E_(s,a,r,s')~D [ (Q(s, a) - r - gamma (1 - terminated) Q'_k(s', pi(s')))^2 ]

``Q'`` is a Polyak-averaged copy of ``Q``; time-outs (``truncated``) bootstrap, failures do not. The estimate is the
mean of ``Q(s_0, pi(s_0))`` over the dataset's episode starts: the discounted return of ``pi`` from where the robot's
episodes begin, in the task's reward units. It steps no model, so it does not share imagination's errors (on the arm
imagination scores policies trained on the true robot 0.25 low, docs/experiments/005); it has its own: ``Q`` is
extrapolated wherever ``pi(s')`` leaves the logged actions.

Every candidate gets its own Q network, and all of them train as one batched network (stacked weights, one matmul
per layer for all candidates) on the same minibatches: K candidates cost about one network of K times the width.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import torch
from torch.nn import functional as F

from rwmu_models.model import EnsembleLinear
from rwmu_rl.errors import PolicyError


@dataclass(kw_only=True)
class FQEConfig:
    """FQE's settings; the defaults are the usual ones for continuous control (gamma 0.99, 256 x 256 ReLU)."""

    gamma: float = 0.99
    """Discount of the evaluated return (0.99: a horizon of about 100 steps, 2 s at 50 Hz)."""
    steps: int = 5000
    """Gradient steps of every candidate's Q network."""
    batch_size: int = 512
    lr: float = 3e-4
    hidden_dims: tuple[int, ...] = (256, 256)
    target_tau: float = 0.005
    """Polyak rate of the target network."""
    seed: int = 0

    def __post_init__(self):
        if not 0 < self.gamma < 1 or self.steps < 1 or self.batch_size < 1 or not self.lr > 0:
            raise PolicyError(f"FQE needs gamma in (0, 1), steps >= 1, batch_size >= 1 and lr > 0, got {self}")


class _BatchedQ(torch.nn.Module):
    """K independent Q(s, a) MLPs with stacked weights: input (K, n, in) -> (K, n)."""

    def __init__(self, k: int, in_dim: int, hidden: tuple[int, ...]):
        super().__init__()
        widths = [in_dim, *hidden, 1]
        self.layers = torch.nn.ModuleList(EnsembleLinear(k, i, o) for i, o in itertools.pairwise(widths))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for layer in self.layers[:-1]:
            x = F.relu(layer(x))
        return self.layers[-1](x)[..., 0]


@torch.no_grad()
def _actions(policies: list[torch.nn.Module], obs: torch.Tensor, chunk: int = 65536) -> torch.Tensor:
    """Every policy's action on every observation, (K, n, A), in chunks (a policy is a fixed function here)."""
    return torch.stack([torch.cat([p(obs[i:i + chunk]).float() for i in range(0, len(obs), chunk)]) for p in policies])


def fqe_values(policies: list[torch.nn.Module], transitions: dict[str, torch.Tensor], starts: torch.Tensor,
               config: FQEConfig | None = None) -> dict:
    """FQE of every policy on the same logged transitions.

    Args:
        policies: deterministic policies, observation (n, obs_dim) -> action (n, A) in the transitions' action units.
        transitions: :func:`~rwmu_rl.offline.dataset_transitions`' dict (obs, action, reward, next_obs, terminated,
            truncated).
        starts: indices of the transitions that begin an episode (their ``obs`` is an episode's first frame).
        config: :class:`FQEConfig`; None: its defaults.

    Returns:
        {"estimate": [K] mean Q(s_0, pi(s_0)) over the starts, "data_value": [K] mean Q(s, pi(s)) over every logged
        state, "td_loss": [K] the last 100 steps' mean TD loss, "steps", "gamma", "transitions", "starts"}.
    """
    cfg = config or FQEConfig()
    if not policies:
        raise PolicyError("FQE needs at least one policy")
    if len(starts) == 0:
        raise PolicyError("FQE needs episode starts to evaluate from; the dataset has no episode of 2 frames or more")
    g = torch.Generator().manual_seed(cfg.seed)
    torch.manual_seed(cfg.seed)
    obs, act, nxt = transitions["obs"].float(), transitions["action"].float(), transitions["next_obs"].float()
    reward = transitions["reward"].float()
    cont = (~transitions["terminated"].bool()).float()  # time-outs bootstrap, failures do not
    n, k = len(obs), len(policies)
    next_act = _actions(policies, nxt)  # (K, n, A): pi(s') is fixed, so it is computed once
    logged = torch.cat([obs, act], dim=-1)
    q = _BatchedQ(k, logged.shape[-1], cfg.hidden_dims)
    target = _BatchedQ(k, logged.shape[-1], cfg.hidden_dims)
    target.load_state_dict(q.state_dict())
    for p in target.parameters():
        p.requires_grad_(False)
    opt = torch.optim.Adam(q.parameters(), lr=cfg.lr)
    losses = []
    for _ in range(cfg.steps):
        idx = torch.randint(n, (cfg.batch_size,), generator=g)
        with torch.no_grad():
            x_next = torch.cat([nxt[idx].expand(k, -1, -1), next_act[:, idx]], dim=-1)
            y = reward[idx] + cfg.gamma * cont[idx] * target(x_next)  # (K, b)
        loss = (q(logged[idx].expand(k, -1, -1)) - y).square().mean(dim=1)  # (K,)
        opt.zero_grad(set_to_none=True)
        loss.sum().backward()  # the K networks share no weight: the sum is K separate losses
        opt.step()
        with torch.no_grad():
            for p, tp in zip(q.parameters(), target.parameters()):
                tp.lerp_(p, cfg.target_tau)
        losses.append(loss.detach())
    with torch.no_grad():
        start_obs = obs[starts]
        at_start = q(torch.cat([start_obs.expand(k, -1, -1), _actions(policies, start_obs)], dim=-1)).mean(dim=1)
        sample = torch.randperm(n, generator=g)[:65536]
        on_data = q(torch.cat([obs[sample].expand(k, -1, -1), _actions(policies, obs[sample])], dim=-1)).mean(dim=1)
    tail = torch.stack(losses[-100:]).mean(dim=0)
    if not torch.isfinite(tail).all():
        raise PolicyError(f"FQE diverged (TD loss {tail.tolist()}); lower --fqe-lr or check the rewards for "
                          "non-finite values")
    return {"estimate": at_start.tolist(), "data_value": on_data.tolist(), "td_loss": tail.tolist(),
            "steps": cfg.steps, "gamma": cfg.gamma, "transitions": n, "starts": len(starts)}


def episode_starts(lengths) -> torch.Tensor:
    """Indices of each episode's first transition in :func:`~rwmu_rl.offline.dataset_transitions`' order, for
    episodes of ``lengths`` frames (an episode of n frames gives n - 1 transitions; one of 1 frame gives none)."""
    pairs = torch.clamp(torch.as_tensor(lengths, dtype=torch.int64) - 1, min=0)
    first = torch.cumsum(pairs, 0) - pairs
    return first[pairs > 0]


__all__ = ["FQEConfig", "episode_starts", "fqe_values"]
