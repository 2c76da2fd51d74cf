"""A policy's episodes on the true (MuJoCo) dynamics (``rwmu-eval policy --rrd``): record them, then log them.

Entity layout, one ``episode_i`` per recorded episode (robot i starts 1.5 i m along y), timeline ``step``::

    episode_i/{tracking/{forward,lateral}_velocity,tracking/yaw_rate (command, measured)
               | tracking/end_effector_{x,y,z} (target, end-effector),
               reward/<term>,reward/total,robot/<geom>,robot/target}  info
"""

from __future__ import annotations

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
import torch

from rwmu_data.profile import Profile
from rwmu_viz.recording import EPISODE_SPACING_M, robots_over_tabs, send_series, series_view
from rwmu_viz.robots import log_target, poser_for


class TrueEpisodeRecorder:
    """The first ``episodes`` envs of a MuJoCo evaluation (``evaluate_policy``'s observer), each to its first end.

    Per step: the joint positions the robot reached, the command, every reward term, and what its task tracks: a
    legged robot's base pose, gravity and base velocities, the arm's end-effector position. An env's pose is read
    after its step; on the step a legged robot ends, the simulator has already reset it, so that frame repeats the
    base pose before it (its joints and gravity are the fallen ones). The arm's episodes all end at the time-out.
    """

    def __init__(self, episodes: int = 4):
        self.k = episodes
        self.rows: dict[str, list[np.ndarray]] = {}
        self.terms: dict[str, list[np.ndarray]] = {}
        self.failed = np.zeros(episodes, dtype=bool)

    def __call__(self, env, command: torch.Tensor, reward: torch.Tensor, alive: torch.Tensor) -> None:
        k, s = self.k, env.last_state
        fields = {"joint_pos": s.joint_pos[:k], "command": command[:k], "reward": reward[:k], "alive": alive[:k]}
        if hasattr(s, "ee_pos_w"):  # the arm: a fixed base, no failures
            fields["ee_pos"] = s.ee_pos_w[:k]
        else:
            ended = (env.last_terminated | env.last_truncated)[:k].numpy()
            pos, quat = env.robot.base_pos_w[:k].numpy().copy(), env.robot.base_quat_w[:k].numpy().copy()
            if self.rows:
                pos[ended], quat[ended] = self.rows["base_pos"][-1][ended], self.rows["base_quat"][-1][ended]
            fields |= {"base_pos": pos, "base_quat": quat, "gravity": s.projected_gravity_b[:k],
                       "lin_vel_b": s.base_lin_vel_b[:k], "ang_vel_b": s.base_ang_vel_b[:k]}
            self.failed |= np.asarray(alive[:k]) & env.last_terminated[:k].numpy()
        for key, value in fields.items():
            self.rows.setdefault(key, []).append(np.asarray(value))
        for name, value in env.last_terms.items():
            self.terms.setdefault(name, []).append(np.asarray(value[:k]))

    def arrays(self) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], np.ndarray]:
        """(fields (T, k, ...), reward terms (T, k), steps each episode ran (k,))."""
        rows = {key: np.stack(v) for key, v in self.rows.items()}
        lengths = rows["alive"].sum(axis=0).astype(int)
        return rows, {key: np.stack(v) for key, v in self.terms.items()}, lengths


VELOCITY_TRACKING = (("forward velocity (m/s)", 0, "lin_vel_b", 0), ("lateral velocity (m/s)", 1, "lin_vel_b", 1),
                     ("yaw rate (rad/s)", 2, "ang_vel_b", 2))
"""(view name, command column, measured field, its column): what a velocity task tracks."""
REACH_TRACKING = (("end-effector x (m)", 0, "ee_pos", 0), ("end-effector y (m)", 1, "ee_pos", 1),
                  ("end-effector z (m)", 2, "ee_pos", 2))
"""The same for the reach task: the target position over the end-effector's (world frame)."""


def log_true_episodes(rec: rr.RecordingStream, recorder: TrueEpisodeRecorder, profile: Profile,
                      title: str) -> rrb.Blueprint:
    """The recorded episodes under ``episode_i/``: the robot in 3D (a legged robot at its true base pose), the
    command over what the robot reached (base velocity, or the arm's end-effector position and its target as a
    point in 3D), every reward term; robot i stands 1.5 i m along y. Returns the default layout."""
    rows, terms, lengths = recorder.arrays()
    fps, poser = profile.fps, poser_for(profile)
    reach = "ee_pos" in rows
    tracking = REACH_TRACKING if reach else VELOCITY_TRACKING
    tabs, robots = [], []
    for e, n in enumerate(lengths):
        root, steps = f"episode_{e}", np.arange(n)
        names = ["target", "end-effector"] if reach else ["command", "measured"]
        for label, c, key, d in tracking:
            values = np.stack([rows["command"][:n, e, c], rows[key][:n, e, d]], axis=1)
            send_series(rec, f"{root}/tracking/{_slug(label)}", steps, values, fps, names=names,
                        colors=[(255, 160, 40), (80, 170, 255)], timeline="step")
        for name, v in terms.items():
            send_series(rec, f"{root}/reward/{name}", steps, v[:n, e], fps, names=[name], timeline="step")
        send_series(rec, f"{root}/reward/total", steps, rows["reward"][:n, e], fps, names=["total"], timeline="step")
        views = [rrb.TimeSeriesView(origin=f"{root}/tracking/{_slug(label)}", name=label) for label, *_ in tracking]
        views.append(series_view(f"{root}/reward", len(terms) + 1, "reward terms (per step)"))
        end = "fell" if recorder.failed[e] else "time-out"
        tabs.append(rrb.Grid(*views, name=f"episode {e} ({n / fps:.1f} s, {end})"))
        if poser is not None:
            legged = {key: rows[key][:n, e] for key in ("gravity", "base_pos", "base_quat") if key in rows}
            poser.log(rec, f"{root}/robot", steps, fps, rows["joint_pos"][:n, e], legged.get("gravity"),
                      offset=(0.0, EPISODE_SPACING_M * e, 0.0), timeline="step", base_pos=legged.get("base_pos"),
                      base_quat=legged.get("base_quat"))
            if reach:
                log_target(rec, f"{root}/robot/target", steps, fps, rows["command"][:n, e, :3])
            robots.append(f"{root}/robot/**")
    summary = ", ".join(f"{n / fps:.1f} s ({'fell' if f else 'time-out'})" for n, f in zip(lengths, recorder.failed))
    rec.log("info", rr.TextDocument(f"**{title}**\n\nrecorded episodes: {summary}", media_type="text/markdown"),
            static=True)
    return robots_over_tabs(robots, tabs, "robots (true dynamics)")


def _slug(label: str) -> str:
    """An entity name from a view name: 'forward velocity (m/s)' -> 'forward_velocity'."""
    return label.split(" (")[0].replace(" ", "_").replace("-", "_")
