"""PPO with a behaviour-cloning phase after every update: the actor's mean action is pulled toward a behaviour
policy's (e.g. ``rwmu-train policy --algo bc``) on the observations the rollout just visited.

Why not a reward term: a bonus or penalty on the distance of the *sampled* action from the behaviour policy's
(``ImaginationConfig.behaviour_form``) mostly prices the exploration noise, so it hardly tells a mean action 0.1
from the data's from one on it, and PPO can only follow it through the log-probabilities of noisy samples. A
supervised step on the mean is the direct pull (as TD3+BC's term, as PPG's auxiliary phase beside PPO). It runs as
its own phase with its own Adam at a fixed learning rate (PPO's KL-adapted one fell to 1e-5 in tests and would
make the pull's strength depend on the run), so the rsl_rl update is used as it is. Its Adam state travels in
``runner_last.pt`` with PPO's, so a resumed run continues the phase rather than restarting its moments.
A departure from the paper, which trains MOPO-PPO from scratch on the penalised reward alone.
"""

from __future__ import annotations

import time

import torch
from rsl_rl.algorithms import PPO
from tensordict import TensorDict

from rwmu_rl.errors import ImaginationError


def clone_loss(mean_action: torch.Tensor, behaviour_action: torch.Tensor) -> torch.Tensor:
    """Mean over samples and joints of the squared distance (policy action units), the quantity the
    ``behaviour_form`` terms also measure."""
    return (mean_action - behaviour_action).square().mean()


class ClonePPO(PPO):
    """rsl_rl's PPO, then ``clone_epochs`` passes of behaviour cloning over the rollout (``num_mini_batches``
    minibatches each). ``clone_log`` holds one ``(mse_before, mse_after, seconds)`` per update for the training
    curve: the distances before and after the phase and the phase's wall time.

    Args:
        clone_policy: the behaviour policy checkpoint (its mean action is the target).
        clone_epochs: passes per update; 0 only measures the distance.
        clone_lr: the phase's Adam learning rate (PPO's initial one by default).
        Other arguments: rsl_rl's :class:`~rsl_rl.algorithms.PPO`.
    """

    def __init__(self, actor, critic, storage, *, clone_policy: str, clone_epochs: int = 1, clone_lr: float = 1e-3,
                 **kwargs):
        super().__init__(actor, critic, storage, **kwargs)
        from rwmu_rl.behaviour.ppo import load_policy

        if not isinstance(clone_epochs, int) or isinstance(clone_epochs, bool) or clone_epochs < 0:
            raise ImaginationError(f"`behaviour_clone_epochs` must be an integer >= 0, got {clone_epochs!r}")
        if not clone_lr > 0:
            raise ImaginationError(f"`behaviour_clone_lr` must be > 0, got {clone_lr!r}")
        self.clone_target = load_policy(clone_policy, device=str(self.device))
        self.clone_epochs = clone_epochs
        self.clone_optimizer = torch.optim.Adam(self.actor.parameters(), lr=clone_lr)
        self.clone_log: list[tuple[float, float, float]] = []

    def update(self) -> dict[str, float]:
        losses = super().update()  # leaves the rollout in storage (clear() only rewinds its cursor)
        t0 = time.perf_counter()
        obs = self.storage.observations.flatten(0, 1)["policy"]
        with torch.no_grad():
            target = self.clone_target(obs)
            before = clone_loss(self._mean(obs), target).item()
        n = obs.shape[0]
        size = max(1, n // self.num_mini_batches)
        for _ in range(self.clone_epochs):
            order = torch.randperm(n, device=obs.device)
            for start in range(0, n, size):
                idx = order[start:start + size]
                loss = clone_loss(self._mean(obs[idx]), target[idx])
                self.clone_optimizer.zero_grad()
                loss.backward()
                torch.nn.utils.clip_grad_norm_(self.actor.parameters(), self.max_grad_norm)
                self.clone_optimizer.step()
        with torch.no_grad():
            after = clone_loss(self._mean(obs), target).item()
        self.clone_log.append((before, after, time.perf_counter() - t0))
        return losses | {"behaviour_clone": after}

    def save(self) -> dict:
        return super().save() | {"clone_optimizer_state_dict": self.clone_optimizer.state_dict()}

    def load(self, loaded_dict: dict, load_cfg: dict | None, strict: bool) -> bool:
        """rsl_rl's load, then the phase's Adam state when the checkpoint has one (a run saved before cloning
        was switched on has none: the phase starts fresh)."""
        resumed = super().load(loaded_dict, load_cfg, strict)
        if "clone_optimizer_state_dict" in loaded_dict and (load_cfg is None or load_cfg.get("optimizer")):
            self.clone_optimizer.load_state_dict(loaded_dict["clone_optimizer_state_dict"])
        return resumed

    def _mean(self, obs: torch.Tensor) -> torch.Tensor:
        return self.actor(TensorDict({"policy": obs}, batch_size=[obs.shape[0]]))


__all__ = ["ClonePPO", "clone_loss"]
