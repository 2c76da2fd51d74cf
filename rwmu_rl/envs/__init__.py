"""Batched MuJoCo environments and their dynamics domains ("sim", randomised "sim", fixed "real")."""

from rwmu_rl.envs.batched import EnvError, QuadrupedEnv, QuadrupedEnvConfig
from rwmu_rl.envs.domains import (
    DomainConfig,
    DomainError,
    DomainSample,
    make_domain,
    real_domain,
    sample_domain,
    sim_domain,
)
from rwmu_rl.envs.humanoid_env import HumanoidEnv, HumanoidEnvConfig

__all__ = ["DomainConfig", "DomainError", "DomainSample", "EnvError", "HumanoidEnv", "HumanoidEnvConfig",
           "QuadrupedEnv", "QuadrupedEnvConfig", "make_domain", "real_domain", "sample_domain",
           "sim_domain"]
