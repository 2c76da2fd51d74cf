"""The terms MOPO-PPO adds to an imagined reward: the uncertainty penalty, its reference level, the behaviour term.

MOPO subtracts ``lambda * u`` from every imagined reward. At lambda = 1 the authors' ``std-sum`` costs the walking
expert 0.015 of its 0.022 per step on our quadruped data and a poor policy more than it earns (-0.014 net), so
for a policy that does not yet walk a fall, which ends the episode at value 0, beats staying up. The relative
penalty ``lambda * r_max * max(0, u / u_ref - 1)`` charges nothing up to a reference level and, at lambda = 1,
charges a state twice as uncertain what perfect tracking earns (``r_max``). The level comes from the logged frames
(:func:`data_uncertainty`, teacher-forced) or from a reference policy such as BC's run in the same imagination
(``ImaginationEnv``). Measured (experiments/sessions-01-20/penalty_reference.py): the logged frames are *more* uncertain to the model
(1.13; open loop under the logged actions 1.21) than any closed-loop policy (expert 0.75, BC 0.76), because logged
states carry sensor noise and the mixed tier's falls, so ``data`` charges almost nothing; a BC reference does not.
"""

from __future__ import annotations

import torch

from rwmu_data.errors import ConfigError
from rwmu_models.model import WorldModel
from rwmu_rl.imagination.config import BEHAVIOUR_KERNEL_WIDTH_SQ


@torch.no_grad()
def data_uncertainty(model: WorldModel, histories, *, history: int, steps: int, samples: int = 512,
                     feed: str = "logged", generator: torch.Generator | None = None,
                     domain: int | None = None) -> dict[str, float]:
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
        domain: the domain a domain-conditioned model imagines (``WorldModel.domain_index``); None without one.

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
        u = model.teacher_forced(states, actions, domain)["epistemic"][:, m - 2:]  # predictions of frames M-1 .. M+steps-2
    elif feed == "open-loop":
        head = torch.randint(model.config.ensemble_size, (samples,), generator=generator, device=long.device)
        u = model.rollout(states[:, :m], actions[:, :m], actions[:, m:], head=head, domain=domain)["epistemic"]
    else:
        raise ConfigError(f"`feed` must be 'logged' or 'open-loop', got {feed!r}")
    u = u.flatten().float()
    return {"mean": float(u.mean()), "median": float(u.median()), "p90": float(u.quantile(0.9)),
            "windows": int(samples)}


def relative_penalty(u: torch.Tensor, u_data: float, r_max: float, form: str = "excess") -> torch.Tensor:
    """Per lambda, in units of ``r_max``. ``excess``: ``r_max * max(0, u / u_data - 1)``, zero up to the reference
    level and ``r_max`` at twice it. ``ratio``: ``r_max * u / u_data``, the raw penalty rescaled so that the
    reference level costs ``r_max``."""
    if form == "ratio":
        return r_max * u / u_data
    if form != "excess":
        raise ConfigError(f"`penalty_form` must be 'excess' or 'ratio', got {form!r}")
    return r_max * (u / u_data - 1.0).clamp(min=0.0)


def behaviour_term(deviation: torch.Tensor, weight: float, r_max: float, form: str = "penalty") -> torch.Tensor:
    """The behaviour term added to the reward for ``deviation``, the mean squared distance of the action from the
    behaviour policy's (num_envs,). ``penalty``: ``-weight * r_max * deviation``, unbounded below (from a random
    policy it can pay PPO to end the episode). ``kernel``: ``weight * r_max * exp(-deviation / w^2)``, a bonus in
    [0, weight * r_max] (``w^2 = BEHAVIOUR_KERNEL_WIDTH_SQ``), so an ended episode only loses future bonus."""
    if form == "penalty":
        return -weight * r_max * deviation
    if form != "kernel":
        raise ConfigError(f"`behaviour_form` must be 'penalty' or 'kernel', got {form!r}")
    return weight * r_max * torch.exp(-deviation / BEHAVIOUR_KERNEL_WIDTH_SQ)
