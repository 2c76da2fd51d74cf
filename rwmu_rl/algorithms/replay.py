"""The transitions of a batched VecEnv: a replay ring, a step's bootstrap targets, finished episodes' statistics.

SAC's storage, which CQL (offline data) and the branched MBPO / MOPO rollouts fill through the SAC agent.
"""

from __future__ import annotations

import torch


class ReplayBuffer:
    """A preallocated ring of transitions (s, a, r, s', terminated) on one device."""

    def __init__(self, capacity: int, obs_dim: int, action_dim: int, device: torch.device | str = "cpu"):
        self.capacity, self.ptr, self.size = capacity, 0, 0
        self.obs = torch.zeros(capacity, obs_dim, device=device)
        self.action = torch.zeros(capacity, action_dim, device=device)
        self.reward = torch.zeros(capacity, device=device)
        self.next_obs = torch.zeros(capacity, obs_dim, device=device)
        self.terminated = torch.zeros(capacity, device=device)

    def add(self, obs, action, reward, next_obs, terminated) -> None:
        """Append a batch (n, ...) at the write pointer, wrapping over the oldest rows."""
        n = obs.shape[0]
        skip = max(n - self.capacity, 0)  # a batch over the capacity: only its newest rows would survive
        obs, action, reward, next_obs, terminated = (x[skip:] for x in (obs, action, reward, next_obs, terminated))
        idx = (self.ptr + skip + torch.arange(n - skip, device=self.obs.device)) % self.capacity
        self.obs[idx], self.action[idx], self.reward[idx] = obs, action, reward
        self.next_obs[idx], self.terminated[idx] = next_obs, terminated.float()
        self.ptr, self.size = (self.ptr + n) % self.capacity, min(self.size + n, self.capacity)

    def sample(self, batch_size: int, generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        """A uniform batch (with replacement) of stored transitions."""
        idx = torch.randint(self.size, (batch_size,), generator=generator, device=self.obs.device)
        return {"obs": self.obs[idx], "action": self.action[idx], "reward": self.reward[idx],
                "next_obs": self.next_obs[idx], "terminated": self.terminated[idx]}


def step_targets(obs: torch.Tensor, next_obs: torch.Tensor, dones: torch.Tensor, extras: dict
                 ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(next_obs to store, terminated, truncated) of a VecEnv step; all (num_envs, ...).

    VecEnvs reset inside ``step``, so a done env returns the new episode's first observation. When the env
    gives the final one in ``extras["final_observations"]`` (a tensor or a {"policy": ...} TensorDict), time-outs
    bootstrap from it; otherwise from the pre-step observation: Q(s_T, .) ~ Q(s_{T-1}, .), rsl_rl PPO's
    approximation (it adds gamma * V(s_{T-1}) to a time-out's reward). Terminated envs do not bootstrap,
    so what is stored as their next observation does not matter.
    """
    truncated = extras.get("time_outs", torch.zeros_like(dones)).to(dones.device).bool() & dones.bool()
    terminated = dones.bool() & ~truncated
    final = extras.get("final_observations")
    if final is not None and not isinstance(final, torch.Tensor):
        final = final["policy"]
    final = obs if final is None else final.to(obs.device)
    return torch.where(dones.bool()[:, None], final, next_obs), terminated, truncated


class EpisodeStats:
    """Running returns and lengths per env; mean of the episodes finished since the last pop."""

    def __init__(self, num_envs: int, device: torch.device):
        self.ret, self.len = torch.zeros(num_envs, device=device), torch.zeros(num_envs, device=device)
        self.done_ret, self.done_len = [], []

    def add(self, reward: torch.Tensor, dones: torch.Tensor) -> None:
        self.ret += reward.to(self.ret.device)
        self.len += 1
        d = dones.to(self.ret.device).bool()
        self.done_ret += self.ret[d].tolist()
        self.done_len += self.len[d].tolist()
        self.ret[d], self.len[d] = 0.0, 0.0

    def pop(self) -> dict[str, float]:
        n = len(self.done_ret)
        record = {"episodes": n, "episode/return": sum(self.done_ret) / n if n else float("nan"),
                  "episode/length": sum(self.done_len) / n if n else float("nan")}
        self.done_ret, self.done_len = [], []
        return record
