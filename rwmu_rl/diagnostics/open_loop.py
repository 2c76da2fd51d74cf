"""Does a world model see the data's own falls coming, open loop? On the dataset's failed episodes.

For every failed episode that ends tilted (|g_xy| above ``tilt`` on its failure frame), the model is warmed up on
the ``history`` logged frames that end ``horizon`` steps before the failure, then rolled out open loop under the
logged actions to the failure frame (``WorldModel.rollout``: the ensemble mean, and each head on its own
trajectory). A model right one step ahead but flat open loop cannot make an imagined gait fall, so PPO never pays
for such a gait. Where the tilt is lost shows in the angular velocity: projected gravity follows the base's
rotation (dg/dt = -w x g in the body frame), so integrating the model's own predicted w tells whether its w carries
a fall's steady rotation.
"""

from __future__ import annotations

import numpy as np
import torch

from rwmu_rl.errors import PolicyError

GRAVITY = slice(6, 9)
"""Projected gravity's columns in the legged robots' state (``observation.state``: lin vel, ang vel, gravity)."""
ANG_VEL = slice(3, 6)


def failed_windows(frames, history: int, horizon: int, episodes: int, tilt: float) -> tuple[torch.Tensor, ...]:
    """States and actions (n, history + horizon, .) of the first ``episodes`` failed episodes that end tilted,
    each window ending on its failure frame.

    Raises:
        PolicyError: the dataset has no such episode.
    """
    cols = frames.columns
    state, action, done = (np.asarray(cols[k]) for k in ("observation.state", "action", "next.done"))
    n = history + horizon
    starts = np.array([hi - n for lo, hi in frames.episode_bounds() if hi - lo >= n and done[hi - 1]
                       and np.linalg.norm(state[hi - 1, 6:8]) > tilt][:episodes], dtype=np.int64)
    if not len(starts):
        raise PolicyError(f"the dataset has no failed episode of {n} frames that ends tilted (|g_xy| > {tilt:g}); "
                          "the open-loop check needs logged falls (a random or medium tier has them)")
    rows = starts[:, None] + np.arange(n)
    return torch.tensor(state[rows], dtype=torch.float32), torch.tensor(action[rows], dtype=torch.float32)


def _tilt(x: torch.Tensor) -> torch.Tensor:
    return x[..., 6:8].norm(dim=-1)


def integrated_tilt(g0: torch.Tensor, w: torch.Tensor, dt: float) -> torch.Tensor:
    """|g_xy| (n, T) of gravity ``g0`` (n, 3) turned step by step by the angular velocities ``w`` (n, T, 3)."""
    g, out = g0, []
    for t in range(w.shape[1]):  # a recurrence: each step turns the last one's gravity
        g = g - dt * torch.cross(w[:, t], g, dim=-1)
        g = g / g.norm(dim=-1, keepdim=True)
        out.append(g)
    return torch.stack(out, 1)[..., :2].norm(dim=-1)


@torch.no_grad()
def open_loop_report(model, frames, *, dt: float, history: int = 32, horizon: int = 40, episodes: int = 256,
                     tilt: float = 0.3) -> dict:
    """The tilt the model predicts on the way to the data's falls, against the true one.

    Returns:
        ``episodes``; per step after the history (``steps``, 1..horizon): the true tilt, the ensemble mean's, the
        most tilted head's and the tilt of gravity integrated from the model's own angular velocity; the
        termination head's mean probability on the failure frame; and ``tilt_ratio``, the mean's tilt over the
        true one on the failure frame (1: the fall is seen as deep as it is).
    """
    s, a = failed_windows(frames, history, horizon, episodes, tilt)
    m, h = history, horizon
    out = model.eval().rollout(s[:, :m], a[:, :m], a[:, m:m + h - 1])
    true = _tilt(s[:, m:m + h]).mean(0)
    mean = _tilt(out["state"]).mean(0)
    heads = _tilt(out["head_states"]).amax(0).mean(0)
    w_pred = torch.cat([s[:, m - 1:m, ANG_VEL], out["state"][:, :-1, ANG_VEL]], 1)  # w each step starts on
    from_w = integrated_tilt(s[:, m - 1, GRAVITY], w_pred, dt).mean(0)
    return {"episodes": len(s), "steps": list(range(1, h + 1)), "true_tilt": true.tolist(),
            "predicted_tilt": mean.tolist(), "most_tilted_head": heads.tolist(), "tilt_from_predicted_w": from_w.tolist(),
            "termination_at_fall": float(out["termination"][:, -1].mean()),
            "tilt_ratio": float(mean[-1] / true[-1].clamp(min=1e-6))}


__all__ = ["failed_windows", "integrated_tilt", "open_loop_report"]
