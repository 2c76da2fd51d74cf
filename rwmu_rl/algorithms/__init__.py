"""Policy optimisers beyond rsl_rl's PPO: SAC for the MBPO and MOPO baselines (rwm-u.tex), CQL."""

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
