"""Rerun recordings for ``rwmu-viz`` and ``rwmu-eval policy --rrd``: a dataset episode, a world-model rollout,
imagined policy episodes, a policy's episodes on the true (MuJoCo) dynamics.

The only module of rwmu that imports rerun; the ``rwmu-viz`` commands import it when they run. Time series
go out with ``send_columns`` (whole arrays, one call per entity); only the robot's forward kinematics loops
over frames. Entity layout (``G``: a feature group, one per profile segment, e.g. ``joint_pos``; ``D``: a
dimension's profile name, e.g. ``joint_pos.LF_HAA``)::

    dataset      state/G  privileged/G  command/G  action/G   one line per dimension, named as the profile
                 done                                          next.done as 0/1
                 sync  episode                                 text: the sync report, the episode's metadata
                 robot/<geom>                                  the robot driven by the logged state
    rollout      rollout/G/D/{truth,prediction,heads,spread,aleatoric}
                 uncertainty/{epistemic,aleatoric}  error  contacts/{truth,prediction}  termination  info
                 robot/truth/<geom>  robot/predicted/<geom>    the predicted "ghost" stands 1 m to the left
    imagine      episode_i/{state/G,action,command,reward/<term>,reward/total,penalty,
                 uncertainty/{epistemic,aleatoric},robot/<geom>}  info   robot i stands 1.5 i m along y
    eval policy  episode_i/{tracking/{forward,lateral}_velocity,tracking/yaw_rate (command, measured),
                 reward/<term>,reward/total,robot/<geom>}  info   MuJoCo's base pose; robot i starts 1.5 i m along y

Timelines: ``frame`` (frame index in the episode; ``step`` for imagination) and ``time`` (seconds). Each
``log_*`` function returns the command's default layout (a blueprint) for ``RecordingStream.send_blueprint``.

The robot in 3D: the dataset holds joint positions and projected gravity but no base pose, so the base is
drawn at the model's standing height with zero yaw and the roll and pitch that reproduce the logged gravity
(:func:`base_quat_from_gravity`); the limbs follow the logged joint angles through MuJoCo's forward kinematics
of the profile's model (:data:`ROBOT_MODELS`). Feet may dip into or float above the floor: the base height is not
logged. The arm's base is fixed to the world, so its state needs (and has) no gravity.
"""

from __future__ import annotations

import json
import os
import uuid
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
import rerun as rr
import rerun.blueprint as rrb
import torch

from rwmu_data.dataset import Episode
from rwmu_data.profile import Feature, Profile
from rwmu_models.model import ACTION_KEY, PRIVILEGED_KEY, STATE_KEY, WorldModel
from rwmu_rl.robots.arm import ArmModel
from rwmu_rl.robots.humanoid import HumanoidModel
from rwmu_rl.robots.quadruped import QuadrupedModel
from rwmu_rl.tasks.state import split_features

FEATURE_ROOTS = {STATE_KEY: "state", PRIVILEGED_KEY: "privileged", "observation.command": "command",
                 ACTION_KEY: "action"}
GHOST_OFFSET_M = (0.0, 1.0, 0.0)
"""Where the predicted robot stands relative to the true one (m, world frame)."""
EPISODE_SPACING_M = 1.5
"""Distance between imagined robots (m, along y)."""
GHOST_RGBA = (80, 160, 255, 110)
ROBOT_MODELS = {"anymal_d": QuadrupedModel, "unitree_g1": HumanoidModel, "franka_reach": ArmModel}
"""Profile name -> the robot model whose ``compile()`` gives the MuJoCo model drawn in 3D."""


# ----------------------------------------------------------------------------------------------- recordings
def open_recording(app: str, *, save: Path | None = None, port: int = 9876) -> tuple[rr.RecordingStream, str | None]:
    """A new recording, streaming to ``save`` (headless) or to a gRPC server bound to 127.0.0.1.

    Returns:
        (recording, viewer URL; None when saving).
    """
    rec = rr.RecordingStream(f"rwmu_{app}", recording_id=uuid.uuid4())
    if save is not None:
        Path(save).parent.mkdir(parents=True, exist_ok=True)
        rec.save(save)
        return rec, None
    _check_port_free(port)
    sink = rr.GrpcServerSink(bind_ip="127.0.0.1", port=port)
    rec.set_sinks(sink)
    return rec, sink.uri


