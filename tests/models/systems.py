"""Known systems as in-memory ``Frames``, for world-model tests."""

from __future__ import annotations

import numpy as np

from rwmu_data.dataset import Frames

DT = 0.1
STIFFNESS = 1.0
DAMPING = 0.2


def oscillator_step(x: np.ndarray, v: np.ndarray, u: np.ndarray,
                    stiffness: float = STIFFNESS) -> tuple[np.ndarray, np.ndarray]:
    """Semi-implicit Euler of x'' = -k x - c x' + u."""
    v = v + DT * (-stiffness * x - DAMPING * v + u)
    return x + DT * v, v


def oscillator_frames(num_episodes: int = 12, length: int = 120, seed: int = 0, amplitude: float = 1.0,
                      stiffness: float = STIFFNESS) -> Frames:
    """A damped linear oscillator driven by random actions.

    State (x, v); action u ~ U[-1, 1] held for 5 steps; privileged: contact = x > 0 (0/1);
    ``next.done`` False everywhere. Columns as ``read_frames`` returns them.
    """
    rng = np.random.default_rng(seed)
    states, actions, privs, eps, idx = [], [], [], [], []
    for e in range(num_episodes):
        x, v = rng.uniform(-amplitude, amplitude, 2)
        u_hold = np.repeat(rng.uniform(-1, 1, length // 5 + 1), 5)[:length] * amplitude
        for t in range(length):
            states.append((x, v))
            actions.append((u_hold[t],))
            privs.append((float(x > 0),))
            eps.append(e)
            idx.append(t)
            x, v = oscillator_step(np.float64(x), np.float64(v), np.float64(u_hold[t]), stiffness)
    columns = {
        "observation.state": np.asarray(states, dtype=np.float32),
        "action": np.asarray(actions, dtype=np.float32),
        "observation.privileged": np.asarray(privs, dtype=np.float32),
        "next.done": np.zeros(len(eps), dtype=bool),
        "episode_index": np.asarray(eps, dtype=np.int64),
        "frame_index": np.asarray(idx, dtype=np.int64),
    }
    return Frames(columns=columns, episodes=[{"episode_index": e, "length": length} for e in range(num_episodes)])
