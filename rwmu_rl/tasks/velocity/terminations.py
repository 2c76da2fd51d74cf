"""Episode ends of the velocity-tracking task: failures terminate, time-outs truncate.

Kept apart because PPO bootstraps the value at a time-out but not at a failure (rwm-u.tex: "Failure
events are explicitly modeled and used to terminate unsafe rollouts"; imagination is cut at a horizon).
"""

from __future__ import annotations

import math

import torch

from rwmu_rl.tasks.state import RobotState
from rwmu_rl.tasks.velocity.config import TaskError, VelocityTaskConfig


def bad_contact(contacts: torch.Tensor, body_ids: list[int], threshold: float,
                base_contact: torch.Tensor | None = None) -> torch.Tensor:
    """True where any listed body (e.g. a thigh) or the base touches. Shape: (num_envs,) bool.

    Args:
        contacts: Contact values in profile order, 0/1 or probabilities. Shape: (num_envs, num_bodies).
        body_ids: Columns of ``contacts`` whose contact ends the episode.
        threshold: A value above this counts as contact.
        base_contact: Optional base contact flag from the simulator, bool. Shape: (num_envs,).
    """
    hit = torch.any(contacts[:, body_ids] > threshold, dim=1)
    if base_contact is not None:
        hit = hit | base_contact.bool()
    return hit


def bad_orientation(projected_gravity_b: torch.Tensor, max_tilt_rad: float) -> torch.Tensor:
    """True where the base tilts more than ``max_tilt_rad``: g_z / |g| > -cos(max_tilt). Shape: (num_envs,) bool.

    ``projected_gravity_b`` is the gravity direction in the base frame, (0, 0, -1) upright, and the tilt angle
    is acos(-g_z / |g|): normalised, so that the rule holds on a predicted (not unit) vector too. Exactly at the
    limit does not terminate.
    """
    g = projected_gravity_b
    return g[:, 2] / g.norm(dim=1).clamp_min(1e-6) > -math.cos(max_tilt_rad)


def time_out(episode_step: torch.Tensor, episode_length_steps: int) -> torch.Tensor:
    """True where the episode has run its length. Shape: (num_envs,) bool.

    ``episode_step`` counts the steps taken in the episode including this one, (num_envs,) int.
    """
    return episode_step >= episode_length_steps


def compute_terminations(cfg: VelocityTaskConfig, state: RobotState, episode_step: torch.Tensor, *,
                         base_contact: torch.Tensor | None = None
                         ) -> tuple[torch.Tensor, torch.Tensor, dict[str, torch.Tensor]]:
    """Failures (terminated) and time-outs (truncated) of one step.

    A step that both fails and times out counts as terminated only, so its value is never bootstrapped.

    Args:
        cfg: Task config (contact layout, tilt limit, episode length).
        state: State after the step; reads ``contacts`` and ``projected_gravity_b``.
        episode_step: Steps taken in the episode including this one. Shape: (num_envs,) int.
        base_contact: Optional base contact flag from the simulator. Shape: (num_envs,) bool.

    Returns:
        terminated (num_envs,) bool, truncated (num_envs,) bool, and each cause (num_envs,) bool for logging
        (``bad_contact``, ``bad_orientation``, ``time_out``).

    Raises:
        TaskError: the state lacks a field a termination needs.
    """
    if state.projected_gravity_b is None:
        raise TaskError("compute_terminations needs state.projected_gravity_b, got None")
    if state.contacts is None and cfg.termination_contact_ids:
        raise TaskError("compute_terminations needs state.contacts for `termination_contact_bodies` "
                        f"{list(cfg.termination_contact_bodies)}, got None")
    num_envs = state.projected_gravity_b.shape[0]
    if state.contacts is not None:
        contact = bad_contact(state.contacts, cfg.termination_contact_ids, cfg.contact_threshold, base_contact)
    else:
        contact = torch.zeros(num_envs, dtype=torch.bool, device=state.projected_gravity_b.device)
        if base_contact is not None:
            contact = contact | base_contact.bool()
    tilt = bad_orientation(state.projected_gravity_b, cfg.max_tilt_rad)
    timeout = time_out(episode_step, cfg.episode_length_steps)
    terminated = contact | tilt
    truncated = timeout & ~terminated
    return terminated, truncated, {"bad_contact": contact, "bad_orientation": tilt, "time_out": timeout}


__all__ = ["bad_contact", "bad_orientation", "compute_terminations", "time_out"]