def _check_port_free(port: int) -> None:
    """Fail now, not after "serving on ..." with a server that never bound (rerun does not say)."""
    import socket

    from rwmu_data.errors import RwmuError

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError as e:
            raise RwmuError(f"port {port} on 127.0.0.1 is in use ({e.strerror}); pass --port with a free one, or "
                            "--save FILE.rrd") from None


def _indexes(steps: np.ndarray, fps: float, timeline: str = "frame") -> list[rr.TimeColumn]:
    steps = np.asarray(steps, dtype=np.int64)
    return [rr.TimeColumn(timeline, sequence=steps), rr.TimeColumn("time", duration=steps / fps)]


def _series(rec: rr.RecordingStream, path: str, steps: np.ndarray, values: np.ndarray, fps: float,
            names: Sequence[str] | None = None, colors=None, widths=None, timeline: str = "frame") -> None:
    """Send (T,) or (T, K) values as K named lines of one entity, in one ``send_columns`` call."""
    values = np.asarray(values, dtype=np.float64)
    values = values[:, None] if values.ndim == 1 else values
    style = {k: v for k, v in (("names", names), ("colors", colors), ("widths", widths)) if v is not None}
    if style:
        rec.log(path, rr.SeriesLines(**style), static=True)
    rec.send_columns(path, indexes=_indexes(steps, fps, timeline), columns=rr.Scalars.columns(scalars=values))


# ----------------------------------------------------------------------------------------------- features
@dataclass(frozen=True)
class Group:
    """A run of a feature's dimensions shown together: one profile segment."""

    key: str
    """Feature key, e.g. ``observation.state``."""
    name: str
    """Entity-friendly label, e.g. ``joint_pos``."""
    dims: slice
    names: tuple[str, ...]

    @property
    def path(self) -> str:
        return f"{FEATURE_ROOTS.get(self.key, self.key)}/{self.name}"


def feature_groups(feature: Feature) -> list[Group]:
    """One :class:`Group` per segment, labelled by its dimensions' common name prefix (else ``stream.field``)."""
    groups, seen, start = [], set(), 0
    for seg in feature.segments:
        label = os.path.commonprefix(list(seg.names)).rstrip("._") if seg.dim > 1 else seg.names[0]
        if not label or label in seen:
            label = f"{seg.stream}.{seg.field}"
        seen.add(label)
        groups.append(Group(feature.key, label, slice(start, start + seg.dim), seg.names))
        start += seg.dim
    return groups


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


# ----------------------------------------------------------------------------------------------- robot
def base_quat_from_gravity(gravity_b: np.ndarray) -> np.ndarray:
    """Base orientation (w, x, y, z) with zero yaw whose projected gravity is ``gravity_b`` (..., 3).

    With R = Ry(pitch) Rx(roll), R^T (0, 0, -1) = (sin p, -sin r cos p, -cos r cos p).
    """
    g = np.asarray(gravity_b, dtype=np.float64)
    g = g / np.maximum(np.linalg.norm(g, axis=-1, keepdims=True), 1e-9)
    pitch = np.arcsin(np.clip(g[..., 0], -1.0, 1.0))
    roll = np.arctan2(-g[..., 1], -g[..., 2])
    cp, sp, cr, sr = np.cos(pitch / 2), np.sin(pitch / 2), np.cos(roll / 2), np.sin(roll / 2)
    return np.stack([cp * cr, cp * sr, sp * cr, -sp * sr], axis=-1)


