"""The uncertainty penalty's data level: how uncertain the world model is when it imagines the data's own actions.

MOPO subtracts ``lambda * u`` from every imagined reward. Its scale decides whether lambda = 1 means anything:
on our quadruped data the authors' ``std-sum`` costs about as much per step as a walking expert earns, so every
imagined step is worth <= 0 and a fall, which ends the episode at value 0, is the best a policy can do. The
data-relative penalty ``lambda * r_max * max(0, u / u_data - 1)`` charges nothing for the uncertainty the model
has on the data itself, and at lambda = 1 charges a state twice as uncertain as the data what perfect tracking
earns (``r_max``). ``u_data`` is the model's uncertainty predicting the logged frames from the logged frames
before them (teacher forcing), over windows of one imagination iteration from the same dataset starts.
Open-loop rollouts of the logged actions are not the data's level: those actions ignore the imagined state, the
rollout drifts, and it is about twice as uncertain as a closed-loop expert (measured, bench/penalty_reference.py).
"""

from __future__ import annotations

import torch

from rwmu_data.errors import ConfigError
from rwmu_models.model import WorldModel


@torch.no_grad()
def data_uncertainty(model: WorldModel, histories, *, history: int, steps: int, samples: int = 512,
                     feed: str = "logged", generator: torch.Generator | None = None) -> dict[str, float]:
    """Epistemic uncertainty (``model.config.uncertainty``) of the world model on the data's own frames.

    Args:
        model: the world model.
        histories: ``StartHistories`` of the dataset (raw states and actions, valid M-frame starts, sorted).
        history: M, the frames before the first prediction.
        steps: predicted steps per window (one imagination iteration: the restart period).
        samples: windows, each from a random start whose M + steps frames lie in one failure-free episode.
        feed: ``logged``: every prediction from the logged frames before it (teacher forcing: the data's own
            states, the level of a policy that behaves like the data); ``open-loop``: the model's own predictions
            fed back under the logged actions, which drift since they ignore the imagined state.

    Returns:
        ``mean``, ``median`` and ``p90`` of u over all predicted steps, and ``windows`` used.

    Raises:
        ValueError: no window of M + steps frames fits in the data.
    """
    starts, m = histories.starts, history
    long = starts[:-(steps - 1) or None] if steps > 1 else starts
    if steps > 1:
        long = long[starts[steps - 1:] == long + steps - 1]  # the next steps - 1 starts are consecutive rows
    if not len(long):
        raise ConfigError(f"no window of {m} + {steps} failure-free frames in the data; lower `steps`")
    pick = long[torch.randint(len(long), (samples,), generator=generator, device=long.device)]
    rows = pick[:, None] + torch.arange(m + steps - 1, device=long.device)
    states, actions = histories.state[rows], histories.action[rows]
    if feed == "logged":
        u = model.teacher_forced(states, actions)["epistemic"][:, m - 2:]  # predictions of frames M-1 .. M+steps-2
    elif feed == "open-loop":
        head = torch.randint(model.config.ensemble_size, (samples,), generator=generator, device=long.device)
        u = model.rollout(states[:, :m], actions[:, :m], actions[:, m:], head=head)["epistemic"]
    else:
        raise ConfigError(f"`feed` must be 'logged' or 'open-loop', got {feed!r}")
    u = u.flatten().float()
    return {"mean": float(u.mean()), "median": float(u.median()), "p90": float(u.quantile(0.9)),
            "windows": int(samples)}


def relative_penalty(u: torch.Tensor, u_data: float, r_max: float) -> torch.Tensor:
    """``r_max * max(0, u / u_data - 1)``: zero at the data's uncertainty, ``r_max`` at twice it (per lambda)."""
    return r_max * (u / u_data - 1.0).clamp(min=0.0)
