"""How an imagined env follows the ensemble: which heads it steps (``head_mode``) and what it feeds back.

A predictor steps the world model for every env at once and returns the prediction the env shows; it owns the
head-mode's share of a reset (where the encoded history goes, which head an env follows). Its recurrent state stays
in the env's tensors (``hidden``, ``head``, ``head_state``), as the env's public attributes show it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import torch

if TYPE_CHECKING:
    from rwmu_rl.imagination.env import ImaginationEnv

Prediction = tuple[dict[str, torch.Tensor], torch.Tensor, torch.Tensor]
"""(the model's output, next raw states (num_envs, state_dim), contact probabilities (num_envs, P))."""
Feedback = Callable[["ImaginationEnv", torch.Tensor, torch.Tensor], torch.Tensor]


def mean_feedback(env: ImaginationEnv, mean: torch.Tensor, std: torch.Tensor) -> torch.Tensor:
    """The head's mean is the next state (the paper's)."""
    return mean


def sample_feedback(env: ImaginationEnv, mean: torch.Tensor, std: torch.Tensor) -> torch.Tensor:
    """A draw from the head's predicted Gaussian, as a model trained with ``--feedback sample`` is fed."""
    return mean + std * torch.randn(mean.shape, generator=env._gen, device=env.device)


FEEDBACKS: dict[str, Feedback] = {"mean": mean_feedback, "sample": sample_feedback}


class SharedTrajectory:
    """Every head is read from one GRU trajectory per env; the env follows one drawn head, or their mean."""

    def __init__(self, feedback: Feedback, follow_one: bool):
        self.feedback, self.follow_one = feedback, follow_one

    def init_hidden(self, env: ImaginationEnv) -> torch.Tensor:
        """GRU states. Shape: (gru_layers, num_envs, gru_hidden)."""
        return env.model.init_hidden(env.num_envs)

    def __call__(self, env: ImaginationEnv, targets: torch.Tensor) -> Prediction:
        pred, env.hidden = env.model.step(env.state, targets, env.hidden, env.head if self.follow_one else None,
                                          env.domain)
        return pred, self.feedback(env, pred["state"], pred["aleatoric_std"]), pred["privileged"]

    def reset(self, env: ImaginationEnv, ids: torch.Tensor, warm: torch.Tensor, last: torch.Tensor) -> None:
        """Start ``ids`` from GRU states ``warm`` (gru_layers, k, gru_hidden)."""
        env.hidden[:, ids] = warm

    def draw_heads(self, env: ImaginationEnv, ids: torch.Tensor) -> None:
        """A fresh head for each env in ``ids`` (none to draw for the ensemble mean)."""
        if self.follow_one:
            env.head[ids] = torch.randint(env.ensemble_size, (len(ids),), generator=env._gen, device=env.device)


class HeadTrajectories(SharedTrajectory):
    """Every head runs its own trajectory under the env's actions (``WorldModel.step_heads``); the env shows the
    one it follows, and u is the spread of the B trajectories."""

    def __init__(self, feedback: Feedback):
        super().__init__(feedback, follow_one=True)

    def init_hidden(self, env: ImaginationEnv) -> torch.Tensor:
        """Head-major GRU states. Shape: (gru_layers, B * num_envs, gru_hidden)."""
        return env.model.init_hidden(env.ensemble_size * env.num_envs)

    def __call__(self, env: ImaginationEnv, targets: torch.Tensor) -> Prediction:
        pred, env.hidden = env.model.step_heads(env.head_state, targets, env.hidden, env.domain)
        heads = self.feedback(env, pred["head_states"], pred["aleatoric_std"])
        ok = torch.isfinite(heads).all(dim=-1, keepdim=True)  # a diverged head stays put; a followed one ends
        env.head_state = torch.where(ok, env.scorer.project(heads, env.head_state), env.head_state)
        rows = torch.arange(env.num_envs, device=env.device)
        pick = {k: pred[k][env.head, rows] for k in ("head_states", "aleatoric_std", "privileged", "termination")}
        pred = {"state": pick.pop("head_states"), "head_states": pred["head_states"], "epistemic": pred["epistemic"],
                "head_privileged": pred["privileged"], "head_termination": pred["termination"], **pick}
        return pred, heads[env.head, rows], pred["privileged"]

    def reset(self, env: ImaginationEnv, ids: torch.Tensor, warm: torch.Tensor, last: torch.Tensor) -> None:
        """Every head's trajectory of ``ids`` starts from the same encoded history and last frame (k, state_dim)."""
        layers, _, width = env.hidden.shape
        env.hidden.view(layers, env.ensemble_size, env.num_envs, width)[:, :, ids] = warm[:, None]
        env.head_state[:, ids] = last


def make_predictor(head_mode: str, feedback: str) -> SharedTrajectory:
    """The predictor of ``head_mode`` with ``feedback``'s next state."""
    fb = FEEDBACKS[feedback]
    if head_mode == "head_trajectories":
        return HeadTrajectories(fb)
    return SharedTrajectory(fb, follow_one=head_mode == "random_per_env")


class PenaltyModelPrice:
    """u from a second ensemble (``penalty_model``) that follows the imagined trajectory teacher-forced: its heads'
    one-step disagreement on the very (state, action) the dynamics model stepped."""

    def __call__(self, env: ImaginationEnv, pred: dict[str, torch.Tensor], targets: torch.Tensor
                 ) -> dict[str, torch.Tensor]:
        priced, env.penalty_hidden = env.penalty_model.step(env.state, targets, env.penalty_hidden,
                                                            domain=env.penalty_domain)
        return pred | {"epistemic": priced["epistemic"], "dynamics_epistemic": pred["epistemic"]}

    def reset(self, env: ImaginationEnv, ids: torch.Tensor, states: torch.Tensor, targets: torch.Tensor,
              cold: bool) -> None:
        """Encode the same start histories (k, M, ...) into its own GRU state (cold: none)."""
        env.penalty_hidden[:, ids] = env.penalty_model.init_hidden(len(ids)) if cold else \
            env.penalty_model.warmup(states[:, :-1], targets[:, :-1], domain=env.penalty_domain)


__all__ = ["FEEDBACKS", "HeadTrajectories", "PenaltyModelPrice", "Prediction", "SharedTrajectory", "make_predictor",
           "mean_feedback", "sample_feedback"]
