"""Sweeps over ``rwmu-train policy`` settings: one run per point of a grid, each scored on MuJoCo.

The lambda sweep of rwm-u.tex Figure 4 is one such grid (``penalty_lambda``); any setting of a run's ``run.json``
can be swept, alone or crossed with others (``rwmu-train sweep --sweep obs_noise=0.5,1 --lambda 0,1``). For every
point: imagined task reward (before the penalty) and epistemic uncertainty per PPO iteration, and the final
policy's normalized return on the true dynamics (MuJoCo ``sim`` or ``real``). The paper finds an inverted U over
lambda with its best near 1 on its uncertainty scale; lambda's meaning depends on the uncertainty definition
(``uncertainty``), which the report records. Each point is an ordinary ``rwmu-train policy`` run folder (with its
``run.json``), so an interrupted sweep resumes where it stopped::

    OUT/
    ├── lambda0/ lambda0.5/ ...   one run folder per point (policy.pt, curve.jsonl, run.json, ...); with several
    │                             keys, e.g. lambda1-obs_noise0.5/
    ├── sweep.json                per point: its settings, curve (iteration, task reward, penalty, epistemic), score
    └── sweep.png                 reward and uncertainty over iterations per point; score per point
"""

from __future__ import annotations

import itertools
import json
import logging
from collections.abc import Callable
from dataclasses import asdict, replace
from pathlib import Path

from rwmu_data.files import atomic_write, write_json
from rwmu_rl.errors import ImaginationError
from rwmu_rl.policy_training import PolicyTrainConfig, train_policy

log = logging.getLogger(__name__)

FIXED = ("recipe", "algo", "out", "resume", "dataset", "catalog")
"""Settings a sweep does not vary: the recipe and learner are the sweep's own, folders are per point."""


def grid_points(grid: dict[str, list]) -> list[dict]:
    """Every combination of the grid's values, the first key slowest; a clear error for an empty or fixed key.

    Raises:
        ImaginationError: a key with no values or repeated values, or one of :data:`FIXED`.
    """
    if not grid:
        raise ImaginationError("the sweep needs at least one setting to vary, e.g. --lambda 0,1")
    for key, values in grid.items():
        if key in FIXED:
            raise ImaginationError(f"--sweep {key}: a sweep does not vary {', '.join(FIXED)} (run one sweep each)")
        if not values or len({json.dumps(v, default=str) for v in values}) != len(values):
            raise ImaginationError(f"--sweep {key}: the sweep needs distinct values, got {values!r}")
    return [dict(zip(grid, combo, strict=True)) for combo in itertools.product(*grid.values())]


def point_name(point: dict) -> str:
    """The run folder of a point: ``lambda0.5`` for a lambda, ``lambda1-obs_noise0.5`` across keys."""
    def text(value) -> str:
        if isinstance(value, float):
            return f"{value:g}"
        if isinstance(value, (list, tuple)):
            return "_".join(text(v) for v in value)
        return str(value).replace("/", "_")

    return "-".join(("lambda" if k == "penalty_lambda" else k) + text(v) for k, v in point.items())


