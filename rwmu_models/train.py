"""Autoregressive training of the world model on windows of M history + N forecast frames.

The loss (per window and head, with Poisson bootstrap weights) is :mod:`rwmu_models.loss`.

Under ``torchrun`` the trainer is data-parallel: ``batch_size`` is split over the processes and gradients are
averaged after ``backward`` (:mod:`rwmu_models.distributed` says what changes and how to launch it).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import torch

from rwmu_data.dataset import Frames, read_frames
from rwmu_data.files import remove_stale_temporaries, write_json
from rwmu_data.windows import WindowConfig, WindowSampler, split_episodes
from rwmu_models import distributed
from rwmu_models.checkpoint import load_checkpoint, save_checkpoint
from rwmu_models.config import TrainConfig, WorldModelConfig
from rwmu_models.errors import ModelError
from rwmu_models.loss import autocast, forecast_loss
from rwmu_models.model import ACTION_KEY, PRIVILEGED_KEY, STATE_KEY, WorldModel, normalization_stats
from rwmu_models.normalizer import fixed_state_stats

log = logging.getLogger(__name__)

# Train-config fields a resumed run may change; every other field must match the checkpoint.
RESUMABLE_CHANGES = {"iterations", "val_every", "checkpoint_every", "log_every", "device"}


class WorldModelTrainer:
    """Optimizer loop with validation, TensorBoard, atomic best/last checkpoints and exact resume.

    Randomness comes from two generators kept in the checkpoint (window draws; bootstrap weights and
    feedback noise), so a run resumed from ``last.pt`` continues exactly as the uninterrupted run.
    """

    def __init__(self, model: WorldModel, train: WindowSampler, val: WindowSampler, config: TrainConfig, *,
                 out_dir: str | Path | None = None, lineage: dict[str, Any] | None = None):
        """Set up the optimizer, generators and the fixed validation windows.

        Args:
            model: a model with normalization set (``set_normalization``).
            train: sampler over the training episodes, windows of M + N frames.
            val: sampler over the held-out episodes (same window lengths).
            config: training config.
            out_dir: where checkpoints, run.json and TensorBoard go; None: nothing is written.
            lineage: dataset and split facts recorded in every checkpoint.
        """
        if train.config.history != config.history or train.config.forecast != config.forecast:
            raise ModelError(f"the sampler cuts windows of {train.config.history} + {train.config.forecast} frames "
                             f"but the config asks for history {config.history} + forecast {config.forecast}")
        if not bool(model.normalized):
            raise ModelError("the model has no normalization statistics; call `model.set_normalization(...)` first")
        world = distributed.world_size()
        if config.batch_size % world:
            raise ModelError(f"`batch_size` must be a multiple of the {world} processes (it is the effective batch, "
                             f"split evenly over them), got {config.batch_size}; pass another --batch-size")
        if config.val_windows < world:
            raise ModelError(f"`val_windows` must be at least the {world} processes (each scores a share), "
                             f"got {config.val_windows}")
        self.config = config
        self.device = torch.device(config.device)
        self.model = model.to(self.device)
        distributed.broadcast_module_(self.model)  # every rank starts from rank 0's weights
        self.rank_batch_size = config.batch_size // world
        """Windows this process draws per step: ``batch_size / W`` under torchrun, else ``batch_size``."""
        self.train_sampler, self.val_sampler = train, val
        self.optimizer = torch.optim.Adam(model.parameters(), lr=config.lr_at(0), weight_decay=config.weight_decay)
        self.out_dir = Path(out_dir) if out_dir is not None else None
        self.lineage = dict(lineage or {})
        self.iteration = 0
        self.best_val = math.inf
        self.metrics: dict[str, float] = {}
        seed = distributed.rank_seed(config.seed)  # config.seed on rank 0; each rank draws its own windows
        self.sample_gen = torch.Generator(device=self.device).manual_seed(seed)
        self.noise_gen = torch.Generator(device=self.device).manual_seed(seed + 1)
        val_gen = torch.Generator(device=self.device).manual_seed(config.seed + 2)
        self.val_batch = val.sample(config.val_windows, generator=val_gen)
        self._writer = None

    # ------------------------------------------------------------------------------------------ steps
    def train_step(self) -> dict[str, float]:
        """One optimizer step on a fresh batch. Returns the batch's losses and the grad norm.

        Under torchrun each rank draws ``batch_size / W`` windows and the gradients and losses are averaged over ranks.
        """
        cfg, model = self.config, self.model
        model.train()
        batch = self.train_sampler.sample(self.rank_batch_size, generator=self.sample_gen)
        e = model.config.ensemble_size
        weights = None
        if cfg.bootstrap and e > 1:
            rate = torch.ones(e, self.rank_batch_size, device=self.device)
            weights = torch.poisson(rate, generator=self.noise_gen)
        for group in self.optimizer.param_groups:
            group["lr"] = cfg.lr_at(self.iteration)
        with autocast(cfg):
            loss, metrics = forecast_loss(model, batch, cfg, weights=weights, generator=self.noise_gen)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if distributed.active():  # one all-reduce: the mean gradient (and losses) of the effective batch
            distributed.all_reduce_mean_([p.grad for p in model.parameters() if p.grad is not None]
                                         + list(metrics.values()))
        clip = cfg.grad_clip if cfg.grad_clip > 0 else math.inf
        grad_norm = torch.nn.utils.clip_grad_norm_(model.parameters(), clip)
        out = {k: float(v) for k, v in metrics.items()}
        out["grad_norm"] = float(grad_norm)
        if not (math.isfinite(out["loss"]) and math.isfinite(out["grad_norm"])):  # the same on every rank (reduced)
            raise ModelError(f"training stopped at iteration {self.iteration + 1}: the loss is {out['loss']:g} and the "
                             f"gradient norm {out['grad_norm']:g}, not finite numbers (the weights were not updated). "
                             "The data may hold non-finite or huge values (check it with `rwmu-data validate "
                             f"{self.lineage.get('dataset', 'NAME@vN')}`), or the learning rate {cfg.lr:g} is too high "
                             "(--lr)")
        self.optimizer.step()
        self.iteration += 1
        out["lr"] = cfg.lr_at(self.iteration - 1)
        return out

    @torch.no_grad()
    def validate(self, chunk: int = 1024) -> dict[str, float]:
        """Loss and metrics on the fixed validation windows (mean feedback, no bootstrap).

        Under torchrun each rank scores its share of the windows and the sums are all-reduced: every rank
        returns the same metrics.
        """
        cfg, model = self.config, self.model
        model.eval()
        total, count = {}, 0
        vb = self.val_batch
        n = len(vb["start"])
        rank, world = distributed.rank(), distributed.world_size()
        first, end = rank * n // world, (rank + 1) * n // world  # this rank's windows
        m = cfg.history
        abs_err = abs_true = 0.0
        epistemic = 0.0
        for lo in range(first, end, chunk):
            part = {k: v[lo:min(lo + chunk, end)] for k, v in vb.items()}
            with autocast(cfg):
                out = model.forecast(part[STATE_KEY], part[ACTION_KEY], history=m, feedback="mean",
                                     domain=part.get("domain"))
                _, metrics = forecast_loss(model, part, cfg, out=out)
            w = len(part["start"])
            for k, v in metrics.items():
                total[k] = total.get(k, 0.0) + float(v) * w
            pred = model.denormalize_state(out["mean"].mean(dim=0))
            true = part[STATE_KEY][:, m:]
            abs_err += float((pred - true).abs().sum())
            abs_true += float(true.abs().sum())
            epistemic += float(model.epistemic(out["mean"][:, :, -1]).sum())
            count += w
        if distributed.active():  # sum the ranks' shares (the same keys on every rank: same config)
            keys = sorted(total)
            sums = torch.tensor([total[k] for k in keys] + [abs_err, abs_true, epistemic, count],
                                dtype=torch.float64, device=self.device)
            *values, abs_err, abs_true, epistemic, count = distributed.all_reduce_sum(sums).tolist()
            total = dict(zip(keys, values, strict=True))
        result = {k: v / count for k, v in total.items()}
        result["rel_l1"] = abs_err / max(abs_true, 1e-12)  # sum |pred - true| / sum |true| over the forecast
        result["epistemic_last"] = epistemic / count  # mean epistemic uncertainty at the N-th step
        return result

    # ------------------------------------------------------------------------------------------ loop
    def run(self, progress: bool = True) -> dict[str, float]:
        """Train until ``config.iterations``, validating and checkpointing on schedule.

        Returns:
            The last validation metrics (``loss``, ``mse``, ``rel_l1``, ...).
        """
        from tqdm.auto import tqdm

        cfg = self.config
        progress = progress and distributed.is_main()  # rank 0 shows progress
        bar = tqdm(total=cfg.iterations, initial=self.iteration, disable=not progress, desc="world model",
                   unit="it", dynamic_ncols=True)
        t0, done0 = time.perf_counter(), self.iteration
        try:
            while self.iteration < cfg.iterations:
                stats = self.train_step()
                it = self.iteration
                if it % cfg.log_every == 0 or it == cfg.iterations:
                    rate = (it - done0) * cfg.batch_size / max(time.perf_counter() - t0, 1e-9)
                    self._scalars("train", {**stats, "windows_per_s": rate})
                bar.set_postfix(loss=f"{stats['loss']:.4f}", mse=f"{stats['mse']:.4f}", refresh=False)
                bar.update(1)
                last = it == cfg.iterations
                if it % cfg.val_every == 0 or last or not self.metrics:
                    self.metrics = self.validate()
                    self._check_finite_validation()
                    self._scalars("val", self.metrics)
                    if progress:
                        bar.write(f"iteration {it}: val loss {self.metrics['loss']:.4f}, "
                                  f"mse {self.metrics['mse']:.4f}, rel L1 {self.metrics['rel_l1']:.4f}")
                    if self.metrics["loss"] < self.best_val:
                        self.best_val = self.metrics["loss"]
                        self.save("best.pt")
                if it % cfg.checkpoint_every == 0 or last:
                    self.save("last.pt")
        finally:
            bar.close()
            if self._writer is not None:
                self._writer.flush()
        if not self.metrics:
            self.metrics = self.validate()
            self._check_finite_validation()
        return self.metrics

    def _check_finite_validation(self) -> None:
        """A validation loss of nan or inf ends the run: it would be reported as the run's result with exit 0."""
        loss = self.metrics.get("loss", math.nan)
        if not math.isfinite(loss):
            raise ModelError(f"training stopped at iteration {self.iteration}: the validation loss is {loss:g}; the "
                             "held-out episodes may hold non-finite or huge values (check the dataset with `rwmu-data "
                             f"validate {self.lineage.get('dataset', 'NAME@vN')}`), or the model diverged (lower --lr)")

    def _scalars(self, prefix: str, values: dict[str, float]) -> None:
        if self.out_dir is None or not distributed.is_main():
            return
        if self._writer is None:
            from torch.utils.tensorboard import SummaryWriter

            self._writer = SummaryWriter(str(self.out_dir / "tb"))
        for k, v in values.items():
            self._writer.add_scalar(f"{prefix}/{k}", v, self.iteration)

    # ------------------------------------------------------------------------------------------ state
    def checkpoint_payload(self) -> dict[str, Any]:
        return {
            "model_config": self.model.config.to_dict(),
            "train_config": self.config.to_dict(),
            "model": {k: v.detach().cpu() for k, v in self.model.state_dict().items()},
            "optimizer": self.optimizer.state_dict(),
            "iteration": self.iteration,
            "rng": {"sample": self.sample_gen.get_state(), "noise": self.noise_gen.get_state()},
            "best_val": self.best_val,
            "metrics": dict(self.metrics),
            "lineage": self.lineage,
        }

    def save(self, name: str) -> Path | None:
        """Write ``out_dir/name`` (and ``run.json``) atomically; returns the path, or None without out_dir.

        Under torchrun every rank calls it (their generator states are gathered into ``rng["ranks"]``) and
        rank 0 writes; the others return None.
        """
        if self.out_dir is None:
            return None
        ranks_rng = None
        if distributed.active():
            ranks_rng = distributed.all_gather_object({"sample": self.sample_gen.get_state(),
                                                       "noise": self.noise_gen.get_state()})
        if not distributed.is_main():
            return None
        path = self.out_dir / name
        payload = self.checkpoint_payload()
        if ranks_rng is not None:
            payload["rng"]["ranks"] = ranks_rng
        save_checkpoint(path, payload)
        write_json(self.out_dir / "run.json", {
            "model_config": self.model.config.to_dict(), "train_config": self.config.to_dict(),
            "iteration": self.iteration, "best_val": self.best_val, "metrics": self.metrics,
            "lineage": self.lineage})
        return path

    def resume(self, path: str | Path) -> None:
        """Continue from a checkpoint: model, optimizer, iteration, RNG states, best loss.

        Raises:
            ModelError: the checkpoint was trained with another model or training config, or on other data.
        """
        ckpt = load_checkpoint(path, self.device)
        if WorldModelConfig.from_dict(ckpt["model_config"]).to_dict() != self.model.config.to_dict():
            raise ModelError(f"{path} holds a model with config {ckpt['model_config']}, not "
                             f"{self.model.config.to_dict()}; resume with the same model options")
        mine, theirs = self.config.to_dict(), ckpt["train_config"]
        changed = sorted(k for k in mine if k not in RESUMABLE_CHANGES and theirs.get(k) != mine[k])
        if changed:
            diff = ", ".join(f"{k}: {theirs.get(k)!r} -> {mine[k]!r}" for k in changed)
            raise ModelError(f"cannot resume {path} with a different training config ({diff}); only "
                             f"{sorted(RESUMABLE_CHANGES)} may change. Use the original options or a new --out")
        for key in ("dataset", "content_hash"):
            if key in self.lineage and ckpt["lineage"].get(key) != self.lineage[key]:
                raise ModelError(f"{path} was trained on {key} {ckpt['lineage'].get(key)!r}, not "
                                 f"{self.lineage[key]!r}; resume on the same dataset version or use a new --out")
        self.model.load_state_dict(ckpt["model"])
        self.optimizer.load_state_dict(ckpt["optimizer"])
        self.iteration = int(ckpt["iteration"])
        rank, world = distributed.rank(), distributed.world_size()
        ranks_rng = ckpt["rng"].get("ranks") or [ckpt["rng"]]  # every rank's streams; one entry for one process
        if len(ranks_rng) == world or rank == 0:
            self.sample_gen.set_state(ranks_rng[rank]["sample"].cpu())
            self.noise_gen.set_state(ranks_rng[rank]["noise"].cpu())
        else:  # trained on another number of processes: rank r > 0 starts streams of its own
            seed = distributed.rank_seed(self.config.seed, rank, self.iteration)
            self.sample_gen.manual_seed(seed)
            self.noise_gen.manual_seed(seed + 1)
        if len(ranks_rng) != world and distributed.is_main():
            log.warning("%s was trained on %d process(es), resumed on %d: ranks > 0 draw new windows, so the run "
                        "does not replay the uninterrupted one", path, len(ranks_rng), world)
        self.best_val = float(ckpt["best_val"])
        self.metrics = dict(ckpt["metrics"])


