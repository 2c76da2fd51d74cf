"""The policy checkpoint format every learner writes and ``rwmu-eval policy`` reads, and PPO's network settings.

A checkpoint holds plain tensors and primitives (``torch.load(weights_only=True)``), not rsl_rl's pickled dicts: the
actor's weights (observation normalizer included) and a JSON ``meta`` naming the task, the observation and action
sizes, the action scale, the default pose and the settings that rebuild the network.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path

import torch
from tensordict import TensorDict

from rwmu_rl.errors import PolicyError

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


RANDOM_POLICY = "random:"
"""Prefix of a random-policy spec, ``random:STD[:TASK]``, accepted wherever a policy checkpoint is."""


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
        parts = spec[len(RANDOM_POLICY):].split(":")
        try:
            std = float(parts[0])
        except ValueError:
            std = -1.0
        if len(parts) > 2 or not std > 0:
            raise PolicyError(f"random policy {spec!r}: write random:STD[:TASK] with STD > 0, e.g. random:1.0")
        return cls(std, *parts[1:])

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


def save_policy(path: Path, actor: torch.nn.Module, meta: dict) -> None:
    """Write a policy checkpoint (tensors + JSON-able metadata + the tensors' sha256) atomically."""
    from rwmu_data.files import atomic_write
    from rwmu_models.checkpoint import tensors_sha256

    weights = {k: v.detach().cpu() for k, v in actor.state_dict().items()}
    blob = {"actor": weights, "meta": json.dumps(meta), "sha256": tensors_sha256(weights)}
    atomic_write(path, lambda tmp: torch.save(blob, tmp))


def read_policy_file(path: str | Path, device: str = "cpu") -> tuple[dict, dict]:
    """The (blob, meta) of a policy checkpoint, checked: readable as data, of the policy kind, intact.

    Raises:
        PolicyError: missing, truncated, not a policy (e.g. a world-model checkpoint), or damaged weights.
    """
    from rwmu_models.checkpoint import check_sha256

    path = Path(path)
    if not path.is_file():
        raise PolicyError(f"{path}: no such policy checkpoint")
    try:
        blob = torch.load(path, map_location=device, weights_only=True)
    except Exception as e:  # noqa: BLE001 - torch raises many types for damaged or foreign files
        raise PolicyError(f"{path} is not a readable policy checkpoint ({type(e).__name__}: {str(e)[:160]}); "
                          "it may be truncated or not a torch file: point to a policy.pt written by rwmu-train") \
            from None
    if isinstance(blob, dict) and blob.get("format", "").startswith("rwmu-world-model"):
        raise PolicyError(f"{path} is a world-model checkpoint, not a policy: pass it as --world-model, and a "
                          "policy.pt (rwmu-train policy / behaviour) as --policy")
    if not isinstance(blob, dict) or not isinstance(blob.get("meta"), str) or not isinstance(blob.get("actor"), dict):
        raise PolicyError(f"{path} is not an rwmu policy checkpoint (it needs 'actor' weights and 'meta'); point "
                          "to a policy.pt written by rwmu-train")
    try:
        meta = json.loads(blob["meta"])
        for key in ("obs_dim", "num_actions"):
            int(meta[key])
    except (ValueError, KeyError, TypeError) as e:
        raise PolicyError(f"{path}: its metadata is damaged ({type(e).__name__}: {e}); restore the file") from None
    check_sha256(path, blob["actor"], blob.get("sha256"), PolicyError)
    return blob, meta


def load_policy(path: str | Path, device: str = "cpu") -> Policy | RandomPolicy:
    """Load a policy checkpoint written by :func:`save_policy` (weights only, no code), or make the random policy of
    a ``random:STD[:TASK]`` spec (:class:`RandomPolicy`)."""
    if str(path).startswith(RANDOM_POLICY):
        return RandomPolicy.parse(str(path))
    blob, meta = read_policy_file(path, device)
    if meta.get("algorithm") == "sac":  # an off-policy actor (MOPO/MBPO-SAC): same call, other network
        from rwmu_rl.algorithms.sac import load_sac_policy

        return load_sac_policy(path, device)
    try:
        actor = build_actor(meta["obs_dim"], meta["num_actions"], PPOConfig(**_tuples(meta["ppo"])))
        actor.load_state_dict(blob["actor"])
    except (KeyError, TypeError, ValueError, RuntimeError) as e:
        raise PolicyError(f"{path}: its metadata and weights do not build a policy ({type(e).__name__}: "
                          f"{str(e)[:200]})") from None
    actor.eval()
    return Policy(actor.to(device), meta)


def _tuples(d: dict) -> dict:
    return {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}


__all__ = ["RANDOM_POLICY", "PPOConfig", "Policy", "RandomPolicy", "build_actor", "load_policy", "read_policy_file",
           "save_policy"]
