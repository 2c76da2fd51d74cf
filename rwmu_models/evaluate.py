"""Long autoregressive rollouts on held-out episodes: prediction error against the model's own uncertainty.

RWM-U experiment 1 (``paper/rwm-u.tex``, "Autoregressive Uncertainty Estimation", Figure 3): from each
start, M logged history frames are teacher-forced, then ``horizon`` frames are predicted from the model's
own outputs (the ensemble mean fed back) under the logged actions, all starts as one batch. Per feature
group of ``observation.state`` (the profile's segments, keyed ``stream.field``, plus ``all``) and per step:

- ``rel_l1``: the authors' metric sum |pred - true| / sum |true| over starts and the group's dims, raw units;
- ``error``, ``epistemic``, ``aleatoric``: means over starts, all three in the model's uncertainty definition
  (``UncertaintyConfig``): with ``stat="var"`` the squared error of the mean prediction, Var_b of the head
  means and the predicted sigma^2; with ``stat="std"`` |error|, Std_b and sigma; in its ``space``, reduced
  over the group's dims by its ``reduce``. One unit for all three: epistemic estimates the error it is shown with;
- ``correlation``: Pearson and Spearman of epistemic vs error over all (start, step) pairs;
- ``per_rollout_spearman``: for each start, the Spearman of epistemic vs error over its steps (group ``all``;
  None where either is constant): does the uncertainty rise where that rollout's error rises (Figure 3);

plus contact accuracy (binary privileged dims, p > 0.5), termination accuracy (p > 0.5 vs ``next.done``), and
all of it again with Gaussian noise of std sigma (normalized units) added to the history states.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from rwmu_data.dataset import Frames
from rwmu_data.files import write_json
from rwmu_data.profile import Profile
from rwmu_models.errors import ModelError
from rwmu_models.figures import FIGURE, write_figure
from rwmu_models.model import ACTION_KEY, DONE_KEY, PRIVILEGED_KEY, STATE_KEY, WorldModel

FORMAT = "rwmu-world-model-eval/1"


@dataclass(kw_only=True)
class EvalConfig:
    """Which rollouts :func:`evaluate_world_model` runs."""

    history: int = 32
    """M: logged frames teacher-forced before the forecast (the paper's 32)."""
    horizon: int = 200
    """Frames predicted autoregressively after the history."""
    episodes: tuple[int, ...] | None = None
    """``episode_index`` values to roll out (e.g. the checkpoint's validation episodes); None: all."""
    max_episodes: int | None = None
    """Use at most this many of them (the first ones); None: all."""
    starts_per_episode: int = 8
    """Starts spread evenly over each episode long enough for history + horizon."""
    noise_std: tuple[float, ...] = (0.0,)
    """Std of Gaussian noise on the history states, normalized units; a noise-free run is always added first."""
    batch_size: int = 512
    """Starts per batched rollout (bounds memory)."""
    figure_dims: int = 4
    """Dims drawn in the figure: the most varying dim of each of this many groups spread over the state."""
    seed: int = 0
    """Seed of the input noise."""

    def __post_init__(self):
        for name in ("history", "horizon", "starts_per_episode", "batch_size", "figure_dims"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ModelError(f"`{name}` must be an integer >= 1, got {value!r}")
        if self.max_episodes is not None and self.max_episodes < 1:
            raise ModelError(f"`max_episodes` must be >= 1 or None, got {self.max_episodes!r}")
        self.noise_std = tuple(float(s) for s in self.noise_std)
        if any(not s >= 0 for s in self.noise_std):
            raise ModelError(f"`noise_std` must hold values >= 0, got {self.noise_std}")
        if self.episodes is not None:
            self.episodes = tuple(int(e) for e in self.episodes)

    @property
    def noise_levels(self) -> tuple[float, ...]:
        """0.0 first, then the other requested levels in order."""
        return (0.0, *dict.fromkeys(s for s in self.noise_std if s > 0))

    @property
    def window(self) -> int:
        return self.history + self.horizon


# ------------------------------------------------------------------------------------------------ metrics
def relative_l1(pred: np.ndarray, true: np.ndarray, axis: int | tuple[int, ...] | None = None) -> np.ndarray:
    """sum |pred - true| / sum |true| over ``axis`` (the authors' metric); 0 / 0 is nan."""
    num = np.abs(np.asarray(pred) - np.asarray(true)).sum(axis=axis)
    den = np.abs(np.asarray(true)).sum(axis=axis)
    with np.errstate(invalid="ignore", divide="ignore"):
        return num / den


def pearson(x: np.ndarray, y: np.ndarray) -> float | None:
    """Pearson correlation of two 1-d arrays; None if either is constant."""
    x, y = np.asarray(x, np.float64).ravel(), np.asarray(y, np.float64).ravel()
    dx, dy = x - x.mean(), y - y.mean()
    den = np.sqrt((dx * dx).sum() * (dy * dy).sum())
    return float((dx * dy).sum() / den) if den > 0 else None


def rank(x: np.ndarray) -> np.ndarray:
    """Ranks 1..n, ties given their average rank (as ``scipy.stats.rankdata``)."""
    x = np.asarray(x).ravel()
    order = np.argsort(x, kind="stable")
    xs = x[order]
    first = np.r_[True, xs[1:] != xs[:-1]]
    tie_id = np.cumsum(first) - 1
    bounds = np.r_[np.flatnonzero(first), len(x)]  # tie group g holds sorted positions bounds[g] .. bounds[g+1]-1
    out = np.empty(len(x))
    out[order] = 0.5 * (bounds[tie_id] + bounds[tie_id + 1] + 1)
    return out


def spearman(x: np.ndarray, y: np.ndarray) -> float | None:
    """Spearman rank correlation: Pearson of the average ranks; None if either is constant."""
    return pearson(rank(x), rank(y))


# ------------------------------------------------------------------------------------------------ selection
def state_groups(profile: Profile, state_dim: int) -> dict[str, list[int]]:
    """``stream.field`` of each ``observation.state`` segment -> its dims, in profile order.

    Raises:
        ModelError: the profile's state width is not the model's.
    """
    groups: dict[str, list[int]] = {}
    i = 0
    for seg in profile.features[STATE_KEY].segments:
        groups.setdefault(f"{seg.stream}.{seg.field}", []).extend(range(i, i + seg.dim))
        i += seg.dim
    if i != state_dim:
        raise ModelError(f"profile {profile.name!r} has {i} state dims but the model predicts {state_dim}; "
                         "evaluate on a dataset of the robot the model was trained on")
    return groups


def held_out_episodes(lineage: dict[str, Any], dataset: str, content_hash: str) -> list[int] | None:
    """The checkpoint's validation episodes if ``dataset`` is the one it was trained on, else None (all)."""
    same = lineage.get("dataset") == dataset and lineage.get("content_hash") == content_hash
    return list(lineage["val_episodes"]) if same and lineage.get("val_episodes") else None


def select_starts(frames: Frames, config: EvalConfig) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """Start rows of the windows: up to ``starts_per_episode`` per episode, evenly spread.

    Returns:
        (start rows (n,), episode of each start (n,), episodes used).

    Raises:
        ModelError: a requested episode does not exist, or no episode is long enough.
    """
    bounds = frames.episode_bounds()
    ids = frames.columns["episode_index"][bounds[:, 0]]
    wanted = ids if config.episodes is None else np.asarray(config.episodes)
    missing = sorted(set(wanted.tolist()) - set(ids.tolist()))
    if missing:
        raise ModelError(f"episodes {missing} are not in the dataset (it has {len(ids)} episodes); "
                         "is this the checkpoint's dataset version?")
    pos = np.flatnonzero(np.isin(ids, wanted))
    lengths = bounds[pos, 1] - bounds[pos, 0]
    pos = pos[lengths >= config.window][:config.max_episodes]
    if len(pos) == 0:
        raise ModelError(f"no episode has the {config.window} frames that history {config.history} + horizon "
                         f"{config.horizon} need (longest of {len(lengths)}: {int(lengths.max(initial=0))}); "
                         "lower --horizon or --history")
    starts, episodes = [], []
    for p in pos:
        lo, hi = bounds[p]
        k = min(config.starts_per_episode, hi - lo - config.window + 1)
        offsets = np.unique(np.linspace(0, hi - lo - config.window, k).round().astype(np.int64))
        starts.append(lo + offsets)
        episodes.append(np.full(len(offsets), ids[p]))
    return np.concatenate(starts), np.concatenate(episodes), ids[pos].tolist()


# ------------------------------------------------------------------------------------------------ rollouts
@torch.no_grad()
def _rollout_metrics(model: WorldModel, batch: dict[str, torch.Tensor], members: torch.Tensor, m: int,
                     noise_std: float, generator: torch.Generator) -> dict[str, torch.Tensor]:
    """One batched rollout reduced per group.

    Args:
        batch: raw windows: state (n, M + H, S), action (n, M + H, A), optionally privileged and next.done.
        members: 0/1 group membership, shape (S, G).

    Returns:
        ``abs_err``, ``abs_true``, ``error``, ``epistemic``, ``aleatoric``: (n, H, G); ``contact_hits`` /
        ``contact_count``, ``term_hits``, ``term_pos``, ``term_found``: (H,); ``roll``: the raw rollout.
    """
    states, actions = batch[STATE_KEY], batch[ACTION_KEY]
    history = states[:, :m]
    if noise_std > 0:
        noise = torch.randn(history.shape, generator=generator, device=history.device, dtype=history.dtype)
        history = history + noise_std * model.state_std * noise
    roll = model.rollout(history, actions[:, :m], actions[:, m:-1], domain=batch.get("domain"))
    true = states[:, m:]
    u = model.config.uncertainty
    normalized = u.space == "normalized"
    space = model.normalize_state if normalized else (lambda x: x)
    power = 2 if u.stat == "var" else 1
    heads = space(roll["head_states"])
    spread = heads.var(dim=0, unbiased=False) if u.stat == "var" else heads.std(dim=0, unbiased=u.stat == "bstd")
    sigma = roll["aleatoric_std"] / model.state_std if normalized else roll["aleatoric_std"]
    # Reduce over each group's dims like UncertaintyConfig.reduce; `all` then equals the model's epistemic.
    reduce = members / members.sum(dim=0) if u.reduce == "mean" else members
    out = {"abs_err": (roll["state"] - true).abs() @ members, "abs_true": true.abs() @ members,
           "error": (space(roll["state"]) - space(true)).abs().pow(power) @ reduce,
           "epistemic": spread @ reduce, "aleatoric": sigma.pow(power) @ reduce, "roll": roll}
    binary = model.privileged_binary
    if PRIVILEGED_KEY in batch and model.config.privileged_dim and bool(binary.any()):
        hit = (roll["privileged"][..., binary] > 0.5) == (batch[PRIVILEGED_KEY][:, m:, binary] > 0.5)
        out["contact_hits"] = hit.sum(dim=(0, 2))
        out["contact_count"] = torch.full((hit.shape[1],), hit.shape[0] * hit.shape[2])
    if DONE_KEY in batch:
        done = batch[DONE_KEY][:, m:]  # step k predicts frame M+k: its termination is done[M+k]
        said = roll["termination"] > 0.5
        out["term_hits"], out["term_pos"] = (said == done).sum(dim=0), done.sum(dim=0)
        out["term_found"] = (said & done).sum(dim=0)
    return out


def _window_domains(frames: Frames, domains: tuple[str, ...], starts: np.ndarray,
                    device: torch.device) -> torch.Tensor | None:
    """The domain index of each window's episode, for a domain-conditioned model; None for one without."""
    if not domains:
        return None
    from rwmu_data.windows import WindowError, frame_domains

    try:
        return torch.from_numpy(frame_domains(frames, domains)[starts]).to(device)
    except WindowError as err:
        raise ModelError(str(err)) from None


def _corr(x: np.ndarray, y: np.ndarray) -> dict[str, float | None]:
    return {"pearson": pearson(x, y), "spearman": spearman(x, y)}


def evaluate_world_model(model: WorldModel, frames: Frames, profile: Profile, config: EvalConfig) -> dict[str, Any]:
    """Autoregressive rollouts from many starts, at every noise level; see the module docstring.

    Args:
        model: a trained world model (eval mode).
        frames: the dataset's columns (``read_frames``).
        profile: the dataset's profile (feature groups of ``observation.state``).
        config: what to roll out.

    Returns:
        Plain data: ``groups`` (name -> dim names), ``episodes``, ``num_starts``, ``steps`` (1..H),
        ``results`` (one per noise level: ``noise_std``, per-group (H,) lists ``rel_l1``, ``error``,
        ``epistemic``, ``aleatoric``, per-group ``correlation``, ``per_rollout_spearman`` (one per start, group
        ``all``), ``contact_accuracy`` and
        ``termination_accuracy`` or None), ``example`` (one noise-free start, for :func:`write_figure`).

    Raises:
        ModelError: the dataset does not fit the model, or has no window of history + horizon frames.
    """
    cols, c = frames.columns, model.config
    for key, dim in ((STATE_KEY, c.state_dim), (ACTION_KEY, c.action_dim)):
        if key not in cols or cols[key].shape[1] != dim:
            found = cols[key].shape[1] if key in cols else "none"
            raise ModelError(f"the model needs {key!r} of width {dim}, the dataset has {found}")
    groups = state_groups(profile, c.state_dim)
    names = profile.features[STATE_KEY].names
    group_names = [*groups, "all"]
    members = torch.zeros(c.state_dim, len(group_names))
    for g, dims in enumerate(groups.values()):
        members[dims, g] = 1.0
    members[:, -1] = 1.0
    starts, start_eps, episodes = select_starts(frames, config)
    rows = starts[:, None] + np.arange(config.window)
    keys = [k for k in (STATE_KEY, ACTION_KEY, PRIVILEGED_KEY, DONE_KEY) if k in cols]
    device = model.state_mean.device
    domain = _window_domains(frames, c.domains, starts, device)
    results, example = [], None
    for i, noise_std in enumerate(config.noise_levels):
        generator = torch.Generator(device=device).manual_seed(config.seed + i)
        parts = []
        for lo in range(0, len(starts), config.batch_size):
            batch = {k: torch.as_tensor(cols[k][rows[lo:lo + config.batch_size]], device=device) for k in keys}
            if domain is not None:  # each window in its own episode's domain
                batch["domain"] = domain[lo:lo + config.batch_size]
            part = _rollout_metrics(model, batch, members.to(device), config.history, noise_std, generator)
            if example is None:
                example = _example(batch[STATE_KEY][0], part["roll"], groups, names, config,
                                   profile.units(STATE_KEY))
                example.update(episode=int(start_eps[0]), start_frame=int(cols["frame_index"][starts[0]]))
            part.pop("roll")
            parts.append({k: v.cpu().double().numpy() for k, v in part.items()})
        r = {k: np.concatenate([p[k] for p in parts]) if parts[0][k].ndim == 3 else sum(p[k] for p in parts)
             for k in parts[0]}
        res: dict[str, Any] = {"noise_std": noise_std, "rel_l1": {}, "error": {}, "epistemic": {}, "aleatoric": {},
                               "correlation": {}}
        for g, name in enumerate(group_names):
            with np.errstate(invalid="ignore", divide="ignore"):
                res["rel_l1"][name] = r["abs_err"][..., g].sum(axis=0) / r["abs_true"][..., g].sum(axis=0)
            for key in ("error", "epistemic", "aleatoric"):
                res[key][name] = r[key][..., g].mean(axis=0)
            res["correlation"][name] = _corr(r["epistemic"][..., g], r["error"][..., g])
        res["per_rollout_spearman"] = [spearman(u, e) for u, e in zip(r["epistemic"][..., -1], r["error"][..., -1])]
        res["contact_accuracy"] = None if "contact_hits" not in r else {
            "overall": r["contact_hits"].sum() / r["contact_count"].sum(), "by_step": r["contact_hits"] / r["contact_count"]}
        res["termination_accuracy"] = None if "term_hits" not in r else {
            "overall": r["term_hits"].sum() / (len(starts) * config.horizon), "by_step": r["term_hits"] / len(starts),
            "positives": int(r["term_pos"].sum()), "positives_detected": int(r["term_found"].sum())}
        results.append(res)
    report = {"format": FORMAT, "config": dataclasses.asdict(config), "uncertainty": dataclasses.asdict(c.uncertainty),
              "groups": {g: [names[d] for d in dims] for g, dims in groups.items()}, "episodes": episodes,
              "num_starts": len(starts), "steps": list(range(1, config.horizon + 1)), "results": results,
              "example": example, "figure": FIGURE, "fps": profile.fps}
    return _plain(report)


def _example(states: torch.Tensor, roll: dict[str, torch.Tensor], groups: dict[str, list[int]], names: list[str],
             config: EvalConfig, units: list[str | None]) -> dict[str, Any]:
    """The first start's truth (M + H, k), prediction and +-2 std head band (H, k) for k figure dims."""
    picks = np.unique(np.linspace(0, len(groups) - 1, min(config.figure_dims, len(groups))).round().astype(int))
    truth = states.cpu().double().numpy()
    dims = [max(dims, key=lambda d: truth[:, d].std()) for g, dims in enumerate(groups.values()) if g in picks]
    head_std = roll["head_states"][:, 0].std(dim=0, unbiased=False).cpu().double().numpy()
    return {"dims": [names[d] for d in dims], "units": [units[d] for d in dims], "history": config.history,
            "truth": truth[:, dims],
            "pred": roll["state"][0].cpu().double().numpy()[:, dims], "band": 2 * head_std[:, dims]}


def _plain(x: Any) -> Any:
    """numpy -> lists and floats, nan/inf -> None: data for JSON."""
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return _plain(x.tolist())
    if isinstance(x, (float, np.floating)):
        return float(x) if np.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    return x


def save_report(report: dict[str, Any], out_dir: str | Path) -> tuple[Path, Path]:
    """Write ``report.json`` and ``figure.png`` into ``out_dir``, each to a temporary name renamed into place."""
    out_dir = Path(out_dir)
    json_path, png_path = out_dir / "report.json", out_dir / "figure.png"
    write_figure(report, png_path)
    write_json(json_path, report)
    return json_path, png_path


@torch.no_grad()
def termination_scores(model: WorldModel, frames: Frames, episodes: list[int] | None = None, *,
                       history: int = 32, forecast: int = 8, threshold: float = 0.5, negatives_per_episode: int = 8,
                       batch: int = 256) -> dict[str, Any]:
    """How the termination head does on logged failures, scored as imagination uses it: open loop.

    Windows of ``history`` logged frames and ``forecast`` predicted ones (the model's own predictions fed back,
    ensemble mean of the heads' probabilities): every window that ends on a failure of the episodes, and
    ``negatives_per_episode`` evenly spaced windows per episode that do not. Each forecast frame's termination
    probability is scored against its ``next.done``. A teacher-forced read of the logged states is not the test:
    the head is trained on, and used on, states the model predicted.

    Returns:
        ``failures`` (failure frames scored), ``recall`` (share of them above ``threshold``), ``precision`` (share
        of frames above it that are failures; None if none fired), ``false_alarm_rate`` (per scored non-failure
        frame), ``median_p_failure``, ``threshold``, ``frames`` scored.
    """
    from rwmu_data.windows import valid_starts

    bounds = frames.episode_bounds()
    cols = frames.columns
    done = np.asarray(cols[DONE_KEY], dtype=bool)
    length = history + forecast
    starts = valid_starts(bounds, done, length)
    ids = cols["episode_index"]
    if episodes is not None:
        starts = starts[np.isin(ids[starts], episodes)]
    ends_fail = done[starts + length - 1]
    pick = [starts[ends_fail]]
    for e in np.unique(ids[starts]):
        own = starts[(ids[starts] == e) & ~ends_fail]
        pick.append(own[np.linspace(0, len(own) - 1, min(negatives_per_episode, len(own))).astype(int)])
    chosen = np.unique(np.concatenate(pick)) if pick else np.zeros(0, dtype=np.int64)
    device = model.state_mean.device
    domain = _window_domains(frames, model.config.domains, chosen, device)
    probs, targets = [], []
    for lo in range(0, len(chosen), batch):
        rows = chosen[lo:lo + batch, None] + np.arange(length)[None]
        s = torch.from_numpy(np.asarray(cols[STATE_KEY], dtype=np.float32)[rows]).to(device)
        a = torch.from_numpy(np.asarray(cols[ACTION_KEY], dtype=np.float32)[rows]).to(device)
        d = None if domain is None else domain[lo:lo + batch]
        logits = model.forecast(s, a, history=history, domain=d)["termination"]  # (B, b, N)
        probs.append(torch.sigmoid(logits).mean(dim=0).cpu().numpy().ravel())
        targets.append(done[rows[:, history:]].ravel())
    p = np.concatenate(probs) if probs else np.zeros(0)
    y = np.concatenate(targets) if targets else np.zeros(0, dtype=bool)
    fired = p > threshold
    return {"failures": int(y.sum()), "frames": len(y), "threshold": threshold, "forecast": forecast,
            "recall": float(fired[y].mean()) if y.any() else None,
            "precision": float(y[fired].mean()) if fired.any() else None,
            "false_alarm_rate": float(fired[~y].mean()) if (~y).any() else None,
            "median_p_failure": float(np.median(p[y])) if y.any() else None}