@dataclass
class TrainResult:
    """What a training run left: its folder, checkpoints and last validation metrics."""

    out_dir: Path
    best: Path
    last: Path
    metrics: dict[str, float]
    iterations: int
    seconds: float


def build_trainer(frames: Frames, model_config: WorldModelConfig | dict[str, Any], config: TrainConfig, *,
                  out_dir: str | Path | None = None, lineage: dict[str, Any] | None = None,
                  init: str | Path | None = None) -> WorldModelTrainer:
    """Split episodes, build samplers, a seeded model normalized on the training episodes, and the trainer.

    Args:
        frames: the dataset's columns (``read_frames``).
        model_config: a full config, or overrides (e.g. ``{"ensemble_size": 1}``) of one whose widths are
            taken from the data.
        config: training config.
        out_dir: output folder; None writes nothing.
        lineage: dataset facts (``dataset``, ``content_hash``, ...) recorded in checkpoints.
        init: a world-model checkpoint whose weights and normalisation the model starts from (see
            :func:`train_world_model`).
    """
    cols = frames.columns
    for key in (STATE_KEY, ACTION_KEY):
        if key not in cols:
            raise ModelError(f"the dataset has no {key!r} feature (it has {sorted(cols)}); a world model needs "
                             f"{STATE_KEY!r} and {ACTION_KEY!r}")
    if isinstance(model_config, dict):
        dims = {"state_dim": cols[STATE_KEY].shape[1], "action_dim": cols[ACTION_KEY].shape[1],
                "privileged_dim": cols[PRIVILEGED_KEY].shape[1] if PRIVILEGED_KEY in cols else 0}
        model_config = WorldModelConfig(**{**dims, **model_config})
    ep_ids = cols["episode_index"][frames.episode_bounds()[:, 0]]
    if len(ep_ids) < 2 or config.val_fraction == 0:
        log.warning("validating on the training episodes: %d episode(s), val_fraction %s", len(ep_ids),
                    config.val_fraction)
        train_ids = val_ids = ep_ids.tolist()
    else:
        train_pos, val_pos = split_episodes(len(ep_ids), config.val_fraction, config.seed)
        train_ids, val_ids = ep_ids[train_pos].tolist(), ep_ids[val_pos].tolist()
    keys = tuple(k for k in (STATE_KEY, ACTION_KEY, PRIVILEGED_KEY) if k in cols and
                 (k != PRIVILEGED_KEY or model_config.privileged_dim))
    wcfg = WindowConfig(history=config.history, forecast=config.forecast, batch_size=config.batch_size,
                        seed=config.seed, device=config.device, keys=keys, failure_fraction=config.failure_windows,
                        domains=model_config.domains)
    train = WindowSampler(frames, wcfg, episodes=train_ids)
    val = train.subset(val_ids)
    val.config = dataclasses.replace(wcfg, failure_fraction=0.0)  # validation draws windows as they come
    torch.manual_seed(config.seed)
    model = WorldModel(model_config)
    rows = np.flatnonzero(np.isin(cols["episode_index"], train_ids))
    stats = normalization_stats({k: cols[k] for k in keys}, rows, model_config.min_std)
    model.set_normalization(fixed_state_stats(stats, config.normalizer))
    lineage = {**(lineage or {}), "train_episodes": train_ids, "val_episodes": val_ids,
               "train_windows": train.num_windows, "val_windows": val.num_windows, "tools": _tool_versions()}
    trainer = WorldModelTrainer(model, train, val, config, out_dir=out_dir, lineage=lineage)
    if init is not None:
        _init_from(trainer, Path(init))
    return trainer


