"""Policy optimisers beyond rsl_rl's PPO: SAC for the MBPO and MOPO baselines (rwm-u.tex), CQL, BC, IQL; PPO with a
behaviour-cloning phase is :mod:`rwmu_rl.algorithms.clone_ppo` (imported by rsl_rl's runner from its class name)."""

from rwmu_rl.algorithms.branched import train_branched_sac
from rwmu_rl.algorithms.sac import (
    SAC,
    ReplayBuffer,
    SACConfig,
    SACError,
    SACPolicy,
    SquashedGaussianActor,
    load_sac_policy,
    save_sac_policy,
    squashed_log_prob,
    step_targets,
    train_sac,
)

__all__ = ["SAC", "ReplayBuffer", "SACConfig", "SACError", "SACPolicy", "SquashedGaussianActor", "load_sac_policy",
           "save_sac_policy", "squashed_log_prob", "step_targets", "train_branched_sac", "train_sac"]
