"""Diagnostics that tell whether a world model is fit to train a policy in, before any PPO budget is spent."""

from rwmu_rl.diagnostics.kick import KickConfig, KickRuns, format_kick, kick_report, true_runs

__all__ = ["KickConfig", "KickRuns", "format_kick", "kick_report", "true_runs"]