def train_world_model(dataset: str | Path | Frames, model_config: WorldModelConfig | dict[str, Any],
                      config: TrainConfig, *, out_dir: str | Path, resume: bool = False,
                      lineage: dict[str, Any] | None = None, progress: bool = True,
                      init: str | Path | None = None) -> TrainResult:
    """Train a world model on a dataset folder (or its frames) and write checkpoints to ``out_dir``.

    Args:
        dataset: a LeRobot dataset folder (``Catalog.path(ref)``) or ``Frames``.
        model_config: full config or overrides (see :func:`build_trainer`).
        config: training config.
        out_dir: output folder (created).
        resume: continue from ``out_dir/last.pt``.
        lineage: ``dataset`` (name@vN) and ``content_hash``, recorded and checked on resume.
        progress: show a tqdm bar.
        init: a world-model checkpoint to start from (its weights and normalisation; a fresh optimizer and
            schedule): fine-tuning, e.g. with a longer ``forecast``. Recorded in the lineage as ``init``.

    Raises:
        ModelError: bad configs, nothing to resume, a checkpoint from another config or dataset, or an ``init``
            checkpoint of another model config.
    """
    frames = dataset if isinstance(dataset, Frames) else read_frames(Path(dataset))
    out_dir = Path(out_dir)
    if out_dir.is_dir() and distributed.is_main():
        remove_stale_temporaries(out_dir)  # a run killed (-9) while it wrote a checkpoint left one
    trainer = build_trainer(frames, model_config, config, out_dir=out_dir, lineage=lineage, init=init)
    if resume:
        last = out_dir / "last.pt"
        if not last.is_file():
            raise ModelError(f"--resume: no {last} to continue from; drop --resume to start a new run there")
        trainer.resume(last)
    elif (out_dir / "last.pt").exists():
        raise ModelError(f"{out_dir} already holds a run (last.pt); pass --resume to continue it or choose "
                         "another --out")
    t0 = time.perf_counter()
    metrics = trainer.run(progress=progress)
    distributed.barrier()  # every rank sees rank 0's files before deciding to save (a collective)
    if not (out_dir / "best.pt").exists():  # resumed at its end: nothing new was validated
        trainer.save("best.pt")
    distributed.barrier()  # rank 0's files are complete when any rank returns
    return TrainResult(out_dir=out_dir, best=out_dir / "best.pt", last=out_dir / "last.pt", metrics=metrics,
                       iterations=trainer.iteration, seconds=time.perf_counter() - t0)


