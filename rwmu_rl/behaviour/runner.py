"""The one on-policy loop (:func:`run_ppo`) of every PPO training: behaviour policies in MuJoCo
(:mod:`rwmu_rl.behaviour.ppo`) and MOPO-PPO in imagination (:mod:`rwmu_rl.imagination.train`), on rsl_rl's
``OnPolicyRunner`` through its public ``learn`` and ``save``."""

from __future__ import annotations

import functools
import json
import logging
import re
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

from rwmu_data.files import atomic_write, remove_stale_temporaries
from rwmu_rl.behaviour.policy import PPOConfig
from rwmu_rl.errors import PolicyError
from rwmu_rl.policy_io import save_policy

log = logging.getLogger(__name__)


@functools.cache
def _runner_class():
    from rsl_rl.runners import OnPolicyRunner

    class Runner(OnPolicyRunner):
        """rsl_rl's on-policy runner without its own checkpoints (``tb/model_N.pt`` at every save interval and at
        the end of each ``learn``): rwmu writes each policy once (``policy_N.pt``) and the resumable state once
        (:meth:`checkpoint`). Only the public ``save`` hook is overridden."""

        writing = False

        def save(self, path: str, infos: dict | None = None) -> None:
            if self.writing:
                super().save(path, infos)

        def checkpoint(self, path: Path) -> None:
            """The runner state to resume from, written atomically."""
            from rwmu_data.files import atomic_write

            self.writing = True
            try:
                atomic_write(path, lambda tmp: super(Runner, self).save(str(tmp)))
            finally:
                self.writing = False

        def record_hparams(self, hparams: dict, metrics: dict) -> None:
            """Hyperparameters (flattened, as TensorBoard's HPARAMS tab shows them) with the run's final metrics."""
            from torch.utils.tensorboard import SummaryWriter

            flat = {k: v if isinstance(v, (int, float, str, bool)) else json.dumps(v) for k, v in _flatten(hparams)}
            with SummaryWriter(self.logger.log_dir) as w:
                w.add_hparams(flat, {k: v for k, v in metrics.items() if v is not None}, run_name=".")

    return Runner


def make_runner(env, ppo: PPOConfig, save_interval: int, log_dir: Path, device: str):
    """The on-policy runner every PPO loop here uses (behaviour in MuJoCo, MOPO-PPO in imagination)."""
    return _runner_class()(env, ppo.runner_cfg(save_interval), log_dir=str(log_dir), device=device)


def _flatten(d: dict, prefix: str = ""):
    for k, v in d.items():
        if isinstance(v, dict):
            yield from _flatten(v, f"{prefix}{k}/")
        elif v is not None:
            yield f"{prefix}{k}", v


def run_ppo(env, ppo: PPOConfig, out: Path, *, iterations: int, save_interval: int, resume: bool, meta_base: dict,
            records: Callable[[Any, int, int, float], list[dict]],
            final_metrics: Callable[[dict], dict[str, float]],
            on_runner: Callable[[Any, bool], None] | None = None,
            on_fresh_start: Callable[[], None] | None = None,
            before_chunk: Callable[[int], None] | None = None,
            keep_latest: bool = False) -> list[dict]:
    """The one PPO loop of every trainer (behaviour in MuJoCo, MOPO-PPO in imagination): ``save_interval``
    iterations of rsl_rl's ``OnPolicyRunner.learn`` at a time, then curve lines, a policy and a checkpoint.

    Args:
        env: an rsl_rl ``VecEnv``.
        ppo: PPO and network settings.
        out: run folder (exists).
        iterations: PPO iterations in total; a resumed run continues up to this count.
        save_interval: a policy checkpoint every this many iterations.
        resume: continue from ``out/runner_last.pt`` if it exists.
        meta_base: what every policy checkpoint records (task, layout, configs); ``iteration`` is added.
        records: ``(runner, first, last, wall_s)`` -> the curve lines of iterations first+1..last, just learned.
        final_metrics: the last curve line -> the run's final metrics (TensorBoard's HPARAMS tab).
        on_runner: ``(runner, resuming)``, called once the runner exists, before a resumed state loads
            (e.g. a warm start of the actor).
        on_fresh_start: called before iteration 0 of a run that does not resume (e.g. spread the first time-outs).
        before_chunk: called with the iteration each chunk starts at (curricula: penalty scale, reward weights).
        keep_latest: also keep ``out/policy.pt``, the latest policy.

    Returns:
        The whole training curve (a resumed run's earlier lines included).
    """
    out = Path(out)
    remove_stale_temporaries(out)  # a run killed (-9) while it wrote a checkpoint left one
    runner = make_runner(env, ppo, save_interval, out / "tb", str(env.device))
    last = out / "runner_last.pt"
    resuming = resume and last.exists()
    if on_runner is not None:
        on_runner(runner, resuming)
    if resuming:
        _load_runner(runner, last, env.device)
        log.info("resumed from iteration %d", runner.current_learning_iteration)
    curve_path = out / "curve.jsonl"
    curve = _resumed_curve(curve_path, runner.current_learning_iteration)  # a fresh start (0) keeps none
    done_it = runner.current_learning_iteration

    def save(iteration: int) -> None:
        name = out / f"policy_{iteration:05d}.pt"
        save_policy(name, runner.alg.get_policy(), meta_base | {"iteration": iteration})
        if keep_latest:
            from rwmu_data.files import atomic_write

            atomic_write(out / "policy.pt", lambda tmp: shutil.copyfile(name, tmp))

    if done_it == 0:  # the initial policy: the "random" tier
        if on_fresh_start is not None:
            on_fresh_start()
        save(0)
    t0 = time.perf_counter()
    while done_it < iterations:
        chunk = min(save_interval, iterations - done_it)
        if before_chunk is not None:
            before_chunk(done_it)
        _learn(runner, chunk, last)
        first, done_it = done_it, runner.current_learning_iteration + 1
        runner.current_learning_iteration = done_it
        lines = records(runner, first, done_it, time.perf_counter() - t0)
        curve += lines
        with open(curve_path, "a") as f:
            f.writelines(json.dumps(rec) + "\n" for rec in lines)
        save(done_it)
        runner.checkpoint(last)
        if lines:
            log.info("iteration %d: %s", done_it, ", ".join(f"{k} {v:.4g}" for k, v in lines[-1].items()
                                                           if isinstance(v, float)))
    if curve:
        runner.record_hparams(meta_base | {"iterations": iterations}, final_metrics(curve[-1]))
    return curve