class RobotPoser:
    """Poses of a robot's geoms from joint positions (and, for a floating base, projected gravity) by MuJoCo
    kinematics. Works from the compiled robot's data: ``default_qpos`` and ``qpos_adr``, plus ``root_qpos_adr``
    when the base is free (the legged robots; the arm has none, its base is fixed to the world)."""

    def __init__(self, profile: str = "anymal_d"):
        self.robot = ROBOT_MODELS[profile](profile=profile).compile()
        m = self.robot.model
        self.root = getattr(self.robot, "root_qpos_adr", None)
        self.data = mujoco.MjData(m)
        self.geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] != 0]  # not the world's (floor)
        # Entity names: the geom's own, else its body's and its id (most of the humanoid's geoms are unnamed).
        self.names = [m.geom(g).name or f"{m.body(m.geom_bodyid[g]).name}_geom_{g}" for g in self.geoms]

    def poses(self, joint_pos: np.ndarray, gravity_b: np.ndarray | None = None, base_pos: np.ndarray | None = None,
              base_quat: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Geom positions (T, G, 3) and quaternions (T, G, 4) as x, y, z, w, world frame.

        ``base_pos`` (T, 3) and ``base_quat`` (T, 4, w x y z) place a free base where a simulator had it; without
        them it stands at the model's standing height with the roll and pitch of ``gravity_b`` (T, 3), level when
        that is None too. A fixed base ignores all three."""
        r, m, d = self.robot, self.robot.model, self.data
        if base_quat is None and gravity_b is not None:
            base_quat = base_quat_from_gravity(gravity_b)
        pos = np.zeros((len(joint_pos), len(self.geoms), 3))
        quat = np.zeros((len(joint_pos), len(self.geoms), 4))
        q = np.zeros(4)
        for t in range(len(joint_pos)):
            d.qpos[:] = r.default_qpos
            if self.root is not None and base_quat is not None:
                d.qpos[self.root + 3:self.root + 7] = base_quat[t]
            if self.root is not None and base_pos is not None:
                d.qpos[self.root:self.root + 3] = base_pos[t]
            d.qpos[r.qpos_adr] = joint_pos[t]
            mujoco.mj_kinematics(m, d)
            for i, g in enumerate(self.geoms):
                pos[t, i] = d.geom_xpos[g]
                mujoco.mju_mat2Quat(q, d.geom_xmat[g])
                quat[t, i] = (q[1], q[2], q[3], q[0])
        return pos, quat

    def log(self, rec: rr.RecordingStream, root: str, steps: np.ndarray, fps: float, joint_pos: np.ndarray,
            gravity_b: np.ndarray | None, *, rgba: Sequence[int] | None = None, offset: Sequence[float] | None = None,
            timeline: str = "frame", base_pos: np.ndarray | None = None,
            base_quat: np.ndarray | None = None) -> None:
        """Log every geom as a static primitive under ``root/<geom>`` and its pose over time."""
        m = self.robot.model
        if offset is not None:
            rec.log(root, rr.Transform3D(translation=offset), static=True)
        pos, quat = self.poses(joint_pos, gravity_b, base_pos, base_quat)
        for i, (g, name) in enumerate(zip(self.geoms, self.names, strict=True)):
            path = f"{root}/{name}"
            color = rgba if rgba is not None else tuple(int(255 * c) for c in m.geom_rgba[g])
            size = m.geom_size[g]
            kind = m.geom_type[g]
            if kind == mujoco.mjtGeom.mjGEOM_BOX:
                shape = rr.Boxes3D(half_sizes=[size], colors=[color], fill_mode="solid")
            elif kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
                shape = rr.Capsules3D(lengths=[2 * size[1]], radii=[size[0]], translations=[[0, 0, -size[1]]],
                                      colors=[color])
            elif kind == mujoco.mjtGeom.mjGEOM_CYLINDER:  # both centred on the origin along z
                shape = rr.Cylinders3D(lengths=[2 * size[1]], radii=[size[0]], colors=[color], fill_mode="solid")
            elif kind == mujoco.mjtGeom.mjGEOM_SPHERE:
                shape = rr.Ellipsoids3D(half_sizes=[[size[0]] * 3], colors=[color], fill_mode="solid")
            else:
                shape = rr.Points3D([[0, 0, 0]], radii=[0.03], colors=[color])
            rec.log(path, shape, static=True)
            rec.send_columns(path, indexes=_indexes(steps, fps, timeline),
                             columns=rr.Transform3D.columns(translation=pos[:, i], quaternion=quat[:, i]))


def _robot_inputs(profile: Profile, state: np.ndarray) -> tuple[np.ndarray, np.ndarray | None] | None:
    """(joint positions, projected gravity or None) of raw states (T, S), or None without one position per
    profile joint. The arm's state has no gravity: its base is fixed."""
    rs = split_features(profile, {STATE_KEY: state})
    if rs.joint_pos is None or rs.joint_pos.shape[-1] != len(profile.joints):
        return None
    gravity = None if rs.projected_gravity_b is None else np.asarray(rs.projected_gravity_b)
    return np.asarray(rs.joint_pos), gravity


def _poser(profile: Profile) -> RobotPoser | None:
    return RobotPoser(profile.name) if profile.name in ROBOT_MODELS else None


# ----------------------------------------------------------------------------------------------- dataset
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
            _series(rec, g.path, steps, episode.data[key][:, g.dims], fps, names=list(g.names))
        tabs.append(rrb.Grid(*[_series_view(g.path, len(g.names)) for g in groups], name=FEATURE_ROOTS.get(key, key)))
    _series(rec, "done", steps, episode.data["next.done"].astype(np.float64), fps, names=["next.done"])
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
    poser, inputs = _poser(profile), _robot_inputs(profile, episode.data[STATE_KEY])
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
        _series(rec, path, steps, both, fps, names=["command", "measured"], colors=[(255, 170, 0), (80, 170, 255)],
                widths=[2.0, 1.5])
        tracking.append(rrb.TimeSeriesView(origin=path, name=label))
    if tracking:
        views.append(rrb.Grid(*tracking, name="tracking"))
    priv = episode.data.get(PRIVILEGED_KEY)
    if priv is not None and PRIVILEGED_KEY in profile.features:
        binary = [i for i in range(priv.shape[1]) if np.isin(priv[:, i], (0.0, 1.0)).all()]
        if binary:
            lanes = np.stack([j + 0.8 * priv[:, i] for j, i in enumerate(binary)], 1)
            lane_names = [names[PRIVILEGED_KEY][i] for i in binary]
            _series(rec, "gait", steps, lanes, fps, names=lane_names)
            # A legend of every lane would cover the lanes: hovering names a lane, the episode text lists them.
            rec.log("gait_lanes", rr.TextDocument("gait lanes, bottom (0) to top: " + ", ".join(
                f"{j} {n.removeprefix('contact.').removeprefix('contact_')}" for j, n in enumerate(lane_names))),
                static=True)
            views.append(rrb.TimeSeriesView(origin="gait", name="gait (high = touching)",
                                            plot_legend=rrb.PlotLegend(visible=False)))
            texts.append(rrb.TextDocumentView(origin="gait_lanes", name="gait lanes"))
    return views, texts


def _series_view(path: str, series: int, name: str | None = None, legend_max: int = 6, **kw) -> rrb.TimeSeriesView:
    """A time-series view whose legend is hidden when it would list more than ``legend_max`` series (12 joint
    names covered half the plot); hovering still names each line."""
    name = name or path
    if series <= legend_max:
        return rrb.TimeSeriesView(origin=path, name=name, **kw)
    return rrb.TimeSeriesView(origin=path, name=f"{name} ({series}, hover for names)",
                              plot_legend=rrb.PlotLegend(visible=False), **kw)


# ----------------------------------------------------------------------------------------------- rollout
@dataclass
class Rollout:
    """A world-model rollout against the logged episode. Raw units unless said otherwise."""

    truth: np.ndarray
    """(M + H, S) logged states from the start frame."""
    prediction: np.ndarray
    """(H, S) predicted states of frames M..M+H-1 (the ensemble mean fed back)."""
    heads: np.ndarray
    """(B, H, S) every head's mean."""
    aleatoric_std: np.ndarray
    """(H, S) predicted std."""
    epistemic: np.ndarray
    """(H,) the model's epistemic uncertainty."""
    privileged: np.ndarray
    """(H, P) predicted contact probabilities."""
    termination: np.ndarray
    """(H,) predicted failure probability."""
    truth_privileged: np.ndarray | None
    """(M + H, P) logged contacts, or None."""
    start: int
    history: int


def rollout_episode(model: WorldModel, episode: Episode, *, start: int, history: int, horizon: int) -> Rollout:
    """Roll ``model`` out from ``history`` logged frames at ``start`` under the logged actions, ``horizon`` steps."""
    from rwmu_models.errors import ModelError

    n = len(episode)
    horizon = min(horizon, n - start - history)
    if start < 0 or horizon < 1:
        raise ModelError(f"the episode has {n} frames: a rollout from frame {start} needs {history} history "
                         f"frames and at least one predicted frame; lower --start or --history")
    s = torch.from_numpy(np.ascontiguousarray(episode.data[STATE_KEY][start:start + history + horizon]))
    a = torch.from_numpy(np.ascontiguousarray(episode.data[ACTION_KEY][start:start + history + horizon]))
    out = model.rollout(s[None, :history], a[None, :history], a[None, history:history + horizon - 1])
    return Rollout(truth=s.numpy(), prediction=out["state"][0].numpy(), heads=out["head_states"][:, 0].numpy(),
                   aleatoric_std=out["aleatoric_std"][0].numpy(), epistemic=out["epistemic"][0].numpy(),
                   privileged=out["privileged"][0].numpy(), termination=out["termination"][0].numpy(),
                   truth_privileged=episode.data[PRIVILEGED_KEY][start:start + history + horizon]
                   if PRIVILEGED_KEY in episode.data else None, start=start, history=history)


def log_rollout(rec: rr.RecordingStream, roll: Rollout, profile: Profile, state_std: np.ndarray,
                title: str) -> rrb.Blueprint:
    """Truth vs prediction per state dimension with the ensemble's spread, uncertainty, error and two robots.

    Per dimension D of group G, under ``rollout/G/D``: ``truth`` (history and forecast frames), ``prediction``
    (the fed-back ensemble mean), ``heads`` (one line per head), ``spread`` (ensemble mean -/+ one std of
    the head means) and ``aleatoric`` (prediction -/+ the predicted std). ``error`` and ``uncertainty/aleatoric``
    are per group in normalized units (divided by the model's state std); ``uncertainty/epistemic`` is the
    model's own scalar. ``frame`` counts frames of the episode.
    """
    fps, m = profile.fps, roll.history
    t_all = roll.start + np.arange(len(roll.truth))
    t_pred = t_all[m:]
    b = len(roll.heads)
    spread_mean, spread_std = roll.heads.mean(axis=0), roll.heads.std(axis=0)
    groups = feature_groups(profile.features[STATE_KEY])
    thin = [0.5] * b
    head_colors = [(150, 150, 150, 160)] * b
    tabs = []
    for g in groups:
        views = []
        for d, name in zip(range(g.dims.start, g.dims.stop), g.names, strict=True):
            base = f"rollout/{g.name}/{name}"
            _series(rec, f"{base}/truth", t_all, roll.truth[:, d], fps, names=["truth (log)"], colors=[(235, 235, 235)],
                    widths=[2.0])
            _series(rec, f"{base}/prediction", t_pred, roll.prediction[:, d], fps, names=["prediction"],
                    colors=[(30, 120, 255)], widths=[2.0])
            _series(rec, f"{base}/heads", t_pred, roll.heads[:, :, d].T, fps,
                    names=[f"head {i}" for i in range(b)], colors=head_colors, widths=thin)
            _series(rec, f"{base}/spread", t_pred,
                    np.stack([spread_mean[:, d] - spread_std[:, d], spread_mean[:, d] + spread_std[:, d]], 1), fps,
                    names=["ensemble -1 std", "ensemble +1 std"], colors=[(255, 140, 0)] * 2, widths=[1.0] * 2)
            p, sd = roll.prediction[:, d], roll.aleatoric_std[:, d]
            _series(rec, f"{base}/aleatoric", t_pred, np.stack([p - sd, p + sd], 1), fps,
                    names=["aleatoric -1 std", "aleatoric +1 std"], colors=[(200, 60, 200)] * 2, widths=[1.0] * 2)
            # 11 lines per plot: a legend would cover half of it; the info text says which colour is which.
            views.append(rrb.TimeSeriesView(origin=base, name=name, plot_legend=rrb.PlotLegend(visible=False)))
        tabs.append(rrb.Grid(*views, name=g.name))
    std = np.maximum(np.asarray(state_std, dtype=np.float64), 1e-12)
    err = np.abs(roll.prediction - roll.truth[m:]) / std
    group_names = [g.name for g in groups]
    _series(rec, "error", t_pred, np.stack([err[:, g.dims].mean(1) for g in groups] + [err.mean(1)], 1), fps,
            names=[*group_names, "all"])
    _series(rec, "uncertainty/epistemic", t_pred, roll.epistemic, fps, names=["epistemic"])
    alea = roll.aleatoric_std / std
    _series(rec, "uncertainty/aleatoric", t_pred, np.stack([alea[:, g.dims].mean(1) for g in groups], 1), fps,
            names=group_names)
    _series(rec, "termination", t_pred, roll.termination, fps, names=["p(failure)"])
    # Epistemic (~1e-3) and aleatoric (~1) uncertainty differ by orders of magnitude: one axis each.
    summary = [rrb.TimeSeriesView(origin="error", name="error (normalized |pred - truth|)"),
               rrb.TimeSeriesView(origin="uncertainty/epistemic", name="epistemic (head disagreement)"),
               rrb.TimeSeriesView(origin="uncertainty/aleatoric", name="aleatoric (normalized predicted std)")]
    if roll.privileged.shape[1]:
        names = list(profile.features[PRIVILEGED_KEY].names)
        _series(rec, "contacts/prediction", t_pred, roll.privileged, fps, names=[f"{n} predicted" for n in names])
        if roll.truth_privileged is not None:
            _series(rec, "contacts/truth", t_all, roll.truth_privileged, fps, names=names)
        summary.append(rrb.TimeSeriesView(origin="contacts", name="contacts"))
    rec.log("info", rr.TextDocument(
        f"**{title}**: {m} logged history frames from frame {roll.start}, then {len(t_pred)} frames predicted "
        f"from the model's own outputs under the logged actions; {b} head(s).\n\nWhite: the log (truth); blue: the "
        f"prediction; grey: each head's mean; orange: ensemble mean -/+ 1 std of the heads; purple: prediction "
        f"-/+ the predicted (aleatoric) std. "
        f"The blue robot is the prediction, the grey one the log (base at standing height, zero yaw).",
        media_type="text/markdown"), static=True)
    # Error and epistemic side by side in front (the paper's claim: one follows the other); six stacked panes
    # squeezed the robot to ~100 px.
    left = [rrb.TextDocumentView(origin="info", name="info"),
            rrb.Tabs(rrb.Vertical(*summary[:2], name="error and epistemic"), *summary[2:])]
    shares = [1, 3]
    poser = _poser(profile)
    truth_in, pred_in = _robot_inputs(profile, roll.truth), _robot_inputs(profile, roll.prediction)
    if poser is not None and truth_in is not None:
        poser.log(rec, "robot/truth", t_all, fps, *truth_in)
        poser.log(rec, "robot/predicted", t_pred, fps, *pred_in, rgba=GHOST_RGBA, offset=GHOST_OFFSET_M)
        left.insert(0, rrb.Spatial3DView(origin="robot", name="robot"))
        shares = [2, 1.3, 3]
    return rrb.Blueprint(rrb.Horizontal(rrb.Vertical(*left, row_shares=shares), rrb.Tabs(*tabs),
                                        column_shares=[2, 3]),
                         rrb.TimePanel(state="expanded"), collapse_panels=True)


# ----------------------------------------------------------------------------------------------- imagination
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
    poser = _poser(profile)
    tabs, robots = [], []
    for e, n in enumerate(im.lengths):
        root, steps = f"episode_{e}", np.arange(n)

        def series(path, values, names, _root=root, _steps=steps, _n=n):
            _series(rec, f"{_root}/{path}", _steps, values[:_n], fps, names=names, timeline="step")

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
        views = [_series_view(f"{root}/{g.path}", len(g.names), g.name) for g in state_groups]
        views += [_series_view(f"{root}/action", len(action_names), "action"),
                  _series_view(f"{root}/command", len(cmd_names), "command"),
                  _series_view(f"{root}/reward", len(im.terms) + 2, "reward terms and -penalty (per step)")]
        # The penalty (~0.01 per step) is a reward term; u (~1-5) gets its own axis.
        views.append(rrb.TimeSeriesView(origin=f"{root}/uncertainty", name="uncertainty"))
        tabs.append(rrb.Grid(*views, name=f"episode {e} ({n} steps, {'failed' if im.failed[e] else 'time-out'})"))
        inputs = _robot_inputs(profile, im.state[:n, e])
        if poser is not None and inputs is not None:
            poser.log(rec, f"{root}/robot", steps, fps, *inputs, offset=(0.0, EPISODE_SPACING_M * e, 0.0),
                      timeline="step")
            if inputs[1] is None:  # the arm: its target in 3D beside the imagined end-effector
                log_target(rec, f"{root}/robot/target", steps, fps, im.command[:n, e, :3])
            robots.append(f"{root}/robot/**")
    rec.log("info", rr.TextDocument(
        f"**{title}**: {len(im.lengths)} imagined episode(s), lengths {im.lengths.tolist()} steps; each follows "
        f"one env from its start history until it first ends.", media_type="text/markdown"), static=True)
    return _robots_over_tabs(robots, tabs, "imagined robots")


def _robots_over_tabs(robots: list[str], tabs: list, name: str) -> rrb.Blueprint:
    """The episodes' layout: the robots in 3D (if any) beside the info pane, over one tab per episode."""
    top = [rrb.TextDocumentView(origin="info", name="info")]
    if robots:
        top.insert(0, rrb.Spatial3DView(origin="/", contents=robots, name=name))
    return rrb.Blueprint(rrb.Vertical(rrb.Horizontal(*top, column_shares=[3, 1][:len(top)]), rrb.Tabs(*tabs),
                                      row_shares=[2, 3]),
                         rrb.TimePanel(state="expanded"), collapse_panels=True)


# ----------------------------------------------------------------------------------------------- true episodes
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
    fps, poser = profile.fps, _poser(profile)
    reach = "ee_pos" in rows
    tracking = REACH_TRACKING if reach else VELOCITY_TRACKING
    tabs, robots = [], []
    for e, n in enumerate(lengths):
        root, steps = f"episode_{e}", np.arange(n)
        names = ["target", "end-effector"] if reach else ["command", "measured"]
        for label, c, key, d in tracking:
            values = np.stack([rows["command"][:n, e, c], rows[key][:n, e, d]], axis=1)
            _series(rec, f"{root}/tracking/{_slug(label)}", steps, values, fps, names=names,
                    colors=[(255, 160, 40), (80, 170, 255)], timeline="step")
        for name, v in terms.items():
            _series(rec, f"{root}/reward/{name}", steps, v[:n, e], fps, names=[name], timeline="step")
        _series(rec, f"{root}/reward/total", steps, rows["reward"][:n, e], fps, names=["total"], timeline="step")
        views = [rrb.TimeSeriesView(origin=f"{root}/tracking/{_slug(label)}", name=label) for label, *_ in tracking]
        views.append(_series_view(f"{root}/reward", len(terms) + 1, "reward terms (per step)"))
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
    return _robots_over_tabs(robots, tabs, "robots (true dynamics)")


def log_target(rec: rr.RecordingStream, path: str, steps: np.ndarray, fps: float, target_pos: np.ndarray,
               timeline: str = "step") -> None:
    """The arm's commanded end-effector position (T, 3) as an orange point that moves with each new target."""
    rec.log(path, rr.Points3D([[0.0, 0.0, 0.0]], radii=[0.02], colors=[(255, 160, 40)]), static=True)
    rec.send_columns(path, indexes=_indexes(steps, fps, timeline), columns=rr.Transform3D.columns(
        translation=np.asarray(target_pos, dtype=np.float32)))


def _slug(label: str) -> str:
    """An entity name from a view name: 'forward velocity (m/s)' -> 'forward_velocity'."""
    return label.split(" (")[0].replace(" ", "_").replace("-", "_")


__all__ = ["Group", "Imagined", "RobotPoser", "Rollout", "TrueEpisodeRecorder", "base_quat_from_gravity",
           "feature_groups", "imagine", "log_dataset", "log_imagined", "log_rollout", "log_target", "log_true_episodes",
           "open_recording", "rollout_episode", "sync_markdown"]
