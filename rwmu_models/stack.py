"""A deep ensemble: world models trained apart, stepped together as one model with all their heads.

The B heads of one RWM-U share its GRU, so they agree wherever the trunk is wrong in the same way for all of
them; the ninth session measured one model's heads parting 1.16-1.20x on states where a second model, trained apart,
parted 1.25-1.27x. A stack of K models (different data draws, seeds or losses) offers K x B heads whose spread
includes the trunks' disagreement (Lakshminarayanan et al. 2017; MOPO's and MOReL's ensembles are of whole models).
Three quadruped models see the from-scratch gaits fall where one did not (docs/results/quadruped.md, tenth session).

:class:`ModelStack` has the imagination interface of :class:`~rwmu_models.model.WorldModel` (``init_hidden``,
``warmup``, ``step``, ``step_heads``, ``epistemic``, the first member's normalization), so ``ImaginationEnv`` runs
it unchanged. Head ``k * B + b`` is member k's head b. The GRU states of the members lie side by side along the
last axis, (gru_layers, batch, sum of hidden_width); in ``step_heads`` each trajectory row carries all members'
slices and uses its own member's. Every member steps every env, so a step costs K models' steps. Epistemic
uncertainty is measured on the head means normalized with the first member's statistics (one common unit).
"""

from __future__ import annotations

from dataclasses import replace

import torch
from torch import nn

from rwmu_models.errors import ModelError
from rwmu_models.model import WorldModel, head_spread


