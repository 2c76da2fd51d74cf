"""A dataset episode in rerun (``rwmu-viz dataset``): every feature as time series, its sync report, the robot.

Entity layout (``G``: a feature group, see :mod:`rwmu_viz.recording`)::

    state/G  privileged/G  command/G  action/G   one line per dimension, named as the profile
    tracking/<measured>                           a velocity command over the measured velocity
    gait  gait_lanes                              one lane per binary contact channel, and the lanes' names
    done                                          next.done as 0/1
    sync  episode                                 text: the sync report, the episode's metadata
    robot/<geom>                                  the robot driven by the logged state
"""

from __future__ import annotations

import json

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from rwmu_data.dataset import Episode
from rwmu_data.profile import Profile
from rwmu_models.model import PRIVILEGED_KEY, STATE_KEY
from rwmu_viz.recording import FEATURE_ROOTS, feature_groups, send_series, series_view
from rwmu_viz.robots import poser_for, robot_inputs


def log_dataset(rec: rr.RecordingStream, episode: Episode, profile: Profile, title: str) -> rrb.Blueprint:
    """Every feature of one episode as time series grouped by segment, its sync report, and the robot in 3D.

    Returns:
        The default layout: the robot and the sync report on the left, one tab per feature on the right.
    """
    n, fps = len(episode), profile.fps
    steps = np.arange(n)
    tabs = []
    for key, feature in profile.features.items():
        if key not in episode.data:
            continue
        groups = feature_groups(feature)
        for g in groups:
            send_series(rec, g.path, steps, episode.data[key][:, g.dims], fps, names=list(g.names))
        tabs.append(rrb.Grid(*[series_view(g.path, len(g.names)) for g in groups], name=FEATURE_ROOTS.get(key, key)))
    send_series(rec, "done", steps, episode.data["next.done"].astype(np.float64), fps, names=["next.done"])
    front, lane_texts = _tracking_and_gait(rec, episode, profile, steps, fps)
    tabs = front + tabs
    rec.log("sync", rr.TextDocument(sync_markdown(episode.meta), media_type="text/markdown"), static=True)
    meta = {k: v for k, v in episode.meta.items() if k != "sync"}
    rec.log("episode", rr.TextDocument(f"**{title}**, {n} frames at {fps} Hz\n\n```json\n"
                                       f"{json.dumps(meta, indent=1, sort_keys=True)}\n```",
                                       media_type="text/markdown"), static=True)
    # One tab pane for the two texts: stacked, each got a fifth of the height and both were clipped.
    left = [rrb.Tabs(rrb.TextDocumentView(origin="episode", name="episode"),
                     rrb.TextDocumentView(origin="sync", name="sync"), *lane_texts)]
    poser, inputs = poser_for(profile), robot_inputs(profile, episode.data[STATE_KEY])
    if poser is not None and inputs is not None:
        poser.log(rec, "robot", steps, fps, *inputs)
        left.insert(0, rrb.Spatial3DView(origin="robot", name="robot"))
    return rrb.Blueprint(rrb.Horizontal(rrb.Vertical(*left, row_shares=[3, 2][:len(left)]),
                                        rrb.Tabs(*tabs), column_shares=[2, 3]),
                         rrb.TimePanel(state="expanded"), collapse_panels=True)


def _tracking_and_gait(rec: rr.RecordingStream, episode: Episode, profile: Profile, steps: np.ndarray,
                       fps: int) -> tuple[list, list]:
    """The two views a velocity-tracking user reads first: each commanded velocity over the measured one, and a gait
    diagram (one lane per binary contact channel, lane i at height i, 0.8 high while in contact). Returns those
    views and the text view naming the lanes (none without a gait diagram)."""
    views, texts = [], []
    names = {k: list(f.names) for k, f in profile.features.items()}
    state, command = episode.data.get(STATE_KEY), episode.data.get("observation.command")
    pairs = [("cmd_lin_vel_x_b", "base_lin_vel_x_b", "forward velocity (m/s)"),
             ("cmd_lin_vel_y_b", "base_lin_vel_y_b", "lateral velocity (m/s)"),
             ("cmd_ang_vel_z_b", "base_ang_vel_z_b", "yaw rate (rad/s)")]
    tracking = []
    for cmd, meas, label in pairs:
        if state is None or command is None or cmd not in names.get("observation.command", []) \
                or meas not in names.get(STATE_KEY, []):
            continue
        path = f"tracking/{meas}"
        both = np.stack([command[:, names["observation.command"].index(cmd)],
                         state[:, names[STATE_KEY].index(meas)]], 1)
        send_series(rec, path, steps, both, fps, names=["command", "measured"],
                    colors=[(255, 170, 0), (80, 170, 255)], widths=[2.0, 1.5])
        tracking.append(rrb.TimeSeriesView(origin=path, name=label))
    if tracking:
        views.append(rrb.Grid(*tracking, name="tracking"))
    priv = episode.data.get(PRIVILEGED_KEY)
    if priv is not None and PRIVILEGED_KEY in profile.features:
        binary = [i for i in range(priv.shape[1]) if np.isin(priv[:, i], (0.0, 1.0)).all()]
        if binary:
            lanes = np.stack([j + 0.8 * priv[:, i] for j, i in enumerate(binary)], 1)
            lane_names = [names[PRIVILEGED_KEY][i] for i in binary]
            send_series(rec, "gait", steps, lanes, fps, names=lane_names)
            # A legend of every lane would cover the lanes: hovering names a lane, the episode text lists them.
            rec.log("gait_lanes", rr.TextDocument("gait lanes, bottom (0) to top: " + ", ".join(
                f"{j} {n.removeprefix('contact.').removeprefix('contact_')}" for j, n in enumerate(lane_names))),
                static=True)
            views.append(rrb.TimeSeriesView(origin="gait", name="gait (high = touching)",
                                            plot_legend=rrb.PlotLegend(visible=False)))
            texts.append(rrb.TextDocumentView(origin="gait_lanes", name="gait lanes"))
    return views, texts


def sync_markdown(meta: dict) -> str:
    """The episode's sync report (match rate, staleness per stream) as a markdown table."""
    sync = meta.get("sync")
    if not sync:
        return "No sync report: this episode was not ingested from a log (mixed or generated data)."
    lines = [f"**match rate** {sync.get('match_rate', 'n/a')} of {sync.get('grid_frames', 'n/a')} grid frames",
             "", "| stream | p50 ms | p95 ms | max ms |", "|---|---|---|---|"]
    for stream, s in sorted(sync.get("staleness_ms", {}).items()):
        lines.append(f"| {stream} | {s.get('p50')} | {s.get('p95')} | {s.get('max')} |")
    return "\n".join(lines)
