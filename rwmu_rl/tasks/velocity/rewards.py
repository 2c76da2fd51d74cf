"""Reward terms of the velocity-tracking task (rwm-u.tex, Appendix "Reward functions").

Each term is a pure function of state tensors returning the unweighted value, shape (num_envs,);
:func:`compute_rewards` weights them (rwm-u.tex Table "Reward weights"), optionally scales by dt, and
returns each weighted term for logging. The same functions score MuJoCo states and world-model
predictions, so nothing here reads an env or keeps state: the feet air-time timer is passed in and
returned (:class:`RewardTimers`).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from rwmu_rl.tasks.state import RobotState
from rwmu_rl.tasks.velocity.config import TaskError, VelocityTaskConfig


def track_lin_vel_xy_exp(base_lin_vel_b: torch.Tensor, command: torch.Tensor, sigma: float) -> torch.Tensor:
    """exp(-|c_xy - v_xy|^2 / sigma^2), base-frame linear velocity against the command. Shape: (num_envs,)."""
    error = torch.sum(torch.square(command[:, :2] - base_lin_vel_b[:, :2]), dim=1)
    return torch.exp(-error / sigma**2)


def track_ang_vel_z_exp(base_ang_vel_b: torch.Tensor, command: torch.Tensor, sigma: float) -> torch.Tensor:
    """exp(-(c_z - omega_z)^2 / sigma^2), yaw rate against the yaw-rate command. Shape: (num_envs,)."""
    return torch.exp(-torch.square(command[:, 2] - base_ang_vel_b[:, 2]) / sigma**2)


def lin_vel_z_l2(base_lin_vel_b: torch.Tensor) -> torch.Tensor:
    """v_z^2, the squared vertical base velocity. Shape: (num_envs,)."""
    return torch.square(base_lin_vel_b[:, 2])


def ang_vel_xy_l2(base_ang_vel_b: torch.Tensor) -> torch.Tensor:
    """|omega_xy|^2, the squared roll and pitch rates. Shape: (num_envs,)."""
    return torch.sum(torch.square(base_ang_vel_b[:, :2]), dim=1)


def joint_torque_l2(joint_torque: torch.Tensor) -> torch.Tensor:
    """|tau|^2 summed over joints. Shape: (num_envs,)."""
    return torch.sum(torch.square(joint_torque), dim=1)


def joint_acc_l2(joint_vel: torch.Tensor, prev_joint_vel: torch.Tensor, dt_s: float) -> torch.Tensor:
    """|(qd - qd_prev) / dt|^2 summed over joints: acceleration from joint velocities. Shape: (num_envs,)."""
    return torch.sum(torch.square((joint_vel - prev_joint_vel) / dt_s), dim=1)


def action_rate_l2(action: torch.Tensor, prev_action: torch.Tensor) -> torch.Tensor:
    """|a - a_prev|^2 summed over action dimensions. Shape: (num_envs,)."""
    return torch.sum(torch.square(action - prev_action), dim=1)


def update_air_time(air_time_s: torch.Tensor, foot_contact: torch.Tensor,
                    dt_s: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Advance the per-foot air-time timers by one control step.

    The timer counts dt for every step a foot is seen without contact and is 0 while in contact, so a
    foot that lands after k airborne steps had an air time of k * dt. A first contact is a contact now
    with a timer above 0 (airborne at the previous step).

    Args:
        air_time_s: Timers before this step, in s. Shape: (num_envs, num_feet).
        foot_contact: Contact at this step, bool. Shape: (num_envs, num_feet).
        dt_s: Control period in s.

    Returns:
        The timers after this step (num_envs, num_feet) and the first-contact mask (num_envs, num_feet).
    """
    first_contact = foot_contact & (air_time_s > 0)
    new_air_time_s = torch.where(foot_contact, torch.zeros_like(air_time_s), air_time_s + dt_s)
    return new_air_time_s, first_contact


def feet_air_time(air_time_s: torch.Tensor, first_contact: torch.Tensor, command: torch.Tensor,
                  threshold_s: float, min_command: float) -> torch.Tensor:
    """sum_f (t_air_f - threshold) over feet landing now, paid only while |c_xy| > min_command. Shape: (num_envs,).

    ``air_time_s`` is the timer before :func:`update_air_time` (the landing foot's finished air phase).
    """
    reward = torch.sum((air_time_s - threshold_s) * first_contact, dim=1)
    return reward * (torch.linalg.vector_norm(command[:, :2], dim=1) > min_command)


