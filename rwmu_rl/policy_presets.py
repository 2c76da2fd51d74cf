"""Budgets of the policy learners behind ``rwmu-train policy --algo A --preset P``.

``paper`` is rwm-u.tex's MOPO-PPO table (4096 envs x 100 steps, 2500 iterations); the paper trains its SAC
baselines with "the same hyperparameters", so SAC gets the same imagined transitions. ``cpu`` is sized for
this project's 2-core machine: about 30 minutes per policy (MOPO-PPO: 1024 envs x 100 steps at ~4.5 s per
iteration, measured on the e2e world model).
"""

from __future__ import annotations

from dataclasses import dataclass

ALGORITHMS = {
    "mopo-ppo": "PPO in imagination on RWM-U, reward minus lambda * epistemic uncertainty (the paper's method)",
    "mbpo-ppo": "PPO in imagination without a penalty (lambda 0), on RWM or RWM-U",
    "mopo": "SAC on short model rollouts branched from dataset states, penalised, 5% real transitions",
    "mbpo": "SAC on short branched model rollouts without a penalty, 5% real transitions",
    "cql": "model-free offline RL: CQL(H) on the dataset's transitions, no world model",
    "bc": "behaviour cloning: regress the logged actions, no world model",
    "iql": "model-free offline RL: implicit Q-learning (expectile V, advantage-weighted BC), no world model",
}
"""``--algo`` name -> what it trains."""


PENALTY_UNCERTAINTY = "std-sum"
"""The epistemic definition MOPO-PPO's penalty uses by default: the std of the head means, summed over the
normalized state dimensions (the authors' code). Measured on RWM-U of the 800k:200k mix (`experiments/sessions-01-20/penalty_scale.py`,
256 envs x 100 imagined steps from dataset starts), the penalty at lambda = 1 per step, against the task reward per
step of the random tier (0.003) / iteration 150 (0.010) / the expert (0.021):

    var-mean (the paper's formula)   1.4e-5 / 2.3e-5 / 0.9e-5   1000x below the reward: MOPO-PPO is MBPO-PPO
    var-sum                          6.4e-4 / 1.0e-3 / 4.0e-4   2-20% of the reward
    std-sum  (default)               0.018 / 0.023 / 0.015      as large as the reward

Trained from the BC policy for 150 iterations, var-sum let PPO exploit the model: imagined return up, and the real
robot fell in 95% of the episodes (0.224). std-sum kept the policy where the model is right and improved on BC
(results/anymal-velocity). From a random policy, std-sum at lambda 1 makes a poor policy's net reward negative,
so PPO learned to fall: start from a policy that already stands (``--init-policy``), or lower lambda."""


PENALTY_REFERENCE = "none"
"""MOPO-PPO's penalty by default is the paper's lambda * u * dt. ``data`` (charge only uncertainty above the model's
own on the logged frames, :mod:`rwmu_rl.imagination.penalty`) is a setting: on RWM-U of the 800k:200k mix the
model is more uncertain on the logged frames (std-sum 1.13 teacher-forced, 1.21 open loop under the logged
actions) than in its own closed-loop imagination (expert 0.75, BC 0.76, a policy that exploits the model 0.86),
because logged states carry sensor noise and the mixed tier's falls; relative to that level nothing pays."""


@dataclass(frozen=True, kw_only=True)
class PolicyPreset:
    num_envs: int
    """Imagined envs (PPO) or parallel branches (SAC)."""
    steps_per_env: int
    """Imagined steps per env per iteration."""
    iterations: int
    """PPO iterations; for SAC, iterations of ``steps_per_env`` batched steps."""
    updates_per_step: int = 1
    """SAC gradient steps per batched env step."""
    gradient_steps: int = 20_000
    """Gradient steps of the dataset learners (cql, bc, iql)."""


PRESETS = {
    ("ppo", "paper"): PolicyPreset(num_envs=4096, steps_per_env=100, iterations=2500),
    ("ppo", "cpu"): PolicyPreset(num_envs=1024, steps_per_env=100, iterations=400),
    ("sac", "paper"): PolicyPreset(num_envs=4096, steps_per_env=100, iterations=2500, updates_per_step=4),
    ("sac", "cpu"): PolicyPreset(num_envs=256, steps_per_env=100, iterations=200, updates_per_step=4),
    ("cql", "paper"): PolicyPreset(num_envs=0, steps_per_env=0, iterations=0, gradient_steps=1_000_000),
    ("cql", "cpu"): PolicyPreset(num_envs=0, steps_per_env=0, iterations=0, gradient_steps=20_000),
    ("bc", "paper"): PolicyPreset(num_envs=0, steps_per_env=0, iterations=0, gradient_steps=100_000),
    ("bc", "cpu"): PolicyPreset(num_envs=0, steps_per_env=0, iterations=0, gradient_steps=10_000),
    ("iql", "paper"): PolicyPreset(num_envs=0, steps_per_env=0, iterations=0, gradient_steps=1_000_000),
    ("iql", "cpu"): PolicyPreset(num_envs=0, steps_per_env=0, iterations=0, gradient_steps=30_000),
}
"""(learner, preset) -> budget; learner is ``ppo`` for mopo-ppo / mbpo-ppo, ``sac`` for mopo / mbpo, else the algo."""

PRESET_NAMES: tuple[str, ...] = tuple(dict.fromkeys(preset for _, preset in sorted(PRESETS)))
"""``--preset`` names: ``cpu`` and ``paper``."""


def learner(algo: str) -> str:
    """``ppo``, ``sac``, ``cql``, ``bc`` or ``iql`` for an ``--algo`` name."""
    return algo if algo in ("cql", "bc", "iql") else "ppo" if algo.endswith("-ppo") else "sac"


__all__ = ["ALGORITHMS", "PENALTY_REFERENCE", "PENALTY_UNCERTAINTY", "PRESETS", "PRESET_NAMES", "PolicyPreset", "learner"]
