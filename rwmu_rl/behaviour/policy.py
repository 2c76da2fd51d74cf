"""PPO's network settings and actor, and the loaders of PPO-style and random policies.

The checkpoint file itself (save, read, check, the loader of each algorithm) is :mod:`rwmu_rl.policy_io`;
its names are re-exported here. PPO's actor is what the PPO-family checkpoints hold (rwmu-train behaviour, MOPO-PPO,
MBPO-PPO, and the BC and IQL baselines, which fit the same network).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import torch
from tensordict import TensorDict

from rwmu_rl.errors import PolicyError
from rwmu_rl.policy_io import RANDOM_POLICY, load_policy, parse_random_spec, read_policy_file, save_policy

log = logging.getLogger(__name__)


@dataclass(kw_only=True)
class PPOConfig:
    """PPO and network settings; defaults are the paper's MOPO-PPO table (rwm-u.tex, Training Parameters)."""

    num_steps_per_env: int = 24
    """Rollout length per iteration (Isaac Lab's ANYmal setting for online training; the paper uses 100 in imagination)."""
    learning_rate: float = 1e-3
    num_learning_epochs: int = 5
    num_mini_batches: int = 4
    desired_kl: float = 0.01
    gamma: float = 0.99
    lam: float = 0.95
    clip_param: float = 0.2
    entropy_coef: float = 0.005
    hidden_dims: tuple[int, ...] = (128, 128, 128)
    activation: str = "elu"
    init_std: float = 0.5
    """Initial action noise std. With 1.0 (Isaac Lab's) our robot thrashed, the penalties outweighed tracking
    and PPO learned to fall within 0.3 s (two 50-iteration runs); 0.5 starts calmer."""
    obs_normalization: bool = True
    """Running mean/std normalisation of observations (saved with the policy)."""
    behaviour_clone: str | None = None
    """A policy checkpoint to clone after every update (:class:`~rwmu_rl.algorithms.clone_ppo.ClonePPO`, a
    departure from the paper); None: plain PPO."""
    behaviour_clone_epochs: int = 1
    """Cloning passes over the rollout per update (with ``behaviour_clone``)."""
    behaviour_clone_lr: float = 1e-3
    """The cloning phase's Adam learning rate (fixed; PPO's own adapts to its KL)."""

    def __post_init__(self) -> None:
        for name in ("num_steps_per_env", "num_learning_epochs", "num_mini_batches"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise PolicyError(f"`{name}` must be an integer >= 1, got {value!r}")

    def runner_cfg(self, save_interval: int) -> dict:
        """rsl_rl 5.x runner configuration."""
        model = {"class_name": "rsl_rl.models:MLPModel", "hidden_dims": list(self.hidden_dims),
                 "activation": self.activation, "obs_normalization": self.obs_normalization}
        return {
            "num_steps_per_env": self.num_steps_per_env, "save_interval": save_interval,
            "obs_groups": {"actor": ["policy"], "critic": ["policy"]},
            "actor": {**model, "distribution_cfg": {"class_name": "rsl_rl.modules:GaussianDistribution",
                                                    "init_std": self.init_std}},
            "critic": model,
            "algorithm": {"class_name": "rsl_rl.algorithms:PPO", "learning_rate": self.learning_rate,
                          "num_learning_epochs": self.num_learning_epochs, "num_mini_batches": self.num_mini_batches,
                          "desired_kl": self.desired_kl, "gamma": self.gamma, "lam": self.lam,
                          "clip_param": self.clip_param, "entropy_coef": self.entropy_coef, "schedule": "adaptive"}
            | ({"class_name": "rwmu_rl.algorithms.clone_ppo:ClonePPO", "clone_policy": self.behaviour_clone,
                "clone_epochs": self.behaviour_clone_epochs, "clone_lr": self.behaviour_clone_lr}
               if self.behaviour_clone else {}),
            "logger": "tensorboard", "multi_gpu": None,
        }


class Policy(torch.nn.Module):
    """A deterministic policy from a checkpoint: observation (num_envs, obs_dim) -> action (num_envs, num_actions)."""

    def __init__(self, actor: torch.nn.Module, meta: dict):
        super().__init__()
        self.actor = actor
        self.meta = meta

    @torch.no_grad()
    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        td = TensorDict({"policy": obs}, batch_size=[obs.shape[0]])
        return self.actor(td)


class RandomPolicy(torch.nn.Module):
    """Gaussian actions of std ``std`` about zero, whatever the observation: the floor of a policy ranking (the gate's
    random policy). Seeded, so that two scorings of it draw the same actions."""

    def __init__(self, std: float, task: str = "anymal-velocity", seed: int = 0):
        super().__init__()
        from rwmu_rl.tasks.registry import TASKS, check_task

        info = TASKS[check_task(task)]
        self.std, self.seed, self._gen = std, seed, None
        self.meta = {"algorithm": "random", "std": std, "task": task, "obs_dim": info.obs_dim,
                     "num_actions": info.num_actions, "action_scale": info.action_scale}

    @classmethod
    def parse(cls, spec: str) -> RandomPolicy:
        """``random:STD[:TASK]``, e.g. ``random:1.0`` (the quadruped) or ``random:0.5:g1-velocity``."""
        std, task = parse_random_spec(spec)
        return cls(std) if task is None else cls(std, task)

    @torch.no_grad()
    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        if self._gen is None or self._gen.device != obs.device:
            self._gen = torch.Generator(device=obs.device).manual_seed(self.seed)
        shape = (obs.shape[0], self.meta["num_actions"])
        return self.std * torch.randn(shape, generator=self._gen, device=obs.device)


def build_actor(obs_dim: int, num_actions: int, ppo: PPOConfig) -> torch.nn.Module:
    """The actor network every policy here has (rsl_rl's MLP with a Gaussian head), as ``ppo`` sizes it."""
    from rsl_rl.models import MLPModel

    dummy = TensorDict({"policy": torch.zeros(1, obs_dim)}, batch_size=[1])
    return MLPModel(dummy, {"actor": ["policy"]}, "actor", num_actions, hidden_dims=list(ppo.hidden_dims),
                    activation=ppo.activation, obs_normalization=ppo.obs_normalization,
                    distribution_cfg={"class_name": "rsl_rl.modules:GaussianDistribution", "init_std": ppo.init_std})


def load_ppo_actor(path: str | Path, blob: dict, meta: dict, device: str = "cpu") -> Policy:
    """The :data:`~rwmu_rl.policy_io.PolicyLoader` of PPO-style checkpoints: PPO's actor, as ``meta["ppo"]``
    sizes it, with the file's weights.

    Raises:
        PolicyError: the metadata and weights do not build the actor.
    """
    try:
        actor = build_actor(meta["obs_dim"], meta["num_actions"], PPOConfig(**_tuples(meta["ppo"])))
        actor.load_state_dict(blob["actor"])
    except (KeyError, TypeError, ValueError, RuntimeError) as e:
        raise PolicyError(f"{path}: its metadata and weights do not build a policy ({type(e).__name__}: "
                          f"{str(e)[:200]})") from None
    actor.eval()
    return Policy(actor.to(device), meta)


def load_random_policy(path: str | Path, blob: dict | None, meta: dict, device: str = "cpu") -> RandomPolicy:
    """The :data:`~rwmu_rl.policy_io.PolicyLoader` of random policies: :class:`RandomPolicy` of
    ``meta["std"]`` (and ``meta["task"]``, the quadruped's if absent)."""
    return RandomPolicy(meta["std"], meta.get("task", "anymal-velocity"), meta.get("seed", 0))


def _tuples(d: dict) -> dict:
    return {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}


__all__ = ["RANDOM_POLICY", "PPOConfig", "Policy", "RandomPolicy", "build_actor", "load_policy", "load_ppo_actor",
           "load_random_policy", "read_policy_file", "save_policy"]