def _init_from(trainer: WorldModelTrainer, path: Path) -> None:
    """Load ``path``'s weights and normalisation into the trainer's model; record where they came from.

    A checkpoint without a domain input may start a model with one (``domains``): the GRU's weights on the domain
    one-hot start at zero, so the model starts as the checkpoint and learns what the domain changes.
    """
    ckpt = load_checkpoint(path, trainer.device)
    mine = trainer.model.config.to_dict()
    try:
        theirs_cfg = WorldModelConfig.from_dict(ckpt["model_config"]).to_dict()
    except (KeyError, TypeError, ModelError) as err:
        raise ModelError(f"--init {path}: no readable model_config ({err}); give a `rwmu-train world-model` "
                         "checkpoint") from None
    added_domains = not theirs_cfg["domains"] and mine["domains"]
    if added_domains:
        theirs_cfg["domains"] = mine["domains"]
    if theirs_cfg != mine:
        diff = ", ".join(f"{k}: {theirs_cfg.get(k)!r} -> {v!r}" for k, v in mine.items() if theirs_cfg.get(k) != v)
        raise ModelError(f"--init {path}: its model config differs from this run's ({diff}); fine-tune with the "
                         "same model options (ensemble size, widths) on data of the same layout")
    weights = dict(ckpt["model"])
    if added_domains:
        w = weights["gru.weight_ih_l0"]
        weights["gru.weight_ih_l0"] = torch.cat([w, w.new_zeros(w.shape[0], len(mine["domains"]))], dim=1)
    trainer.model.load_state_dict(weights)
    theirs = ckpt.get("lineage", {})
    trainer.lineage["init"] = {"checkpoint": str(path.resolve()), "dataset": theirs.get("dataset"),
                               "content_hash": theirs.get("content_hash"),
                               "iterations": int(ckpt.get("iteration", 0)),
                               "forecast": ckpt.get("train_config", {}).get("forecast"),
                               "domains_added": list(mine["domains"]) if added_domains else []}
    log.info("initialised from %s (iteration %s)", path, ckpt.get("iteration"))


def _tool_versions() -> dict[str, str]:
    out = {"torch": str(torch.__version__)}
    try:
        out["rwmu"] = metadata.version("rwmu")
    except metadata.PackageNotFoundError:
        out["rwmu"] = "unknown"
    return out