def _load_runner(runner, path: Path, device) -> None:
    """Load ``runner_last.pt`` as data (rsl_rl's own load unpickles); a damaged file is a one-line error."""
    try:
        state = torch.load(path, map_location=device, weights_only=True)
        runner.alg.load(state, None, strict=True)
        iteration = int(state["iter"])
    except Exception as e:  # noqa: BLE001 - torch and rsl_rl raise many types for damaged or foreign files
        raise PolicyError(f"--resume: {path} is not a readable PPO checkpoint of this run ({type(e).__name__}: "
                          f"{str(e)[:120]}); restore it, or delete the run folder {path.parent} to start again") \
            from None
    runner.current_learning_iteration = iteration


def _resumed_curve(path: Path, iteration: int) -> list[dict]:
    """The curve of a run that continues from ``iteration`` (0: a fresh start): lines past it, written before a kill
    cut the run short of its checkpoint, are dropped on disk too, so that the curve matches the checkpoint."""
    if not path.exists():
        return []
    lines = path.read_text().splitlines()
    curve = []
    for line in lines:
        try:
            rec = json.loads(line)
        except ValueError:  # a line cut short by the kill
            break
        if not isinstance(rec, dict) or not isinstance(rec.get("iteration"), int) or rec["iteration"] > iteration:
            break
        curve.append(rec)
    if len(curve) != len(lines):
        log.info("%s: %d line(s) past iteration %d (the checkpoint) dropped", path, len(lines) - len(curve), iteration)
        atomic_write(path, lambda tmp: tmp.write_text("".join(json.dumps(r) + "\n" for r in curve)))
    return curve


def _learn(runner, iterations: int, last: Path) -> None:
    """``runner.learn``, stopped with a one-line error when PPO meets nan or inf (a diverged loss, or a world model
    that predicts them): rsl_rl raises a ValueError from its env check, torch a ValueError or RuntimeError from the
    action distribution."""
    def weights_finite() -> bool:
        return all(bool(torch.isfinite(p).all()) for m in (runner.alg.actor, runner.alg.critic) for p in m.parameters())

    error = None
    try:
        runner.learn(iterations)
    except (ValueError, RuntimeError) as e:
        error = e
    finite = weights_finite()
    if finite and error is None:
        return
    if finite and not re.search(r"\b(nan|inf)\b", str(error), re.IGNORECASE):
        raise error
    reason = (str(error)[:160].rstrip(".") if finite else
              "the policy's weights became nan or inf (a loss that was not finite)")
    kept = f"{last} keeps the last saved iteration" if last.exists() else "nothing was saved"
    raise PolicyError(f"PPO training stopped near iteration {runner.current_learning_iteration + 1}: {reason}. "
                      f"{kept}; check the world model and dataset for non-finite values, or lower the learning "
                      "rate") from None


__all__ = ["make_runner", "run_ppo"]
