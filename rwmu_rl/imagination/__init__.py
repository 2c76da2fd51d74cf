"""Policy learning in imagination: the world model as a batched VecEnv, and MOPO-PPO on it."""

from rwmu_rl.imagination.build import ImaginationParts, build_imagination
from rwmu_rl.imagination.env import (
    ImaginationConfig,
    ImaginationEnv,
    ImaginationError,
    ImaginationStats,
    StartHistories,
)
from rwmu_rl.imagination.train import IMAGINATION_STEPS_PER_ENV, algorithm_name, imagination_ppo, train_in_imagination

__all__ = [
    "IMAGINATION_STEPS_PER_ENV",
    "ImaginationConfig",
    "ImaginationEnv",
    "ImaginationError",
    "ImaginationParts",
    "ImaginationStats",
    "StartHistories",
    "algorithm_name",
    "build_imagination",
    "imagination_ppo",
    "train_in_imagination",
]
