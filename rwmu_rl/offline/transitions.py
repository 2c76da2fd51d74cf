"""Logged dataset frames -> (s, a, r, s', terminated, truncated) transitions of a task (velocity or reach).

Frame t of an episode holds the state s_t, the command c_t and the joint targets a_t commanded at t
(which drive s_t to s_{t+1}). For every consecutive pair (t, t+1) inside one episode:

* obs_t      = policy_observation(s_t, c_t, last action a_{t-1})   (a_{-1} = 0, as after an env reset)
* action_t   = (a_t - task default_joint_pos) / action_scale       (raw policy units)
* reward_t   = compute_rewards(s_{t+1}, prev s_t, c_t, a_t, a_{t-1}, air-time timers before the step)
* next_obs_t = policy_observation(s_{t+1}, c_{t+1}, a_t)
* terminated_t = next.done of frame t+1; truncated_t = the pair ends the episode and is not terminated
  (time-out or end of the log), so it bootstraps from the true next state.

This mirrors ``VelocityEnv.step``; for the arm (a ``ReachTaskConfig``) obs_t = (s_t, c_t, a_{t-1}) and the reward is
the reach terms of s_{t+1}, as ``ReachEnv.step``. No pair crosses an episode boundary, so an episode of n frames gives
n - 1 transitions. Every reward term is computed once over all pairs; only the feet air-time timers need
a scan over time, done with one Python loop over the step index, vectorised over episodes.
"""

from __future__ import annotations

import numpy as np
import torch

from rwmu_data.dataset import DONE_KEY, Frames
from rwmu_data.profile import Profile
from rwmu_rl.tasks.reach.config import ReachTaskConfig
from rwmu_rl.tasks.reach.rewards import ReachState
from rwmu_rl.tasks.reach.rewards import compute_rewards as reach_rewards
from rwmu_rl.tasks.state import RobotState, feet_kinematics, split_features
from rwmu_rl.tasks.velocity.config import TaskError, VelocityTaskConfig
from rwmu_rl.tasks.velocity.observations import policy_observation
from rwmu_rl.tasks.velocity.rewards import RewardTimers, compute_rewards, update_air_time

ACTION_SCALE = 0.5
"""Joint targets = default pose + ACTION_SCALE * raw action (``VelocityEnvConfig.action_scale``)."""


def _state(profile: Profile, frames: Frames, rows: np.ndarray) -> RobotState:
    feats = {k: torch.as_tensor(frames.columns[k][rows]) for k in profile.features if k in frames.columns}
    return split_features(profile, feats)


def dataset_transitions(frames: Frames, profile: Profile, task_cfg: VelocityTaskConfig | ReachTaskConfig,
                        action_scale: float = ACTION_SCALE) -> dict[str, torch.Tensor]:
    """Every in-episode consecutive frame pair of ``frames`` as a transition scored by the task's rewards.

    Returns:
        {"obs": (T, obs_dim), "action": (T, J) raw policy units, "reward": (T,), "next_obs": (T, obs_dim),
        "terminated": (T,) bool, "truncated": (T,) bool}, float32 tensors except the masks; T = sum(n_ep - 1).

    Raises:
        TaskError: the frames lack the command or action column.
    """
    for key in ("observation.command", "action", "observation.state"):
        if key not in frames.columns:
            raise TaskError(f"dataset has no {key!r} column; offline transitions need it")
    bounds = frames.episode_bounds()
    lengths = bounds[:, 1] - bounds[:, 0] if len(bounds) else np.zeros(0, dtype=np.int64)
    # Row of frame t of each pair, and the step index k = t - episode start.
    cur = np.concatenate([np.arange(lo, hi - 1) for lo, hi in bounds] or [np.zeros(0, np.int64)]).astype(np.int64)
    step = np.concatenate([np.arange(hi - 1 - lo) for lo, hi in bounds] or [np.zeros(0, np.int64)]).astype(np.int64)
    nxt = cur + 1
    is_last = np.zeros(len(cur), dtype=bool)
    if len(cur):
        ends = np.cumsum(np.maximum(lengths - 1, 0))
        is_last[ends[lengths > 1] - 1] = True

    q0 = torch.tensor(task_cfg.default_joint_pos, dtype=torch.float32)
    raw = (torch.as_tensor(frames.columns["action"]) - q0) / action_scale  # (N, J)
    prev_raw = torch.where(torch.as_tensor(step > 0)[:, None], raw[np.maximum(cur - 1, 0)],
                           torch.zeros(len(cur), raw.shape[1]))
    command = torch.as_tensor(frames.columns["observation.command"])
    done = torch.as_tensor(frames.columns[DONE_KEY][nxt])
    if isinstance(task_cfg, ReachTaskConfig):
        state = torch.as_tensor(frames.columns["observation.state"])
        reward, _ = reach_rewards(task_cfg, ReachState.split(state[nxt]), command[cur], raw[cur], prev_raw)
        return {"obs": torch.cat([state[cur], command[cur], prev_raw], dim=-1), "action": raw[cur],
                "reward": reward.float(), "next_obs": torch.cat([state[nxt], command[nxt], raw[cur]], dim=-1),
                "terminated": done.clone(), "truncated": torch.as_tensor(is_last) & ~done}
    s, s_next = _state(profile, frames, cur), _state(profile, frames, nxt)

    timers = None
    if task_cfg.weights.feet_air_time:
        timers = RewardTimers(feet_air_time_s=_air_time_before(task_cfg, s_next.contacts, lengths))
    privileged = frames.columns.get("observation.privileged")
    feet = feet_kinematics(profile, torch.as_tensor(privileged[nxt]) if privileged is not None else None)
    reward, _, _ = compute_rewards(task_cfg, s_next, s, command[cur], raw[cur], prev_raw, timers, **feet)
    return {"obs": policy_observation(task_cfg, s, command[cur], prev_raw),
            "action": raw[cur],
            "reward": reward.float(),
            "next_obs": policy_observation(task_cfg, s_next, command[nxt], raw[cur]),
            "terminated": done.clone(),
            "truncated": torch.as_tensor(is_last) & ~done}


def _air_time_before(cfg: VelocityTaskConfig, contacts: torch.Tensor | None, lengths: np.ndarray) -> torch.Tensor:
    """Feet air-time timers before each pair's step (zeros at an episode start). Shape: (T, num_feet).

    One loop over the step index k; at each k every episode still running advances together.
    """
    if contacts is None:
        raise TaskError("reward term `feet_air_time` has a non-zero weight but the dataset has no contacts")
    num_episodes = len(lengths)
    foot = contacts[:, cfg.foot_ids] > cfg.contact_threshold  # contact after each pair's step, (T, F)
    out = torch.zeros(foot.shape)
    pair_start = np.concatenate([[0], np.cumsum(np.maximum(lengths - 1, 0))[:-1]]).astype(np.int64) \
        if num_episodes else np.zeros(0, np.int64)
    n_pairs = np.maximum(lengths - 1, 0)
    timer = torch.zeros(num_episodes, foot.shape[1])
    for k in range(int(n_pairs.max()) if num_episodes else 0):
        live = np.flatnonzero(n_pairs > k)
        rows = pair_start[live] + k
        out[rows] = timer[live]
        timer[live] = update_air_time(timer[live], foot[rows], cfg.dt_s)[0]
    return out


__all__ = ["ACTION_SCALE", "dataset_transitions"]
