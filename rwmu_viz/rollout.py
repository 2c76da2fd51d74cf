"""A world-model rollout against the logged episode (``rwmu-viz rollout``): truth, prediction, heads, uncertainty.

Entity layout (``G``: a feature group, ``D``: one of its dimensions, see :mod:`rwmu_viz.recording`)::

    rollout/G/D/{truth,prediction,heads,spread,aleatoric}
    uncertainty/{epistemic,aleatoric}  error  contacts/{truth,prediction}  termination  info
    robot/truth/<geom>  robot/predicted/<geom>    the predicted "ghost" stands 1 m to the left
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
import torch

from rwmu_data.dataset import Episode
from rwmu_data.profile import Profile
from rwmu_models.model import ACTION_KEY, PRIVILEGED_KEY, STATE_KEY, WorldModel
from rwmu_viz.recording import feature_groups, send_series
from rwmu_viz.robots import poser_for, robot_inputs

GHOST_OFFSET_M = (0.0, 1.0, 0.0)
"""Where the predicted robot stands relative to the true one (m, world frame)."""
GHOST_RGBA = (80, 160, 255, 110)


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

    if history < 1:
        raise ModelError(f"--history {history}: a rollout starts from at least one logged frame; give --history >= 1 "
                         "(default 32, the paper's M)")
    for key, dim in ((STATE_KEY, model.config.state_dim), (ACTION_KEY, model.config.action_dim)):
        found = episode.data[key].shape[1] if key in episode.data else None
        if found != dim:
            raise ModelError(f"the world model takes {key!r} of width {dim}, the dataset's is "
                             f"{found if found is not None else 'missing'}: it is another robot's; use a world model "
                             "trained on this robot's data")
    n = len(episode)
    horizon = min(horizon, n - start - history)
    if start < 0 or horizon < 1:
        raise ModelError(f"the episode has {n} frames: a rollout from frame {start} needs {history} history "
                         f"frames and at least one predicted frame; lower --start or --history")
    s = torch.from_numpy(np.ascontiguousarray(episode.data[STATE_KEY][start:start + history + horizon]))
    a = torch.from_numpy(np.ascontiguousarray(episode.data[ACTION_KEY][start:start + history + horizon]))
    domain = model.domain_index(episode.meta.get("domain")) if model.config.domains else None  # the episode's own
    out = model.rollout(s[None, :history], a[None, :history], a[None, history:history + horizon - 1], domain=domain)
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
            send_series(rec, f"{base}/truth", t_all, roll.truth[:, d], fps, names=["truth (log)"],
                        colors=[(235, 235, 235)], widths=[2.0])
            send_series(rec, f"{base}/prediction", t_pred, roll.prediction[:, d], fps, names=["prediction"],
                        colors=[(30, 120, 255)], widths=[2.0])
            send_series(rec, f"{base}/heads", t_pred, roll.heads[:, :, d].T, fps,
                        names=[f"head {i}" for i in range(b)], colors=head_colors, widths=thin)
            send_series(rec, f"{base}/spread", t_pred,
                        np.stack([spread_mean[:, d] - spread_std[:, d], spread_mean[:, d] + spread_std[:, d]], 1), fps,
                        names=["ensemble -1 std", "ensemble +1 std"], colors=[(255, 140, 0)] * 2, widths=[1.0] * 2)
            p, sd = roll.prediction[:, d], roll.aleatoric_std[:, d]
            send_series(rec, f"{base}/aleatoric", t_pred, np.stack([p - sd, p + sd], 1), fps,
                        names=["aleatoric -1 std", "aleatoric +1 std"], colors=[(200, 60, 200)] * 2, widths=[1.0] * 2)
            # 11 lines per plot: a legend would cover half of it; the info text says which colour is which.
            views.append(rrb.TimeSeriesView(origin=base, name=name, plot_legend=rrb.PlotLegend(visible=False)))
        tabs.append(rrb.Grid(*views, name=g.name))
    std = np.maximum(np.asarray(state_std, dtype=np.float64), 1e-12)
    err = np.abs(roll.prediction - roll.truth[m:]) / std
    group_names = [g.name for g in groups]
    send_series(rec, "error", t_pred, np.stack([err[:, g.dims].mean(1) for g in groups] + [err.mean(1)], 1), fps,
                names=[*group_names, "all"])
    send_series(rec, "uncertainty/epistemic", t_pred, roll.epistemic, fps, names=["epistemic"])
    alea = roll.aleatoric_std / std
    send_series(rec, "uncertainty/aleatoric", t_pred, np.stack([alea[:, g.dims].mean(1) for g in groups], 1), fps,
                names=group_names)
    send_series(rec, "termination", t_pred, roll.termination, fps, names=["p(failure)"])
    # Epistemic (~1e-3) and aleatoric (~1) uncertainty differ by orders of magnitude: one axis each.
    summary = [rrb.TimeSeriesView(origin="error", name="error (normalized |pred - truth|)"),
               rrb.TimeSeriesView(origin="uncertainty/epistemic", name="epistemic (head disagreement)"),
               rrb.TimeSeriesView(origin="uncertainty/aleatoric", name="aleatoric (normalized predicted std)")]
    if roll.privileged.shape[1]:
        names = list(profile.features[PRIVILEGED_KEY].names)
        send_series(rec, "contacts/prediction", t_pred, roll.privileged, fps, names=[f"{n} predicted" for n in names])
        if roll.truth_privileged is not None:
            send_series(rec, "contacts/truth", t_all, roll.truth_privileged, fps, names=names)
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
    poser = poser_for(profile)
    truth_in, pred_in = robot_inputs(profile, roll.truth), robot_inputs(profile, roll.prediction)
    if poser is not None and truth_in is not None:
        poser.log(rec, "robot/truth", t_all, fps, *truth_in)
        poser.log(rec, "robot/predicted", t_pred, fps, *pred_in, rgba=GHOST_RGBA, offset=GHOST_OFFSET_M)
        left.insert(0, rrb.Spatial3DView(origin="robot", name="robot"))
        shares = [2, 1.3, 3]
    return rrb.Blueprint(rrb.Horizontal(rrb.Vertical(*left, row_shares=shares), rrb.Tabs(*tabs),
                                        column_shares=[2, 3]),
                         rrb.TimePanel(state="expanded"), collapse_panels=True)
