"""A deliberately naive forecast, head by head, for tests (numerical equality) and benchmarks (speed).

It loops over heads in Python and reruns the whole GRU over the window for each head, as the
authors' code does (without their hidden-state leak: each head starts from a zero state). Its
outputs must equal :meth:`WorldModel.forecast` with ``feedback="mean"``; only the cost differs.
"""

from __future__ import annotations

import torch
from torch.nn import functional as F

from rwmu_models.model import WorldModel


def head_forward(model: WorldModel, features: torch.Tensor, head: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Head ``head`` alone on features (n, H), with its weight slices and plain ``F.linear``.

    Returns:
        (delta, log_std), each (n, state_dim).
    """
    x = features
    for layer in model.heads:
        x = F.relu(F.linear(x, layer.weight[head].T, layer.bias[head, 0]))
    delta, raw = F.linear(x, model.head_out.weight[head].T, model.head_out.bias[head, 0]).float().chunk(2, dim=-1)
    log_std = model.max_log_std - F.softplus(model.max_log_std - raw)
    log_std = model.min_log_std + F.softplus(log_std - model.min_log_std)
    return delta, log_std


def naive_forecast(model: WorldModel, states: torch.Tensor, actions: torch.Tensor, *,
                   history: int) -> dict[str, torch.Tensor]:
    """:meth:`WorldModel.forecast` (mean feedback) computed one head at a time, rerunning the GRU per head.

    Same arguments and outputs as :meth:`WorldModel.forecast` (without ``fed``).
    """
    if model.aux_gru is not None:
        raise ValueError("naive_forecast covers the shared-trunk model only, not config.aux_trunk")
    m, n = history, states.shape[1] - history
    state_n, action_n = model.normalize_state(states), model.normalize_action(actions)
    per_head = {"mean": [], "log_std": [], "privileged": [], "termination": []}
    for b in range(model.config.ensemble_size):
        out, hidden = model.gru(torch.cat([state_n[:, :m], action_n[:, :m]], dim=-1))
        features, last = out[:, -1], state_n[:, m - 1]
        means, log_stds, privs, terms = [], [], [], []
        for k in range(n):
            delta, log_std = head_forward(model, features, b)
            mean = last + delta
            p_logit, t_logit = model._aux(features)
            means.append(mean)
            log_stds.append(log_std)
            privs.append(p_logit)
            terms.append(t_logit)
            out, hidden = model.gru(torch.cat([mean, action_n[:, m + k]], dim=-1)[:, None], hidden)
            features, last = out[:, 0], mean
        for key, seq in (("mean", means), ("log_std", log_stds), ("privileged", privs), ("termination", terms)):
            per_head[key].append(torch.stack(seq, dim=1))
    return {k: torch.stack(v, dim=0) for k, v in per_head.items()}
