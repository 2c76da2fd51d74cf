"""Imagined policy episodes in the world model (``rwmu-viz imagine``): run them, then log them side by side.

Entity layout, one ``episode_i`` per imagined episode (robot i stands 1.5 i m along y), timeline ``step``::

    episode_i/{state/G,action,command,reward/<term>,reward/total,reward/uncertainty_penalty,
               uncertainty/{epistemic,aleatoric},robot/<geom>,robot/target}  info
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
import torch

from rwmu_data.profile import Profile
from rwmu_models.model import ACTION_KEY, STATE_KEY
from rwmu_viz.recording import EPISODE_SPACING_M, feature_groups, robots_over_tabs, send_series, series_view
from rwmu_viz.robots import log_target, poser_for, robot_inputs


@dataclass
class Imagined:
    """Imagined episodes, stacked over steps: arrays (T, E, ...) valid for steps < ``lengths[e]``."""

    state: np.ndarray
    """(T, E, S) predicted states after each step."""
    targets: np.ndarray
    """(T, E, A) joint position targets the policy chose (rad)."""
    command: np.ndarray
    """(T, E, C) the command each step tracked (velocity: 3; the arm's target pose: 7)."""
    terms: dict[str, np.ndarray]
    """Reward term -> (T, E) weighted values."""
    reward: np.ndarray
    """(T, E) total reward, penalty included."""
    penalty: np.ndarray
    """(T, E) uncertainty penalty (lambda * u [* dt])."""
    epistemic: np.ndarray
    """(T, E)."""
    aleatoric: np.ndarray
    """(T, E) predicted std, mean over dims, normalized units."""
    lengths: np.ndarray
    """(E,) steps of each episode."""
    failed: np.ndarray
    """(E,) bool: ended in a (predicted or task) failure rather than at the horizon."""


@torch.no_grad()
def imagine(env, policy, steps: int) -> Imagined:
    """Run ``policy`` in an :class:`~rwmu_rl.imagination.env.ImaginationEnv`; each env is one episode, kept
    until its first end (reset envs are not followed)."""
    e = env.num_envs
    rec: dict[str, list] = {k: [] for k in ("state", "targets", "command", "reward", "penalty", "epistemic",
                                            "aleatoric")}
    terms: dict[str, list] = {}
    lengths = np.full(e, steps)
    failed = np.zeros(e, dtype=bool)
    alive = np.ones(e, dtype=bool)
    obs = env.get_observations()
    std = env.model.state_std
    for t in range(steps):
        command = env.command.clone()
        action = policy(obs["policy"])
        targets = env.joint_targets(action.clamp(-10.0, 10.0))
        obs, reward, dones, _ = env.step(action)
        pred = env.last_prediction
        for key, value in (("state", pred["state"]), ("targets", targets), ("command", command),
                           ("reward", reward), ("penalty", env.last_penalty), ("epistemic", pred["epistemic"]),
                           ("aleatoric", (pred["aleatoric_std"] / std).mean(-1))):
            rec[key].append(value.cpu().numpy())
        for k, v in env.last_terms.items():
            terms.setdefault(k, []).append(v.cpu().numpy())
        ended = dones.cpu().numpy() & alive
        lengths[ended] = t + 1
        failed[ended] = env.last_terminated.cpu().numpy()[ended]
        alive &= ~ended
        if not alive.any():
            break
    stack = {k: np.stack(v) for k, v in rec.items()}
    return Imagined(**stack, terms={k: np.stack(v) for k, v in terms.items()}, lengths=lengths, failed=failed)


def log_imagined(rec: rr.RecordingStream, im: Imagined, profile: Profile, title: str) -> rrb.Blueprint:
    """Each imagined episode under ``episode_i/``: states, actions, command, reward terms, penalty, uncertainty.

    Returns:
        The default layout: the robots side by side (episode i at y = 1.5 i m) over one tab per episode.
    """
    fps = profile.fps
    state_groups = feature_groups(profile.features[STATE_KEY])
    action_names = list(profile.features[ACTION_KEY].names)
    cmd_names = list(profile.features["observation.command"].names) if "observation.command" in profile.features \
        else ["cmd_x", "cmd_y", "cmd_yaw"]
    poser = poser_for(profile)
    tabs, robots = [], []
    for e, n in enumerate(im.lengths):
        root, steps = f"episode_{e}", np.arange(n)

        def series(path, values, names, _root=root, _steps=steps, _n=n):
            send_series(rec, f"{_root}/{path}", _steps, values[:_n], fps, names=names, timeline="step")

        for g in state_groups:
            series(g.path, im.state[:, e, g.dims], list(g.names))
        series("action", im.targets[:, e], action_names)
        series("command", im.command[:, e, :len(cmd_names)], cmd_names)
        for k, v in im.terms.items():
            series(f"reward/{k}", v[:, e], [k])
        series("reward/total", im.reward[:, e], ["total (penalty included)"])
        series("reward/uncertainty_penalty", -im.penalty[:, e], ["-uncertainty penalty"])
        series("uncertainty/epistemic", im.epistemic[:, e], ["epistemic"])
        series("uncertainty/aleatoric", im.aleatoric[:, e], ["aleatoric (normalized std)"])
        views = [series_view(f"{root}/{g.path}", len(g.names), g.name) for g in state_groups]
        views += [series_view(f"{root}/action", len(action_names), "action"),
                  series_view(f"{root}/command", len(cmd_names), "command"),
                  series_view(f"{root}/reward", len(im.terms) + 2, "reward terms and -penalty (per step)")]
        # The penalty (~0.01 per step) is a reward term; u (~1-5) gets its own axis.
        views.append(rrb.TimeSeriesView(origin=f"{root}/uncertainty", name="uncertainty"))
        tabs.append(rrb.Grid(*views, name=f"episode {e} ({n} steps, {'failed' if im.failed[e] else 'time-out'})"))
        inputs = robot_inputs(profile, im.state[:n, e])
        if poser is not None and inputs is not None:
            poser.log(rec, f"{root}/robot", steps, fps, *inputs, offset=(0.0, EPISODE_SPACING_M * e, 0.0),
                      timeline="step")
            if inputs[1] is None:  # the arm: its target in 3D beside the imagined end-effector
                log_target(rec, f"{root}/robot/target", steps, fps, im.command[:n, e, :3])
            robots.append(f"{root}/robot/**")
    rec.log("info", rr.TextDocument(
        f"**{title}**: {len(im.lengths)} imagined episode(s), lengths {im.lengths.tolist()} steps; each follows "
        f"one env from its start history until it first ends.", media_type="text/markdown"), static=True)
    return robots_over_tabs(robots, tabs, "imagined robots")
