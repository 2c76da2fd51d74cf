"""Named recipes of ``rwmu-train policy --recipe R``: whole sets of settings that were measured together.

A recipe fills :class:`~rwmu_rl.policy_config.PolicyTrainConfig` settings, by dotted name; an option given on the
command line (or a setting given to :meth:`PolicyTrainConfig.from_recipe`) wins over it. A recipe that departs from the paper says so,
and its policies get their own row in the results (``results/<task>/results.json``'s ``recipe``), never the
MOPO-PPO row of the paper's recipe.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from rwmu_rl.errors import ImaginationError

BEHAVIOUR = "$behaviour_policy"
"""A recipe value that stands for the run's ``behaviour_policy`` (e.g. a penalty reference that is BC)."""


@dataclass(frozen=True, kw_only=True)
class Recipe:
    """A named set of policy-training settings."""

    name: str
    summary: str
    """One line for ``--help``."""
    settings: dict[str, Any] = field(default_factory=dict)
    """Setting (dotted name, or key) -> value."""
    departure: bool = False
    """True where the recipe departs from the paper and the authors' code."""
    needs: tuple[str, ...] = ()
    """Settings (keys) the user must give (e.g. the behaviour policy to clone)."""


RECIPES: dict[str, Recipe] = {r.name: r for r in (
    Recipe(name="paper", summary="rwm-u.tex Algorithm 1: dataset starts warmed up on M = 32 frames, every env "
                                 "restarted each iteration of 100 steps, exits by the termination head"),
    Recipe(name="authors", summary="the authors' offline code (robotic_world_model_lite): cold one-frame starts, "
                                   "episodes to 256 steps, imagined pushes of 0.5 m/s every 48-96 steps, their "
                                   "uniform observation noise, Bessel std-sum u, init std 1.0, no observation "
                                   "normalisation, 8192 envs x 24 steps x 500 iterations (98M steps)",
           settings={"budget.num_envs": 8192, "budget.steps_per_env": 24, "budget.iterations": 500,
                     "imagination.exits.horizon": 256, "imagination.exits.rule": "termination_head",
                     "imagination.starts.restart_every": 0, "imagination.starts.warmup": "cold",
                     "imagination.pushes.interval": (48, 96), "imagination.pushes.speed": 0.5,
                     "imagination.noise.obs": 1.0, "imagination.noise.form": "uniform",
                     "imagination.heads.mode": "random_per_env", "imagination.heads.feedback": "mean",
                     "penalty.uncertainty": "bstd-sum", "penalty.reference": "none",
                     "ppo.init_std": 1.0, "ppo.obs_normalization": False}),
    Recipe(name="bc-clone", summary="a departure: MOPO-PPO from a random actor with 8 passes of behaviour cloning "
                                    "toward --behaviour-policy after every update, head trajectories with any-head "
                                    "falls and rule exits, lambda 0.25 above the behaviour policy's uncertainty, 512 "
                                    "envs x 100 steps x 100 iterations (docs/results/quadruped.md: 0.692 with 4.7% falls on real over "
                                    "three seeds, BC 0.691)",
           settings={"budget.num_envs": 512, "budget.iterations": 100,
                     "imagination.heads.mode": "head_trajectories", "imagination.heads.fall_rule": "any_head",
                     "imagination.exits.rule": "head_and_rules", "penalty.lambda": 0.25,
                     "penalty.reference": BEHAVIOUR, "behaviour.weight": 0.0, "behaviour.clone_epochs": 8},
           departure=True, needs=("behaviour_policy",)),
)}
"""Recipes by name."""


def recipe_settings(name: str, given: dict[str, Any], keys: Callable[[dict, str], dict]) -> dict[str, Any]:
    """The settings (by key) recipe ``name`` sets, under the ``given`` ones (by key), with its placeholders filled in;
    ``keys`` turns the recipe's dotted names into keys (``PolicyTrainConfig.field_values``, passed in so that the
    registry does not import the config that reads it).

    Raises:
        ImaginationError: an unknown recipe, or one whose needed fields are not given.
    """
    if name not in RECIPES:
        raise ImaginationError(f"`recipe` must be one of {', '.join(RECIPES)}, got {name!r}")
    recipe = RECIPES[name]
    missing = [f for f in recipe.needs if given.get(f) is None]
    if missing:
        flags = ", ".join("--" + f.replace("_", "-") for f in missing)
        raise ImaginationError(f"--recipe {name} needs {flags} (e.g. --algo bc's policy.pt)")
    out = {**keys(recipe.settings, f"recipe {name}"), **given}
    return {k: str(given["behaviour_policy"]) if v == BEHAVIOUR else v for k, v in out.items()}


def recipe_help() -> str:
    """``--recipe``'s help text: each recipe on a line."""
    return "; ".join(f"{r.name}: {r.summary}" for r in RECIPES.values()).replace("%", "%%")  # argparse formats it


__all__ = ["RECIPES", "Recipe", "recipe_help", "recipe_settings"]
