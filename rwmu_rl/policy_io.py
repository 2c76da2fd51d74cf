"""The policy checkpoint file every learner writes and ``rwmu-eval policy`` reads, and one loader per algorithm.

The ground floor of the policy code: it imports no learner, and the learners import it (PPO's actor in
:mod:`rwmu_rl.behaviour.policy`, SAC's in :mod:`rwmu_rl.algorithms.sac`), so neither imports the other. A checkpoint
holds plain tensors and primitives (``torch.load(weights_only=True)``: a checkpoint is data, never code)::

    policy.pt              one torch.save'd dict
    ├── actor              {name: tensor}: the actor's state_dict (observation normalizer included)
    ├── meta               JSON: algorithm, task, obs_dim, num_actions, action_scale, default_pose and the
    │                      settings that rebuild the network ("ppo" or "sac")
    └── sha256             of the actor's tensors (:func:`rwmu_models.checkpoint.tensors_sha256`)

:func:`load_policy` reads and checks the file, then hands it to the loader that :data:`POLICY_LOADERS` names for
its ``meta["algorithm"]``. Loaders are named as ``module:function`` and imported only when a checkpoint of their kind
is loaded, as rsl_rl names its classes.
"""

from __future__ import annotations

import importlib
import json
from collections.abc import Callable
from pathlib import Path

import torch

from rwmu_rl.errors import PolicyError

PolicyLoader = Callable[[str | Path, dict | None, dict, str], torch.nn.Module]
"""``loader(path, blob, meta, device) -> policy``: a policy module from a checked checkpoint (for a policy that has no
file, a random one, ``path`` is its spec and ``blob`` None). The policy maps (num_envs, obs_dim) -> (num_envs, num_actions)."""

RANDOM_POLICY = "random:"
"""Prefix of a random-policy spec, ``random:STD[:TASK]``, accepted wherever a policy checkpoint is."""

_PPO_ACTOR = "rwmu_rl.behaviour.policy:load_ppo_actor"
POLICY_LOADERS: dict[str, str | PolicyLoader] = {
    "PPO": _PPO_ACTOR,  # rwmu-train behaviour; its checkpoints carry no "algorithm", read as PPO
    "MOPO-PPO": _PPO_ACTOR,  # rwmu-train policy, in imagination
    "MBPO-PPO": _PPO_ACTOR,
    "BC": _PPO_ACTOR,  # the offline baselines fit PPO's actor
    "IQL": _PPO_ACTOR,
    "sac": "rwmu_rl.algorithms.sac:load_sac_checkpoint",  # MOPO/MBPO-SAC and CQL
    "random": "rwmu_rl.behaviour.policy:load_random_policy",
    "walker": "rwmu_rl.behaviour.walker:load_walker",  # the humanoid's walking controller (g1-velocity)
}
"""Loader of each ``meta["algorithm"]``: a :data:`PolicyLoader` or the ``module:function`` that is one. An unlisted
algorithm whose meta carries PPO's network settings (``"ppo"``) loads as PPO's actor."""


def register_policy_loader(algorithm: str, loader: str | PolicyLoader) -> None:
    """Make :func:`load_policy` load checkpoints whose ``meta["algorithm"]`` is ``algorithm`` with ``loader``."""
    POLICY_LOADERS[algorithm] = loader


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


def parse_random_spec(spec: str) -> tuple[float, str | None]:
    """The (std, task or None) of a ``random:STD[:TASK]`` spec, e.g. ``random:1.0`` or ``random:0.5:g1-velocity``.

    Raises:
        PolicyError: no STD > 0, or more than two fields.
    """
    parts = spec[len(RANDOM_POLICY):].split(":")
    try:
        std = float(parts[0])
    except ValueError:
        std = -1.0
    if len(parts) > 2 or not std > 0:
        raise PolicyError(f"random policy {spec!r}: write random:STD[:TASK] with STD > 0, e.g. random:1.0")
    return std, (parts[1] if len(parts) == 2 else None)


def load_policy(path: str | Path, device: str = "cpu") -> torch.nn.Module:
    """Load a policy checkpoint written by :func:`save_policy` (weights only, no code) with its algorithm's loader,
    or make the random policy of a ``random:STD[:TASK]`` spec.

    Returns:
        A module mapping observations (num_envs, obs_dim) to actions (num_envs, num_actions), with a ``meta`` dict.

    Raises:
        PolicyError: the file is not an intact policy checkpoint (:func:`read_policy_file`), or its algorithm has no
            loader.
    """
    if str(path).startswith(RANDOM_POLICY):
        std, task = parse_random_spec(str(path))
        meta = {"algorithm": "random", "std": std} | ({"task": task} if task is not None else {})
        return _loader("random", path)(path, None, meta, device)
    blob, meta = read_policy_file(path, device)
    algorithm = meta.get("algorithm") or "PPO"
    if algorithm not in POLICY_LOADERS and "ppo" in meta:
        algorithm = "PPO"
    return _loader(algorithm, path)(path, blob, meta, device)


def _loader(algorithm: str, path: str | Path) -> PolicyLoader:
    loader = POLICY_LOADERS.get(algorithm)
    if loader is None:
        raise PolicyError(f"{path}: no loader for policies of algorithm {algorithm!r}; known: "
                          f"{', '.join(POLICY_LOADERS)} (add one with register_policy_loader)")
    if isinstance(loader, str):
        module, _, name = loader.partition(":")
        loader = getattr(importlib.import_module(module), name)
    return loader


__all__ = ["POLICY_LOADERS", "RANDOM_POLICY", "PolicyLoader", "load_policy", "parse_random_spec", "read_policy_file",
           "register_policy_loader", "save_policy"]
