"""The RWM / RWM-U world model: a shared GRU trunk and B bootstrap heads evaluated as one batched op.

Li, Krause, Hutter, "Uncertainty-Aware Robotic World Model Makes Offline Model-Based
Reinforcement Learning Work on Real Robots" (``paper/rwm-u.tex``): a GRU base (2 x 256) over
[state, action]; B MLP heads (128, ReLU) each predicting a Gaussian over the next state (mean as
a residual on the last state, bounded log-std) in normalized units; an auxiliary head predicting
privileged information (contacts) and termination, on the state trunk's features or, with
``config.aux_trunk`` (the authors' code), on a GRU trunk of its own trained teacher-forced. Inference uses the
ensemble mean (or one head per env), epistemic uncertainty is the spread of the head means (``UncertaintyConfig``).

Unlike the authors' code, one trunk pass serves every head (the history is the same input for
all heads), and in the autoregressive forecast each head runs on its own fed-back trajectory as
its own rows of the GRU batch (``B * batch``), so no hidden state passes between heads.

Recurrent state is passed in and returned: ``hidden`` has shape (gru_layers, batch, gru_hidden).

A model with ``config.domains`` (a departure from the paper) also reads which world a history comes from: a
one-hot of the domain beside state and action at every GRU input. Every method then takes ``domain``: an index
into ``config.domains`` (:meth:`WorldModel.domain_index`) for all rows, or one per batch row, shape (batch,).
"""

from __future__ import annotations

import itertools
import math
from typing import Literal

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from rwmu_models.config import UncertaintyConfig, WorldModelConfig
from rwmu_models.errors import ModelError

STATE_KEY = "observation.state"
ACTION_KEY = "action"
PRIVILEGED_KEY = "observation.privileged"
DONE_KEY = "next.done"


