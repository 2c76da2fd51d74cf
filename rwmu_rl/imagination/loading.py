"""What an imagination loads besides its world model: a penalty ensemble, a deep-ensemble stack, a policy.

Each loader checks that the loaded thing fits the imagination it joins (widths, ensemble size) and says which
setting to change when it does not.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import torch

from rwmu_models.model import WorldModel
from rwmu_models.stack import ModelStack
from rwmu_rl.errors import ImaginationError


def load_penalty_model(path: str, dynamics: WorldModel, uncertainty: str | None,
                       device: torch.device) -> WorldModel:
    """The ``penalty_model``: an ensemble over the dynamics model's state and action layout, frozen, with the
    imagination's ``uncertainty`` definition when it sets one."""
    from rwmu_models.checkpoint import load_world_model

    model, _ = load_world_model(path, map_location=device)
    mine, theirs = dynamics.config, model.config
    if (theirs.state_dim, theirs.action_dim) != (mine.state_dim, mine.action_dim):
        raise ImaginationError(f"`penalty_model` {path}: state and action widths {theirs.state_dim}, "
                               f"{theirs.action_dim}; the dynamics model's are {mine.state_dim}, {mine.action_dim}")
    if theirs.ensemble_size < 2:
        raise ImaginationError(f"`penalty_model` {path} is an RWM (B = 1): it has no epistemic uncertainty; "
                               "train it with --ensemble 5")
    if uncertainty is not None:
        from rwmu_models.config import UncertaintyConfig

        model.config = replace(theirs, uncertainty=UncertaintyConfig.parse(uncertainty))
    return model.to(device).eval()


def stack_models(model: WorldModel, paths: tuple[str, ...], device: torch.device) -> ModelStack:
    """The dynamics model and the ``ensemble_with`` models as one deep ensemble."""
    from rwmu_models.checkpoint import load_world_model
    from rwmu_models.errors import ModelError

    try:
        return ModelStack([model, *(load_world_model(p, map_location=device)[0] for p in paths)])
    except ModelError as err:
        raise ImaginationError(f"`ensemble_with`: {err}") from None


def load_fitting_policy(path: Path, field_name: str, num_obs: int, num_actions: int, device: torch.device):
    """A policy checkpoint for ``num_obs`` -> ``num_actions``; ``field_name`` is the setting that named it."""
    from rwmu_rl.behaviour.ppo import load_policy

    policy = load_policy(path, device=str(device))
    if policy.meta.get("obs_dim") != num_obs or policy.meta.get("num_actions") != num_actions:
        raise ImaginationError(f"`{field_name}` {path}: a policy for {policy.meta.get('obs_dim')} -> "
                               f"{policy.meta.get('num_actions')}, this imagination needs {num_obs} -> {num_actions}")
    return policy