class ModelStack(nn.Module):
    """K world models over one robot layout, seen as one model with the K x B heads of all of them."""

    def __init__(self, members: list[WorldModel]):
        super().__init__()
        if len(members) < 2:
            raise ModelError("a model stack needs at least two world models")
        first = members[0].config
        for i, m in enumerate(members[1:], start=1):
            c = m.config
            mine = (c.state_dim, c.action_dim, c.privileged_dim, c.gru_layers, c.domains)
            theirs = (first.state_dim, first.action_dim, first.privileged_dim, first.gru_layers, first.domains)
            if mine != theirs:
                raise ModelError(f"stacked world model {i} has (state, action, privileged, GRU layers) widths and "
                                 f"domains {mine}, the first has {theirs}; stack models trained on one robot's layout "
                                 "with the same --domain-input")
        self.members = nn.ModuleList(members)
        self.config = replace(first, ensemble_size=sum(m.config.ensemble_size for m in members))
        """The first member's config with ``ensemble_size`` = all heads; its ``uncertainty`` defines ``epistemic``."""
        self._widths = [m.hidden_width for m in members]
        self._sizes = [m.config.ensemble_size for m in members]

    # ------------------------------------------------------------------ the first member's normalization
    @property
    def state_mean(self) -> torch.Tensor:
        return self.members[0].state_mean

    @property
    def state_std(self) -> torch.Tensor:
        return self.members[0].state_std

    def normalize_state(self, x: torch.Tensor) -> torch.Tensor:
        return self.members[0].normalize_state(x)

    def denormalize_state(self, x: torch.Tensor) -> torch.Tensor:
        return self.members[0].denormalize_state(x)

    def epistemic(self, head_means_n: torch.Tensor) -> torch.Tensor:
        """Spread of all heads' normalized means (K*B, n, S) -> (n,), per ``self.config.uncertainty``."""
        return head_spread(head_means_n, self.config.uncertainty, self.denormalize_state)

    # ------------------------------------------------------------------ imagination API
    def _split(self, hidden: torch.Tensor) -> list[torch.Tensor]:
        return list(hidden.split(self._widths, dim=-1))

    def init_hidden(self, batch: int) -> torch.Tensor:
        """Zero GRU states of all members side by side. Shape: (gru_layers, batch, sum of hidden_width)."""
        return torch.cat([m.init_hidden(batch) for m in self.members], dim=-1)

    def domain_index(self, name: str) -> int:
        return self.members[0].domain_index(name)

    def warmup(self, states: torch.Tensor, actions: torch.Tensor, hidden: torch.Tensor | None = None,
               domain: torch.Tensor | int | None = None) -> torch.Tensor:
        """Every member encodes the history (:meth:`WorldModel.warmup`); their GRU states side by side."""
        parts = self._split(hidden) if hidden is not None else [None] * len(self.members)
        return torch.cat([m.warmup(states, actions, h, domain) for m, h in zip(self.members, parts, strict=True)],
                         dim=-1)

    def step(self, state: torch.Tensor, action: torch.Tensor, hidden: torch.Tensor,
             head: torch.Tensor | None = None,
             domain: torch.Tensor | int | None = None) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
        """:meth:`WorldModel.step` over all members: ``head`` indexes the K*B heads; None: the mean of all heads.
        Contacts, termination and aleatoric std are the followed head's member's (the std: that member's mean over its
        heads, as :meth:`WorldModel.step` with ``head=None`` gives it); for None, their mean over members."""
        preds, hiddens = zip(*(m.step(state, action, h, domain=domain) for m, h in zip(self.members, self._split(hidden),
                                                                         strict=True)), strict=True)
        heads = torch.cat([p["head_states"] for p in preds])  # (K*B, n, S) raw
        stds = torch.cat([p["aleatoric_std"][None].expand(b, -1, -1) for p, b in zip(preds, self._sizes, strict=True)])
        privileged = torch.stack([p["privileged"] for p in preds])  # (K, n, P)
        termination = torch.stack([p["termination"] for p in preds])  # (K, n)
        if head is None:
            state_next, std = heads.mean(dim=0), stds.mean(dim=0)
            contacts, term = privileged.mean(dim=0), termination.mean(dim=0)
        else:
            rows = torch.arange(heads.shape[1], device=heads.device)
            member = self._member_of(head)
            state_next, std = heads[head, rows], stds[head, rows]
            contacts, term = privileged[member, rows], termination[member, rows]
        return {"state": state_next, "head_states": heads, "aleatoric_std": std,
                "epistemic": self.epistemic(self.normalize_state(heads)), "privileged": contacts,
                "termination": term}, torch.cat(hiddens, dim=-1)

    def step_heads(self, states: torch.Tensor, action: torch.Tensor, hidden: torch.Tensor,
                   domain: torch.Tensor | int | None = None) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
        """:meth:`WorldModel.step_heads` with member k stepping trajectories k*B .. k*B + B - 1 on its own GRU slice.

        Args: states (K*B, batch, S) raw; action (batch, A) raw; hidden (gru_layers, K*B*batch, sum of hidden_width).
        """
        e, n, _ = states.shape
        layers, width = hidden.shape[0], hidden.shape[-1]
        grid = hidden.view(layers, e, n, width)
        out, new = [], grid.clone()
        lo, col = 0, 0
        for m, b, w in zip(self.members, self._sizes, self._widths, strict=True):
            h = grid[:, lo:lo + b, :, col:col + w].reshape(layers, b * n, w)
            pred, h = m.step_heads(states[lo:lo + b], action, h, domain)
            new[:, lo:lo + b, :, col:col + w] = h.view(layers, b, n, w)
            out.append(pred)
            lo, col = lo + b, col + w
        heads = torch.cat([p["head_states"] for p in out])
        return {"head_states": heads, "aleatoric_std": torch.cat([p["aleatoric_std"] for p in out]),
                "epistemic": self.epistemic(self.normalize_state(heads)),
                "privileged": torch.cat([p["privileged"] for p in out]),
                "termination": torch.cat([p["termination"] for p in out])}, new.view(layers, e * n, width)

    def _member_of(self, head: torch.Tensor) -> torch.Tensor:
        bounds = torch.tensor(self._sizes, device=head.device).cumsum(0)
        return torch.bucketize(head, bounds, right=True)

    def teacher_forced(self, states, actions, domain=None):
        raise ModelError("a model stack has no teacher-forced pass; use `penalty_reference` a policy or 'none'")

    def rollout(self, *args, **kwargs):
        raise ModelError("a model stack has no open-loop rollout; step it in an ImaginationEnv")