def undesired_contacts(contacts: torch.Tensor, body_ids: list[int], threshold: float) -> torch.Tensor:
    """Count of the listed bodies in contact (value > threshold). Shape: (num_envs,)."""
    return torch.sum(contacts[:, body_ids] > threshold, dim=1).to(contacts.dtype)


def flat_orientation_l2(projected_gravity_b: torch.Tensor) -> torch.Tensor:
    """|g_xy|^2, the squared x, y components of the base-frame gravity direction. Shape: (num_envs,)."""
    return torch.sum(torch.square(projected_gravity_b[:, :2]), dim=1)


def foot_clearance(foot_height_m: torch.Tensor, foot_speed_mps: torch.Tensor, target_m: float, std: float,
                   tanh_mult: float) -> torch.Tensor:
    """exp(-sum_f (h_f - target)^2 tanh(k |v_f|) / std): moving (swing) feet near the target height. Shape: (num_envs,).

    The form of Isaac Lab's ``foot_clearance_reward``; rwm-u.tex only says "clearance height of the
    swing feet". ``foot_height_m`` and ``foot_speed_mps`` are (num_envs, num_feet).
    """
    error = torch.square(foot_height_m - target_m) * torch.tanh(tanh_mult * foot_speed_mps.abs())
    return torch.exp(-torch.sum(error, dim=1) / std)


def joint_deviation_l1(joint_pos: torch.Tensor, default_joint_pos: torch.Tensor) -> torch.Tensor:
    """|q - q_0|_1 summed over joints. Shape: (num_envs,)."""
    return torch.sum(torch.abs(joint_pos - default_joint_pos), dim=1)


@dataclass
class RewardTimers:
    """Per-env reward state carried between steps; passed in and returned, never kept by the task."""

    feet_air_time_s: torch.Tensor
    """Air time of each foot in s. Shape: (num_envs, num_feet)."""

    @classmethod
    def zeros(cls, num_envs: int, num_feet: int, device: torch.device | str | None = None) -> RewardTimers:
        """Timers for envs that start with every foot on the ground."""
        return cls(feet_air_time_s=torch.zeros(num_envs, num_feet, device=device))

    def reset(self, mask: torch.Tensor) -> RewardTimers:
        """New timers with the envs in ``mask`` (num_envs,) bool set back to zero."""
        return RewardTimers(feet_air_time_s=self.feet_air_time_s * ~mask[:, None])


def _need(value, what: str, term: str):
    if value is None:
        raise TaskError(f"reward term `{term}` has a non-zero weight but {what} is None; pass it, or set the "
                        f"weight to 0.0")
    return value


