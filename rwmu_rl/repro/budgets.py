"""The named budgets of ``rwmu-repro``: how much data, training and scoring each paper experiment gets.

One table (:data:`BUDGETS`) for every experiment: ``smoke`` runs a whole experiment in about a minute on 2 CPU
cores (it shows each step works, not a result), ``cpu`` is the presets this project measures its results with on
2 cores (hours to days per experiment), ``paper`` the presets of rwm-u.tex (a GPU).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Literal

from rwmu_rl.errors import ReproError

EXPERIMENTS = ("table1", "fig3", "fig4", "table2")
"""The paper experiments ``rwmu-repro`` runs, one subcommand each."""

TIERS = ("random", "medium", "expert", "mixed")
"""The behaviour tiers of Table 1 (rwm-u.tex, "Generality across Robotic Environments")."""

TABLE1_LEARNERS = ("bc", "iql", "cql", "mbpo-ppo", "mopo-ppo")
"""Table 1's learners by default at the ``cpu`` and ``paper`` budgets."""

SIM_SHARES = (1.0, 0.8, 0.6, 0.4)
"""Table 2's mixtures: the sim share of each mixture's transitions (1M:0, 800k:200k, 600k:400k, 400k:600k)."""


@dataclass(frozen=True, kw_only=True)
class ReproBudget:
    """What one named budget gives every step of an experiment."""

    transitions: int
    """Transitions of each collection (a Table 1 tier, the Figure 3 and 4 datasets)."""
    mix_transitions: int
    """Table 2: transitions of each sim:real mixture (the paper's 1M); each domain is collected with a margin."""
    collect_envs: int
    """Robots in parallel in ``rwmu-data collect`` (log files per collection)."""
    world_model_preset: Literal["cpu", "paper"]
    """``rwmu-train world-model --preset``."""
    world_model_iterations: int | None
    """World-model optimizer steps; None: the preset's."""
    world_model_batch_size: int | None
    """Windows per world-model step; None: the preset's."""
    world_model_val_windows: int | None
    """Fixed validation windows; None: the preset's."""
    policy_preset: Literal["cpu", "paper"]
    """``rwmu-train policy --preset`` (and ``sweep``)."""
    ppo_iterations: int | None
    """PPO (and SAC) iterations in imagination; None: the preset's."""
    ppo_num_envs: int | None
    """Imagined envs; None: the preset's."""
    ppo_steps_per_env: int | None
    """Imagined steps per env per iteration; None: the preset's."""
    gradient_steps: int | None
    """Gradient steps of the dataset learners (bc, iql, cql); None: the preset's."""
    eval_episodes: int
    """Episodes of each ``rwmu-eval policy`` run (and of each sweep lambda's score)."""
    eval_seeds: tuple[int, ...]
    """``rwmu-eval policy --seed`` values: each policy is scored once per seed, the table gives mean and s.e."""
    horizon: int
    """Figure 3: predicted steps after the 32 history frames."""
    lambdas: tuple[float, ...]
    """Figure 4: the swept penalty weights."""
    tiers: tuple[str, ...]
    """Table 1's tiers when ``--tiers`` is not given."""
    learners: tuple[str, ...]
    """Table 1's learners when ``--learners`` is not given."""

    def __post_init__(self):
        for name in ("transitions", "mix_transitions", "collect_envs", "eval_episodes", "horizon"):
            if getattr(self, name) < 1:
                raise ReproError(f"`{name}` must be >= 1, got {getattr(self, name)!r}")
        if not self.eval_seeds or len(set(self.eval_seeds)) != len(self.eval_seeds):
            raise ReproError(f"`eval_seeds` must be distinct seeds, at least one, got {self.eval_seeds!r}")
        unknown = [t for t in self.tiers if t not in TIERS]
        if unknown:
            raise ReproError(f"`tiers` must be among {', '.join(TIERS)}, got {unknown[0]!r}")

    def as_dict(self) -> dict:
        """Plain data for the experiment's JSON."""
        return asdict(self)


BUDGETS: dict[str, ReproBudget] = {
    "smoke": ReproBudget(transitions=1_500, mix_transitions=3_000, collect_envs=4, world_model_preset="cpu",
                         world_model_iterations=4, world_model_batch_size=8, world_model_val_windows=16,
                         policy_preset="cpu", ppo_iterations=2, ppo_num_envs=64, ppo_steps_per_env=16,
                         gradient_steps=50, eval_episodes=2, eval_seeds=(1, 2, 3), horizon=40, lambdas=(0.0, 1.0),
                         tiers=("expert",), learners=("bc", "mbpo-ppo")),
    "cpu": ReproBudget(transitions=200_000, mix_transitions=1_000_000, collect_envs=16, world_model_preset="cpu",
                       world_model_iterations=None, world_model_batch_size=None, world_model_val_windows=None,
                       policy_preset="cpu", ppo_iterations=None, ppo_num_envs=None, ppo_steps_per_env=None,
                       gradient_steps=None, eval_episodes=64, eval_seeds=(1, 2, 3), horizon=200,
                       lambdas=(0.0, 0.2, 0.5, 1.0, 2.0, 5.0), tiers=TIERS, learners=TABLE1_LEARNERS),
    "paper": ReproBudget(transitions=1_000_000, mix_transitions=1_000_000, collect_envs=16,
                         world_model_preset="paper", world_model_iterations=None, world_model_batch_size=None,
                         world_model_val_windows=None, policy_preset="paper", ppo_iterations=None, ppo_num_envs=None,
                         ppo_steps_per_env=None, gradient_steps=None, eval_episodes=64, eval_seeds=(1, 2, 3),
                         horizon=200, lambdas=(0.0, 0.2, 0.5, 1.0, 2.0, 5.0), tiers=TIERS, learners=TABLE1_LEARNERS),
}
"""``--budget`` name -> budget. ``cpu`` collects as the README's whole pipeline does (Table 2: 1M per mixture)."""


def budget(name: str) -> ReproBudget:
    """The budget called ``name``.

    Raises:
        ReproError: no such budget; the message lists them.
    """
    if name not in BUDGETS:
        raise ReproError(f"--budget {name!r} is not a budget; choose one of {', '.join(BUDGETS)}")
    return BUDGETS[name]


__all__ = ["BUDGETS", "EXPERIMENTS", "SIM_SHARES", "TABLE1_LEARNERS", "TIERS", "ReproBudget", "budget"]