class EnsembleLinear(nn.Module):
    """B independent linear layers with stacked weights, applied as one batched matmul.

    Weight shape (B, in, out), bias (B, 1, out); each head is initialized like ``nn.Linear``.
    """

    def __init__(self, ensemble_size: int, in_features: int, out_features: int):
        super().__init__()
        self.weight = nn.Parameter(torch.empty(ensemble_size, in_features, out_features))
        self.bias = nn.Parameter(torch.empty(ensemble_size, 1, out_features))
        bound = 1.0 / math.sqrt(in_features)  # nn.Linear's kaiming_uniform(a=sqrt(5)) bound, per head
        nn.init.uniform_(self.weight, -bound, bound)
        nn.init.uniform_(self.bias, -bound, bound)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Apply every head.

        Args:
            x: one input shared by all heads, shape (n, in), or one input per head, shape (B, n, in).

        Returns:
            Shape (B, n, out).
        """
        if x.dim() == 2:
            return torch.einsum("ni,bio->bno", x, self.weight) + self.bias
        return torch.baddbmm(self.bias, x, self.weight)


class WorldModel(nn.Module):
    """RWM (ensemble_size 1) or RWM-U (ensemble_size B > 1) over a robot's state, action and privileged features.

    Two interfaces share the weights:

    - training: :meth:`forecast` runs windows of M teacher-forced history frames and N autoregressive
      forecast steps, each head on its own trajectory;
    - imagination: :meth:`init_hidden` / :meth:`warmup` / :meth:`step` (and :meth:`rollout`), with the
      GRU state passed in and returned.

    Normalization statistics are buffers (saved with the weights); set them with
    :meth:`set_normalization` before training.
    """

    def __init__(self, config: WorldModelConfig):
        super().__init__()
        self.config = c = config
        s, a, p = c.state_dim, c.action_dim, c.privileged_dim
        self.gru = nn.GRU(s + a + len(c.domains), c.gru_hidden, c.gru_layers, batch_first=True)
        widths = [c.gru_hidden, *c.head_hidden]
        self.heads = nn.ModuleList(EnsembleLinear(c.ensemble_size, i, o) for i, o in itertools.pairwise(widths))
        self.head_out = EnsembleLinear(c.ensemble_size, widths[-1], 2 * s)  # residual mean and raw log-std
        self.max_log_std = nn.Parameter(torch.full((s,), c.log_std_max))
        self.min_log_std = nn.Parameter(torch.full((s,), c.log_std_min))
        aux: list[nn.Module] = []
        for i, o in itertools.pairwise(widths):
            aux += [nn.Linear(i, o), nn.ReLU()]
        self.aux = nn.Sequential(*aux, nn.Linear(widths[-1], p + 1))  # privileged logits/values, termination logit
        # The authors' second trunk (config.aux_trunk): the aux head's own GRU over the same inputs.
        self.aux_gru = nn.GRU(s + a + len(c.domains), c.gru_hidden, c.gru_layers, batch_first=True) if c.aux_trunk else None
        for name, dim in (("state", s), ("action", a), ("privileged", p)):
            self.register_buffer(f"{name}_mean", torch.zeros(dim))
            self.register_buffer(f"{name}_std", torch.ones(dim))
        self.register_buffer("privileged_binary", torch.ones(p, dtype=torch.bool))
        self.register_buffer("normalized", torch.zeros((), dtype=torch.bool))

    # ----------------------------------------------------------------------------------- normalization
    def set_normalization(self, stats: dict[str, torch.Tensor]) -> None:
        """Copy statistics from :func:`normalization_stats` into the buffers."""
        for key, buf in self.named_buffers():
            if key in stats:
                if stats[key].shape != buf.shape:
                    raise ModelError(f"normalization `{key}` has shape {tuple(stats[key].shape)}, the model "
                                     f"expects {tuple(buf.shape)}; do the dataset's widths match the config?")
                buf.copy_(stats[key])
        self.normalized.fill_(True)

    def normalize_state(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.state_mean) / self.state_std

    def denormalize_state(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.state_std + self.state_mean

    def normalize_action(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.action_mean) / self.action_std

    def normalize_privileged(self, x: torch.Tensor) -> torch.Tensor:
        """0/1 dims stay as they are (BCE targets); continuous dims are standardized."""
        return (x - self.privileged_mean) / self.privileged_std

    # ----------------------------------------------------------------------------------- building blocks
    def _heads(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Every head on trunk features (n, H) shared, or (B, n, H) per head -> residual mean and bounded log-std.

        Returns:
            (delta, log_std), each (B, n, state_dim), float32, normalized units.
        """
        x = features
        for layer in self.heads:
            x = F.relu(layer(x))
        delta, raw = self.head_out(x).float().chunk(2, dim=-1)
        # PETS soft clamp between learnable bounds (Chua et al. 2018, appendix A.1).
        log_std = self.max_log_std - F.softplus(self.max_log_std - raw)
        log_std = self.min_log_std + F.softplus(log_std - self.min_log_std)
        return delta, log_std

    def _aux(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Privileged logits (binary dims) / normalized values (..., P) and termination logit (...)."""
        out = self.aux(features).float()
        return out[..., :-1], out[..., -1]

    def domain_index(self, name: str) -> int:
        """Index of a domain name in ``config.domains``, for the ``domain`` argument."""
        if name not in self.config.domains:
            known = ", ".join(self.config.domains) or "none: the model has no domain input"
            raise ModelError(f"the world model knows the domains ({known}), not {name!r}")
        return self.config.domains.index(name)

    def _inputs(self, state_n: torch.Tensor, action_n: torch.Tensor, domain: torch.Tensor | int | None = None,
                batch_axis: int = 0) -> torch.Tensor:
        """GRU input [state, action] (..., S + A), and the domain's one-hot when the model has ``domains``.

        ``domain``: an int for every row, or (batch,) indices along ``batch_axis`` of ``state_n``'s leading axes.
        """
        x = torch.cat([state_n, action_n], dim=-1)
        k = len(self.config.domains)
        if not k:
            return x
        if domain is None:
            raise ModelError(f"this world model reads the domain of its input ({', '.join(self.config.domains)}); "
                             "pass `domain` (on the command line: --imagine-domain)")
        lead = x.shape[:-1]
        onehot = F.one_hot(torch.as_tensor(domain, device=x.device).long(), k).to(x.dtype)
        if onehot.dim() == 2:  # one domain per batch row
            shape = [1] * len(lead)
            shape[batch_axis] = lead[batch_axis]
            onehot = onehot.view(*shape, k)
        return torch.cat([x, onehot.expand(*lead, k)], dim=-1)

    @property
    def hidden_width(self) -> int:
        """Width of the carried GRU state: ``gru_hidden``, twice that with ``config.aux_trunk`` (both trunks)."""
        return self.config.gru_hidden * (2 if self.aux_gru is not None else 1)

    def _trunks(self, x: torch.Tensor, hidden: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Both trunks over inputs (rows, T, in) -> (state features, aux features, new hidden).

        Without ``config.aux_trunk`` the aux head reads the state trunk's features. With it, ``hidden`` holds the
        state trunk's state and then the aux trunk's along its last axis.
        """
        if self.aux_gru is None:
            out, hidden = self.gru(x, hidden)
            return out, out, hidden
        h, h_aux = (None, None) if hidden is None else hidden.chunk(2, dim=-1)
        out, h = self.gru(x, None if h is None else h.contiguous())
        aux, h_aux = self.aux_gru(x, None if h_aux is None else h_aux.contiguous())
        return out, aux, torch.cat([h, h_aux], dim=-1)

    # ----------------------------------------------------------------------------------- imagination API
    def init_hidden(self, batch: int) -> torch.Tensor:
        """Zero GRU state. Shape: (gru_layers, batch, hidden_width)."""
        return torch.zeros(self.config.gru_layers, batch, self.hidden_width, device=self.state_mean.device)

    def warmup(self, states: torch.Tensor, actions: torch.Tensor, hidden: torch.Tensor | None = None,
               domain: torch.Tensor | int | None = None) -> torch.Tensor:
        """Encode a history of (state, action) pairs into a GRU state.

        To start imagination from a dataset history of M frames whose last action the policy chooses,
        warm up on the first M - 1 pairs and :meth:`step` the M-th state with the policy's action: the
        result equals a teacher-forced pass over the M frames. Re-encode a full history on every reset
        (``hidden[:, ids] = model.warmup(states[ids], actions[ids])``), never a single frame.

        Args:
            states: raw states, shape (batch, T, state_dim).
            actions: raw actions applied at those states, shape (batch, T, action_dim).
            hidden: GRU state before the first pair, (gru_layers, batch, gru_hidden); None: zeros.
            domain: the histories' domain (module docstring); only for a model with ``config.domains``.

        Returns:
            GRU state after the T pairs, shape (gru_layers, batch, gru_hidden).
        """
        if states.shape[1] == 0:
            return self.init_hidden(states.shape[0]) if hidden is None else hidden
        x = self._inputs(self.normalize_state(states), self.normalize_action(actions), domain)
        return self._trunks(x, hidden)[2]

    def step(self, state: torch.Tensor, action: torch.Tensor, hidden: torch.Tensor,
             head: torch.Tensor | None = None,
             domain: torch.Tensor | int | None = None) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
        """Predict the next state from the current state and action, advancing the GRU one step.

        Args:
            state: raw current state, shape (batch, state_dim).
            action: raw action applied in it, shape (batch, action_dim).
            hidden: GRU state, shape (gru_layers, batch, gru_hidden).
            head: per-env head index in [0, B), shape (batch,), int64 (the authors' imagination draws
                one head per env until reset); None: the ensemble mean.
            domain: the domain imagined (module docstring); only for a model with ``config.domains``.

        Returns:
            (prediction, new_hidden). Prediction keys (raw dataset units):

            - ``state``: next-state mean, the ensemble mean or the chosen head's mean. (batch, state_dim)
            - ``head_states``: every head's mean. (B, batch, state_dim)
            - ``aleatoric_std``: predicted std, mean over heads (or the chosen head's). (batch, state_dim)
            - ``epistemic``: spread of the head means per ``config.uncertainty``. (batch,)
            - ``privileged``: contact probabilities for 0/1 dims, values for continuous dims. (batch, P)
            - ``termination``: probability that the next state is a failure (``next.done`` of the next frame). (batch,)
        """
        state_n = self.normalize_state(state)
        out, aux, hidden = self._trunks(self._inputs(state_n, self.normalize_action(action), domain)[:, None], hidden)
        return self._predict(out[:, 0], aux[:, 0], state_n, head), hidden

    def step_heads(self, states: torch.Tensor, action: torch.Tensor, hidden: torch.Tensor,
                   domain: torch.Tensor | int | None = None) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
        """Advance B trajectories, one per head, each fed back its own head's mean, under the same action.

        This is imagination as the heads were trained (:meth:`forecast`: every head on its own fed-back
        trajectory): head b's GRU state comes only from head b's predictions, so the heads' disagreement
        compounds along the rollout instead of being re-measured from one shared state every step.

        Args:
            states: raw current state of every head's trajectory, shape (B, batch, state_dim).
            action: raw action applied in all of them, shape (batch, action_dim).
            hidden: GRU states, head-major, shape (gru_layers, B * batch, gru_hidden).
            domain: the domain imagined, an int or (batch,); only for a model with ``config.domains``.

        Returns:
            (prediction, new_hidden). Prediction keys (raw units), per head:

            - ``head_states``: head b's next-state mean on its own trajectory. (B, batch, state_dim)
            - ``aleatoric_std``: (B, batch, state_dim); ``privileged``: (B, batch, P); ``termination``: (B, batch)
            - ``epistemic``: spread of the B next states per ``config.uncertainty``. (batch,)
        """
        e, b, _ = states.shape
        state_n = self.normalize_state(states)
        x = self._inputs(state_n, self.normalize_action(action).expand(e, b, -1), domain, batch_axis=1)
        out, aux, hidden = self._trunks(x.reshape(e * b, 1, -1), hidden)
        features = out[:, 0].reshape(e, b, -1)
        delta, log_std = self._heads(features)
        means_n = state_n.float() + delta
        p_logit, t_logit = self._aux(aux[:, 0].reshape(e, b, -1))
        privileged = torch.where(self.privileged_binary, torch.sigmoid(p_logit),
                                 p_logit * self.privileged_std + self.privileged_mean)
        return {"head_states": self.denormalize_state(means_n), "aleatoric_std": log_std.exp() * self.state_std,
                "epistemic": self.epistemic(means_n), "privileged": privileged,
                "termination": torch.sigmoid(t_logit)}, hidden

    def _predict(self, features: torch.Tensor, aux_features: torch.Tensor, state_n: torch.Tensor,
                 head: torch.Tensor | None) -> dict[str, torch.Tensor]:
        delta, log_std = self._heads(features)
        means_n = state_n.float() + delta  # (B, n, S)
        std_n = log_std.exp()
        if head is None:
            mean_n, sel_std_n = means_n.mean(dim=0), std_n.mean(dim=0)
        else:
            rows = torch.arange(means_n.shape[1], device=means_n.device)
            mean_n, sel_std_n = means_n[head, rows], std_n[head, rows]
        p_logit, t_logit = self._aux(aux_features)
        privileged = torch.where(self.privileged_binary, torch.sigmoid(p_logit),
                                 p_logit * self.privileged_std + self.privileged_mean)
        return {
            "state": self.denormalize_state(mean_n),
            "head_states": self.denormalize_state(means_n),
            "aleatoric_std": sel_std_n * self.state_std,
            "epistemic": self.epistemic(means_n),
            "privileged": privileged,
            "termination": torch.sigmoid(t_logit),
        }

    def epistemic(self, head_means_n: torch.Tensor) -> torch.Tensor:
        """Epistemic uncertainty of normalized head means (B, n, S) -> (n,), per ``config.uncertainty``."""
        return head_spread(head_means_n, self.config.uncertainty, self.denormalize_state)

    @torch.no_grad()
    def teacher_forced(self, states: torch.Tensor, actions: torch.Tensor,
                       domain: torch.Tensor | int | None = None) -> dict[str, torch.Tensor]:
        """One-step predictions along logged frames: frame t+1 from the true frames 0..t (one GRU pass).

        Args:
            states: raw states, shape (batch, T, state_dim).
            actions: raw actions applied at those states, shape (batch, T, action_dim).
            domain: the frames' domain; only for a model with ``config.domains``.

        Returns:
            :meth:`step`'s keys (ensemble mean) with a time axis after the batch axis: predictions of frames 1..T,
            e.g. ``epistemic`` (batch, T), ``state`` (batch, T, state_dim).
        """
        b, t, _ = states.shape
        state_n = self.normalize_state(states)
        out, aux, _ = self._trunks(self._inputs(state_n, self.normalize_action(actions), domain), None)
        pred = self._predict(out.reshape(b * t, -1), aux.reshape(b * t, -1), state_n.reshape(b * t, -1), None)
        return {k: v.reshape(v.shape[0], b, t, *v.shape[2:]) if k == "head_states" else v.reshape(b, t, *v.shape[1:])
                for k, v in pred.items()}

    @torch.no_grad()
    def rollout(self, history_states: torch.Tensor, history_actions: torch.Tensor, future_actions: torch.Tensor,
                head: torch.Tensor | None = None, domain: torch.Tensor | int | None = None) -> dict[str, torch.Tensor]:
        """Autoregressive open-loop rollout from a history, feeding back the ``state`` prediction.

        Args:
            history_states: raw states of frames 0..M-1, shape (batch, M, state_dim).
            history_actions: raw actions of frames 0..M-1, shape (batch, M, action_dim).
            future_actions: raw actions of frames M..M+T-2, shape (batch, T - 1, action_dim).
            head: per-env head index (batch,), or None for the ensemble mean.
            domain: the domain imagined; only for a model with ``config.domains``.

        Returns:
            :meth:`step`'s keys stacked on a time axis after the batch axis: predictions of frames
            M..M+T-1, e.g. ``state`` (batch, T, state_dim), ``head_states`` (B, batch, T, state_dim).
        """
        hidden = self.warmup(history_states[:, :-1], history_actions[:, :-1], domain=domain)
        pred, hidden = self.step(history_states[:, -1], history_actions[:, -1], hidden, head, domain)
        preds = [pred]
        for t in range(future_actions.shape[1]):
            pred, hidden = self.step(pred["state"], future_actions[:, t], hidden, head, domain)
            preds.append(pred)
        return {k: torch.stack([p[k] for p in preds], dim=2 if k == "head_states" else 1) for k in preds[0]}

    # ----------------------------------------------------------------------------------- training API
    def forecast(self, states: torch.Tensor, actions: torch.Tensor, *, history: int,
                 feedback: Literal["mean", "sample"] = "mean", generator: torch.Generator | None = None,
                 domain: torch.Tensor | int | None = None) -> dict[str, torch.Tensor]:
        """Teacher-forced history, then an N-step autoregressive forecast per head, for training.

        The GRU consumes frames 0..M-1 once (shared by all heads); then each head's prediction of
        frame M+k is fed back as that head's input for frame M+k+1, the B trajectories batched as
        B * batch GRU rows (head-major), so every head's hidden state comes only from its own inputs.
        The features that predict frame M+k also give its contact logits and its termination logit (is frame
        M+k a failure; a failure may sit at a window's last frame, whose held action is never an input).
        With ``config.aux_trunk`` those logits come instead from the aux trunk run teacher-forced over the true
        frames 0..M+N-2 (the same for every head). GRU steps per window: M + N - 1.

        Args:
            states: raw states of the window, shape (batch, M + N, state_dim).
            actions: raw actions of the window, shape (batch, M + N, action_dim).
            history: M.
            feedback: feed back each head's mean, or a reparameterized sample ``mean + std * eps``.
            generator: torch generator for the sample noise.
            domain: each window's domain, (batch,) or an int; only for a model with ``config.domains``.

        Returns:
            Normalized units, k = 0..N-1 predicts frame M+k:

            - ``mean``, ``log_std``: (B, batch, N, state_dim); ``fed``: what was fed back, same shape.
            - ``privileged``: logits (0/1 dims) or normalized values, (B, batch, N, privileged_dim).
            - ``termination``: logits of ``next.done`` at frames M..M+N-1, (B, batch, N).
        """
        c = self.config
        b, length, _ = states.shape
        m, n, e = history, states.shape[1] - history, c.ensemble_size
        if not 1 <= m < length:
            raise ModelError(f"`history` must be in [1, {length - 1}] for windows of {length} frames, got {m}")
        state_n = self.normalize_state(states)
        action_n = self.normalize_action(actions)
        out, hidden = self.gru(self._inputs(state_n[:, :m], action_n[:, :m], domain))
        features = out[:, -1]  # (b, H), shared by every head
        if self.aux_gru is not None:  # teacher-forced on the logged frames: frame t's output labels frame t + 1
            aux, _ = self.aux_gru(self._inputs(state_n[:, :-1], action_n[:, :-1], domain))
            p_logits, t_logits = self._aux(aux[:, m - 1:])  # (b, N, P), (b, N)
        hidden = hidden.repeat(1, e, 1)  # (L, e * b, H), row = head * b + i
        last = state_n[:, m - 1].expand(e, b, -1)
        means, log_stds, feds, privs, terms = [], [], [], [], []
        for k in range(n):
            delta, log_std = self._heads(features)
            mean = last + delta
            p_logit, t_logit = (p_logits[:, k], t_logits[:, k]) if self.aux_gru is not None else self._aux(features)
            privs.append(p_logit.expand(e, b, -1))
            terms.append(t_logit.expand(e, b))
            if feedback == "sample":
                noise = torch.randn(mean.shape, generator=generator, device=mean.device, dtype=mean.dtype)
                fed = mean + log_std.exp() * noise
            else:
                fed = mean
            means.append(mean)
            log_stds.append(log_std)
            feds.append(fed)
            if k == n - 1:  # the last frame's action answers nothing we predict (a terminal frame's is held)
                break
            x = self._inputs(fed, action_n[:, m + k].expand(e, b, -1), domain, batch_axis=1).reshape(e * b, 1, -1)
            out, hidden = self.gru(x, hidden)
            features = out[:, 0].reshape(e, b, -1)
            last = fed
        return {"mean": torch.stack(means, dim=2), "log_std": torch.stack(log_stds, dim=2),
                "fed": torch.stack(feds, dim=2), "privileged": torch.stack(privs, dim=2),
                "termination": torch.stack(terms, dim=2)}


def head_spread(head_means_n: torch.Tensor, u: UncertaintyConfig, denormalize) -> torch.Tensor:
    """The spread of normalized head means (B, n, S) -> (n,) by the definition ``u`` (``denormalize`` for raw units)."""
    x = head_means_n if u.space == "normalized" else denormalize(head_means_n)
    # Population variance across heads, written out: torch's var over the leading axis of a (B, n, S)
    # tensor was 18x slower here (68 vs 3.7 ms at n = 4096), a quarter of an imagination step.
    var = (x - x.mean(dim=0)).square().mean(dim=0)
    if u.stat == "bstd":  # Bessel: sum of squares over B - 1
        var = var * (x.shape[0] / max(x.shape[0] - 1, 1))
    spread = var if u.stat == "var" else var.sqrt()
    return spread.mean(dim=-1) if u.reduce == "mean" else spread.sum(dim=-1)


def normalization_stats(columns: dict[str, np.ndarray], rows: np.ndarray | None = None,
                        min_std: float = 1e-4) -> dict[str, torch.Tensor]:
    """Mean and std of state, action and privileged columns over the given rows (e.g. training episodes).

    Privileged dims holding only 0 and 1 are marked binary (BCE targets, left unnormalized).

    Args:
        columns: feature key -> (num_frames, D), as ``Frames.columns``.
        rows: frame rows to use, or None for all.
        min_std: floor on each std, raw units.

    Returns:
        Buffer name -> tensor, for :meth:`WorldModel.set_normalization`.
    """
    out: dict[str, torch.Tensor] = {}
    for name, key in (("state", STATE_KEY), ("action", ACTION_KEY), ("privileged", PRIVILEGED_KEY)):
        if key not in columns:
            continue
        x = np.asarray(columns[key], dtype=np.float64)
        if rows is not None:
            x = x[rows]
        mean, std = x.mean(axis=0), np.maximum(x.std(axis=0), min_std)
        if name == "privileged":
            binary = np.all((x == 0) | (x == 1), axis=0)
            mean, std = np.where(binary, 0.0, mean), np.where(binary, 1.0, std)
            out["privileged_binary"] = torch.from_numpy(binary)
        out[f"{name}_mean"] = torch.from_numpy(mean).float()
        out[f"{name}_std"] = torch.from_numpy(std).float()
    return out