def compute_rewards(cfg: VelocityTaskConfig, state: RobotState, prev_state: RobotState | None,
                    command: torch.Tensor, action: torch.Tensor, prev_action: torch.Tensor,
                    timers: RewardTimers | None, *, foot_height_m: torch.Tensor | None = None,
                    foot_speed_mps: torch.Tensor | None = None
                    ) -> tuple[torch.Tensor, dict[str, torch.Tensor], RewardTimers | None]:
    """Weighted sum of the task's reward terms, each term also returned for logging.

    r = sum_i w_i * f_i(state) * (dt if ``cfg.scale_rewards_by_dt`` else 1). Terms whose weight is 0.0
    are skipped (not computed, not in ``terms``), so their inputs may be None.

    Args:
        cfg: Task config (weights, temperatures, contact layout, dt).
        state: State after the step. Fields (num_envs, dim).
        prev_state: State before the step (joint acceleration reads its ``joint_vel``); at an episode start
            pass ``state`` itself (zero acceleration).
        command: Velocity command (c_x, c_y, c_yaw) in the base frame. Shape: (num_envs, 3).
        action: Action of this step. Shape: (num_envs, num_actions).
        prev_action: Action of the previous step (zeros at an episode start). Shape: (num_envs, num_actions).
        timers: Air-time timers before this step; may be None when the feet-air-time weight is 0.
        foot_height_m: Foot heights above ground, for foot clearance. Shape: (num_envs, num_feet).
        foot_speed_mps: Horizontal foot speeds, for foot clearance. Shape: (num_envs, num_feet).

    Returns:
        total (num_envs,), {term name: weighted term (num_envs,)}, and the timers after this step.

    Raises:
        TaskError: a term with a non-zero weight lacks its input.
    """
    w = cfg.weights
    raw: dict[str, torch.Tensor] = {}
    if w.track_lin_vel_xy:
        raw["track_lin_vel_xy"] = track_lin_vel_xy_exp(
            _need(state.base_lin_vel_b, "state.base_lin_vel_b", "track_lin_vel_xy"), command,
            cfg.tracking_sigma_lin_vel)
    if w.track_ang_vel_z:
        raw["track_ang_vel_z"] = track_ang_vel_z_exp(
            _need(state.base_ang_vel_b, "state.base_ang_vel_b", "track_ang_vel_z"), command,
            cfg.tracking_sigma_ang_vel)
    if w.lin_vel_z:
        raw["lin_vel_z"] = lin_vel_z_l2(_need(state.base_lin_vel_b, "state.base_lin_vel_b", "lin_vel_z"))
    if w.ang_vel_xy:
        raw["ang_vel_xy"] = ang_vel_xy_l2(_need(state.base_ang_vel_b, "state.base_ang_vel_b", "ang_vel_xy"))
    if w.joint_torque:
        raw["joint_torque"] = joint_torque_l2(_need(state.joint_torque, "state.joint_torque", "joint_torque"))
    if w.joint_acc:
        prev = _need(prev_state, "prev_state", "joint_acc")
        raw["joint_acc"] = joint_acc_l2(_need(state.joint_vel, "state.joint_vel", "joint_acc"),
                                        _need(prev.joint_vel, "prev_state.joint_vel", "joint_acc"), cfg.dt_s)
    if w.action_rate:
        raw["action_rate"] = action_rate_l2(action, prev_action)
    new_timers = timers
    if w.feet_air_time:
        contacts = _need(state.contacts, "state.contacts", "feet_air_time")
        timers = _need(timers, "timers", "feet_air_time")
        foot_contact = contacts[:, cfg.foot_ids] > cfg.contact_threshold
        air_time_s, first_contact = update_air_time(timers.feet_air_time_s, foot_contact, cfg.dt_s)
        raw["feet_air_time"] = feet_air_time(timers.feet_air_time_s, first_contact, command,
                                             cfg.feet_air_time_threshold_s, cfg.feet_air_time_min_command)
        new_timers = RewardTimers(feet_air_time_s=air_time_s)
    if w.undesired_contacts:
        raw["undesired_contacts"] = undesired_contacts(
            _need(state.contacts, "state.contacts", "undesired_contacts"), cfg.undesired_contact_ids,
            cfg.contact_threshold)
    if w.flat_orientation:
        raw["flat_orientation"] = flat_orientation_l2(
            _need(state.projected_gravity_b, "state.projected_gravity_b", "flat_orientation"))
    if w.foot_clearance:
        raw["foot_clearance"] = foot_clearance(
            _need(foot_height_m, "foot_height_m", "foot_clearance"),
            _need(foot_speed_mps, "foot_speed_mps", "foot_clearance"),
            cfg.foot_clearance_target_m, cfg.foot_clearance_std, cfg.foot_clearance_tanh_mult)
    if w.joint_deviation:
        joint_pos = _need(state.joint_pos, "state.joint_pos", "joint_deviation")
        if joint_pos.shape[-1] != cfg.num_joints:
            raise TaskError(f"state.joint_pos has {joint_pos.shape[-1]} joints but `default_joint_pos` has "
                            f"{cfg.num_joints}; use the config preset of robot {cfg.robot!r}'s profile")
        q0 = torch.as_tensor(cfg.default_joint_pos, dtype=joint_pos.dtype, device=joint_pos.device)
        raw["joint_deviation"] = joint_deviation_l1(joint_pos, q0)

    scale = cfg.dt_s if cfg.scale_rewards_by_dt else 1.0
    terms = {name: getattr(w, name) * scale * value for name, value in raw.items()}
    total = torch.zeros(command.shape[0], dtype=command.dtype, device=command.device)
    for value in terms.values():
        total = total + value
    return total, terms, new_timers


__all__ = [
    "RewardTimers",
    "action_rate_l2",
    "ang_vel_xy_l2",
    "compute_rewards",
    "feet_air_time",
    "flat_orientation_l2",
    "foot_clearance",
    "joint_acc_l2",
    "joint_deviation_l1",
    "joint_torque_l2",
    "lin_vel_z_l2",
    "track_ang_vel_z_exp",
    "track_lin_vel_xy_exp",
    "undesired_contacts",
    "update_air_time",
]
