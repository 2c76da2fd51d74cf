"""Offline RL on logged datasets: dataset frames as (s, a, r, s') transitions for model-free baselines (CQL)."""

from rwmu_rl.offline.transitions import dataset_transitions

__all__ = ["dataset_transitions"]