def sweep(grid: dict[str, list], config_of: Callable[[dict], PolicyTrainConfig], out: str | Path, *,
          domain: str = "real", episodes: int = 32, eval_steps: int | None = None) -> dict:
    """Train (or resume) each point's run in ``out/NAME``, score each policy, write the report and the figure.

    Args:
        grid: setting (a ``run.json`` key) -> its values.
        config_of: a point's run settings (``rwmu-train sweep``: the recipe under ``--config``, ``--set`` and the
            options, the point's values on top). Every point's are built, so validated, before any training.

    Returns:
        The report written to ``out/sweep.json``.
    """
    from rwmu_rl.behaviour.evaluate import evaluate_policy
    from rwmu_rl.behaviour.ppo import load_policy

    out = Path(out)
    points = grid_points(grid)
    names = [point_name(p) for p in points]
    if len(set(names)) != len(names):
        twice = next(n for n in names if names.count(n) > 1)
        raise ImaginationError(f"two points of the sweep share the run folder {twice} (values such as 1 and 1.0); "
                               "give each value once")
    configs = [(point, config_of(point)) for point in points]
    runs = []
    for point, config in configs:
        folder = out / point_name(point)
        resume = (folder / "runner_last.pt").is_file()
        cfg = replace(config, out=folder, resume=resume)
        log.info("%s: %s", folder.name, "resuming" if resume else "training")
        policy = train_policy(cfg, say=log.info)
        curve_file = folder / "curve.jsonl"
        curve = [json.loads(x) for x in curve_file.read_text().splitlines()] if curve_file.is_file() else []
        score = evaluate_policy(policy, domain, episodes=episodes, steps=eval_steps)
        imagined = load_policy(policy).meta.get("imagination") or {}
        runs.append({"name": folder.name, "setting": point, "lambda": cfg.resolved_lambda(), "run": str(folder),
                     "uncertainty": imagined.get("uncertainty"), "score": asdict(score),
                     "curve": [{"iteration": r["iteration"], "task_reward": r["step_reward"] + r["penalty"],
                                "penalty": r["penalty"], "epistemic": r["epistemic"]} for r in curve]})
        log.info("%s: %s", folder.name, score.describe())
    base = configs[0][1]
    num_envs, steps_per_env, iterations = base.resolved_budget()
    pen, ppo, beh = base.penalty, base.ppo, base.behaviour
    report = {"grid": {k: list(v) for k, v in grid.items()},
              "uncertainty": runs[0]["uncertainty"], "penalty_reference": pen.reference,
              "penalty_form": pen.form, "recipe": base.recipe, "algo": base.algo,
              "iterations": iterations, "num_envs": num_envs, "steps_per_env": steps_per_env,
              "world_model": str(base.world_model), "dataset": base.dataset,
              "init_policy": str(ppo.init_policy) if ppo.init_policy is not None else None,
              "task_penalty": {"start": ppo.task_penalty_start, "ramp_iterations": ppo.task_penalty_ramp},
              "penalty_model": None if pen.model is None else str(pen.model),
              "ensemble_with": [str(p) for p in base.imagination.heads.ensemble_with],
              "behaviour_policy": None if beh.policy is None else str(beh.policy),
              "behaviour_weight": beh.weight, "behaviour_form": beh.form,
              "eval": {"domain": domain, "episodes": episodes, "steps": eval_steps}, "runs": runs}
    write_json(out / "sweep.json", report)
    sweep_figure(report, out / "sweep.png")
    return report


def sweep_figure(report: dict, path: str | Path) -> None:
    """Three panels: imagined task reward per step and epistemic uncertainty over iterations (one line per
    point), and the normalized return on the true dynamics per point (mean +- std)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    cmap = plt.get_cmap("viridis")
    runs = report["runs"]
    for i, run in enumerate(runs):
        color = cmap(i / max(len(runs) - 1, 1))
        it = [r["iteration"] for r in run["curve"]]
        axes[0].plot(it, [r["task_reward"] for r in run["curve"]], color=color, label=_label(run))
        axes[1].plot(it, [r["epistemic"] for r in run["curve"]], color=color)
    axes[0].set(xlabel="PPO iteration", ylabel="imagined task reward per step", title="imagination reward")
    values = [r["epistemic"] for run in runs for r in run["curve"] if r["epistemic"] > 0]
    wide = bool(values) and max(values) > 10 * min(values)  # log scale only when it spans a decade
    axes[1].set(xlabel="PPO iteration", ylabel=f"epistemic uncertainty ({report['uncertainty']})",
                title="uncertainty", yscale="log" if wide else "linear")
    axes[0].legend(fontsize=8)
    names = [_label(r) for r in runs]
    mean = [r["score"]["normalized_return_mean"] for r in runs]
    std = [r["score"]["normalized_return_std"] for r in runs]
    axes[2].errorbar(range(len(names)), mean, yerr=std, marker="o", capsize=3)
    axes[2].set_xticks(range(len(names)), names, rotation=30 if len(runs) > 6 else 0, fontsize=8)
    axes[2].set(xlabel=" x ".join("λ" if k == "penalty_lambda" else k for k in report["grid"]),
                ylabel="normalized return", title=f"true dynamics ({report['eval']['domain']})")
    fig.tight_layout()
    atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
    plt.close(fig)


def _label(run: dict) -> str:
    setting = run.get("setting") or {"penalty_lambda": run["lambda"]}
    return ", ".join(("λ" if k == "penalty_lambda" else k) + f" = {v:g}" if isinstance(v, (int, float))
                     else f"{k} = {v}" for k, v in setting.items())


__all__ = ["FIXED", "grid_points", "point_name", "sweep", "sweep_figure"]
