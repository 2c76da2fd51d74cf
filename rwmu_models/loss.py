"""The world model's training objective: an autoregressive forecast loss with bootstrap weights per head.

Loss per window and head b (RWM Eq. loss, RWM-U "average over ensemble members")::

    L_b = 1/N sum_k alpha^k L_o(o'^b_{t+k}, o_{t+k})          state, k = 1..N, own fed-back trajectory
        + w_p * mean_k L_p(p'^b_{t+k}, p_{t+k})                privileged: BCE (0/1 dims), MSE (others)
        + w_d * mean_k BCE_w(d'^b_{t+k}, done_{t+k})            termination, k = 1..N (positives weighted)
    L   = mean_b [ sum_i w_bi L_bi / sum_i w_bi ] + PETS log-std bound regularizer

with bootstrap weights w_bi ~ Poisson(1), drawn per head and window each step: the Poisson
bootstrap (Oza & Russell 2001; the large-batch limit of multinomial resampling counts), which
needs no gather, keeps every head on the same batch tensor, and costs one draw of (B, batch).
"""

from __future__ import annotations

from contextlib import nullcontext

import torch
from torch.nn import functional as F

from rwmu_models.config import TrainConfig
from rwmu_models.model import ACTION_KEY, DONE_KEY, PRIVILEGED_KEY, STATE_KEY, WorldModel


def autocast(config: TrainConfig):
    """The autocast context for the config's resolved precision."""
    if config.resolved_precision() == "bf16":
        return torch.autocast(torch.device(config.device).type, dtype=torch.bfloat16)
    return nullcontext()


def _weighted_mean(per_sample: torch.Tensor, weights: torch.Tensor | None) -> torch.Tensor:
    """(B, batch) losses -> scalar: bootstrap-weighted mean over windows per head, then mean over heads."""
    if weights is None:
        return per_sample.mean()
    return ((per_sample * weights).sum(dim=1) / weights.sum(dim=1).clamp_min(1.0)).mean()


def forecast_loss(model: WorldModel, batch: dict[str, torch.Tensor], config: TrainConfig, *,
                  weights: torch.Tensor | None = None, feedback: str | None = None,
                  generator: torch.Generator | None = None,
                  out: dict[str, torch.Tensor] | None = None) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """The training objective on a batch of windows (module docstring).

    Args:
        model: the world model.
        batch: ``WindowSampler.sample()`` output: state/action/privileged (batch, M + N, D), next.done (batch, M + N),
            and ``domain`` (batch,) for a model with ``config.domains``.
        config: loss, decay, weights, history M.
        weights: bootstrap weights (B, batch), or None for none.
        feedback: override of ``config.feedback`` ("mean" for deterministic validation).
        generator: noise for sample feedback.
        out: a precomputed ``model.forecast`` of this batch (then ``feedback`` and ``generator`` are unused).

    Returns:
        (loss, detached metrics): ``state``, ``privileged``, ``termination`` losses and ``mse`` (ensemble-mean
        forecast vs target, normalized units, mean over steps and dims).
    """
    m = config.history
    states, actions = batch[STATE_KEY], batch[ACTION_KEY]
    if out is None:
        out = model.forecast(states, actions, history=m, feedback=feedback or config.feedback, generator=generator,
                             domain=batch.get("domain"))
    target = model.normalize_state(states[:, m:])  # (b, N, S)
    n = target.shape[1]
    step_w = config.decay ** torch.arange(1, n + 1, device=target.device, dtype=target.dtype) / n  # alpha^k / N
    mean, log_std = out["mean"], out["log_std"]
    if config.loss == "nll":
        # -log N(y | mu, sigma) without the constant: (y - mu)^2 / (2 sigma^2) + log sigma
        elem = 0.5 * (target - mean).square() * torch.exp(-2.0 * log_std) + log_std
        if config.nll_beta > 0:  # beta-NLL: sg(sigma^(2 beta)) rebalances hard dimensions
            elem = elem * torch.exp(2.0 * config.nll_beta * log_std).detach()
    else:
        elem = (target - out["fed"]).square()  # MSE of what is fed back (a sample under feedback="sample")
    state_loss = _weighted_mean((elem.mean(dim=-1) * step_w).sum(dim=-1), weights)
    loss = state_loss
    metrics = {"state": state_loss.detach()}
    if model.config.privileged_dim and PRIVILEGED_KEY in batch:
        p_target = model.normalize_privileged(batch[PRIVILEGED_KEY][:, m:]).expand_as(out["privileged"])
        logits = out["privileged"]
        elem = torch.where(model.privileged_binary,
                           F.binary_cross_entropy_with_logits(logits, p_target, reduction="none"),
                           (logits - p_target).square())
        priv_loss = _weighted_mean(elem.mean(dim=(-1, -2)), weights)
        loss = loss + config.privileged_weight * priv_loss
        metrics["privileged"] = priv_loss.detach()
    d_target = batch[DONE_KEY][:, m:].to(out["termination"].dtype).expand_as(out["termination"])
    # Failures are rare (one frame per failed episode): weight the positives so the head fires on them.
    pos_weight = torch.tensor(config.termination_pos_weight, dtype=d_target.dtype, device=d_target.device)
    term = F.binary_cross_entropy_with_logits(out["termination"], d_target, reduction="none",
                                              pos_weight=pos_weight).mean(dim=-1)
    term_loss = _weighted_mean(term, weights)
    loss = loss + config.termination_weight * term_loss
    metrics["termination"] = term_loss.detach()
    if config.loss == "nll" and config.log_std_bound_weight > 0:
        loss = loss + config.log_std_bound_weight * (model.max_log_std.sum() - model.min_log_std.sum())
    metrics["mse"] = (mean.detach().mean(dim=0) - target).square().mean()
    metrics["loss"] = loss.detach()
    return loss, metrics


__all__ = ["autocast", "forecast_loss"]
