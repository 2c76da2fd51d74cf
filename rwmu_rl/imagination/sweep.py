"""The lambda sweep of rwm-u.tex Figure 4: MOPO-PPO once per penalty weight, on one world model and dataset.

For every lambda: imagined task reward (before the penalty) and epistemic uncertainty per PPO iteration,
and the final policy's normalized return on the true dynamics (MuJoCo ``sim`` or ``real``). The paper
finds an inverted U with its best near lambda = 1 on its uncertainty scale; lambda's meaning depends on the
uncertainty definition (``ImaginationConfig.uncertainty``), which the report records. Each lambda's run is
an ordinary policy run folder, so an interrupted sweep resumes where it stopped::

    OUT/
    ├── lambda0/ lambda0.5/ ...   train_in_imagination run folders (policy.pt, curve.jsonl, ...)
    ├── sweep.json                per lambda: curve (iteration, task reward, penalty, epistemic), score
    └── sweep.png                 reward and uncertainty over iterations per lambda; score over lambda
"""

from __future__ import annotations

import json
import logging
from dataclasses import asdict, replace
from pathlib import Path

from rwmu_data.files import atomic_write, write_json
from rwmu_rl.behaviour.ppo import PPOConfig
from rwmu_rl.imagination.env import ImaginationConfig, ImaginationEnv, ImaginationError
from rwmu_rl.imagination.train import train_in_imagination

log = logging.getLogger(__name__)


def run_dir(out: Path, lam: float) -> Path:
    return Path(out) / f"lambda{lam:g}"


def lambda_sweep(lambdas: list[float], config: ImaginationConfig, ppo: PPOConfig, iterations: int, out: str | Path,
                 *, domain: str = "real", episodes: int = 32, eval_steps: int | None = None,
                 save_interval: int = 50, init_policy: str | Path | None = None, task_penalty_start: float = 1.0,
                 task_penalty_ramp: int = 0) -> dict:
    """Train one MOPO-PPO policy per lambda (resuming runs already in ``out``), score each, write the report.

    ``init_policy`` starts every run's actor from that checkpoint and ``task_penalty_start`` / ``task_penalty_ramp``
    give every run the task-penalty curriculum (``train_in_imagination``'s departures); the config's
    ``behaviour_policy`` applies to every run alike.

    Returns:
        The report written to ``out/sweep.json``.
    """
    from rwmu_rl.behaviour.evaluate import evaluate_policy

    if not lambdas or len(set(lambdas)) != len(lambdas):
        raise ImaginationError(f"the sweep needs distinct lambda values, got {lambdas!r}")
    out = Path(out)
    runs = []
    for lam in lambdas:
        folder = run_dir(out, lam)
        cfg = replace(config, penalty_lambda=float(lam))
        resume = (folder / "runner_last.pt").is_file()
        env = ImaginationEnv(cfg)
        log.info("lambda %g: %s", lam, "resuming" if resume else "training")
        train_in_imagination(cfg, ppo, iterations, folder, save_interval=min(save_interval, max(iterations, 1)),
                             resume=resume, env=env, init_policy=init_policy,
                             task_penalty_start=task_penalty_start, task_penalty_ramp=task_penalty_ramp)
        curve = [json.loads(x) for x in (folder / "curve.jsonl").read_text().splitlines()]
        score = evaluate_policy(folder / "policy.pt", domain, episodes=episodes, steps=eval_steps)
        runs.append({"lambda": float(lam), "run": str(folder), "score": asdict(score),
                     "curve": [{"iteration": r["iteration"], "task_reward": r["step_reward"] + r["penalty"],
                                "penalty": r["penalty"], "epistemic": r["epistemic"]} for r in curve]})
        log.info("lambda %g: %s", lam, score.describe())
    report = {"uncertainty": env.uncertainty,
              "penalty_per_lambda": env.cfg.penalty_unit if env.u_data is None else env.r_max / env.u_data, "penalty_reference": config.penalty_reference,
              "penalty_form": config.penalty_form, "u_reference": env.u_data,
              "iterations": iterations, "num_envs": config.num_envs, "steps_per_env": ppo.num_steps_per_env,
              "world_model": config.world_model, "dataset": config.dataset,
              "init_policy": str(init_policy) if init_policy is not None else None,
              "task_penalty": {"start": task_penalty_start, "ramp_iterations": task_penalty_ramp},
              "penalty_model": config.penalty_model, "ensemble_with": list(config.ensemble_with),
              "behaviour_policy": config.behaviour_policy, "behaviour_weight": config.behaviour_weight,
              "behaviour_form": config.behaviour_form,
              "eval": {"domain": domain, "episodes": episodes, "steps": eval_steps}, "runs": runs}
    write_json(out / "sweep.json", report)
    sweep_figure(report, out / "sweep.png")
    return report


def sweep_figure(report: dict, path: str | Path) -> None:
    """Three panels: imagined task reward per step and epistemic uncertainty over iterations (one line per
    lambda), and the normalized return on the true dynamics over lambda (mean +- std)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    cmap = plt.get_cmap("viridis")
    runs = report["runs"]
    for i, run in enumerate(runs):
        color = cmap(i / max(len(runs) - 1, 1))
        it = [r["iteration"] for r in run["curve"]]
        axes[0].plot(it, [r["task_reward"] for r in run["curve"]], color=color, label=f"λ = {run['lambda']:g}")
        axes[1].plot(it, [r["epistemic"] for r in run["curve"]], color=color)
    axes[0].set(xlabel="PPO iteration", ylabel="imagined task reward per step", title="imagination reward")
    values = [r["epistemic"] for run in runs for r in run["curve"] if r["epistemic"] > 0]
    wide = bool(values) and max(values) > 10 * min(values)  # log scale only when it spans a decade
    axes[1].set(xlabel="PPO iteration", ylabel=f"epistemic uncertainty ({report['uncertainty']})",
                title="uncertainty", yscale="log" if wide else "linear")
    axes[0].legend(fontsize=8)
    lams = [r["lambda"] for r in runs]
    mean = [r["score"]["normalized_return_mean"] for r in runs]
    std = [r["score"]["normalized_return_std"] for r in runs]
    axes[2].errorbar(range(len(lams)), mean, yerr=std, marker="o", capsize=3)
    axes[2].set_xticks(range(len(lams)), [f"{v:g}" for v in lams])
    axes[2].set(xlabel="λ", ylabel="normalized return", title=f"true dynamics ({report['eval']['domain']})")
    fig.tight_layout()
    atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
    plt.close(fig)


__all__ = ["lambda_sweep", "run_dir", "sweep_figure"]
