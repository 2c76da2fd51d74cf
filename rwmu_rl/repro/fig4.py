"""``rwmu-repro fig4``: the lambda sweep, the true return of MOPO-PPO against its penalty weight.

rwm-u.tex, "Uncertainty-Penalized Imagination" (Figure 4): too small a penalty lets PPO exploit the model, too
large a one keeps the policy from moving; the true return over lambda is an inverted U. Wraps ``rwmu-train sweep``
(one MOPO-PPO run per lambda, each scored on real) on a world model and dataset it makes (the mixed tier on real,
as ``fig3``) or is given, and writes ``fig4.json`` (per lambda: true return, failure rate, the last iteration's
imagined task reward and epistemic uncertainty) and ``fig4.png`` (true return vs lambda).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from rwmu_data.files import write_json
from rwmu_rl.errors import ReproError
from rwmu_rl.repro.fig3 import dataset_and_model
from rwmu_rl.repro.plan import NO_EXPERT, ReproConfig, has_expert, pyplot, write_figure
from rwmu_rl.repro.steps import Step


@dataclass(kw_only=True)
class Fig4Config(ReproConfig):
    """``rwmu-repro fig4``'s settings."""

    world_model: Path | None = None
    """An RWM-U checkpoint to train in; None: train one at the budget."""
    dataset: str | None = None
    """``NAME@vN`` of the start histories (and of the world model's training); None: collect it at the budget."""
    lambdas: tuple[float, ...] | None = None
    """Penalty weights; None: the budget's (smoke 0, 1; else 0, 0.2, 0.5, 1, 2, 5)."""

    experiment = "fig4"

    def __post_init__(self):
        super().__post_init__()
        values = self.resolved_lambdas
        if not values or len(set(values)) != len(values) or any(v < 0 for v in values):
            raise ReproError(f"--lambda must be distinct weights >= 0, at least one, got {list(values)}")

    @property
    def resolved_lambdas(self) -> tuple[float, ...]:
        return tuple(self.lambdas) if self.lambdas is not None else self.settings.lambdas


def sweep_step(c: Fig4Config, world_model: str, dataset: str) -> Step:
    """``rwmu-train sweep`` over the lambdas at the budget, into ``OUT/sweep``."""
    b, folder = c.settings, c.resolved_out / "sweep"
    argv = ["rwmu-train", "sweep", "--lambda", ",".join(f"{v:g}" for v in c.resolved_lambdas),
            "--world-model", world_model, "--dataset", dataset, "--preset", b.policy_preset]
    for option, value in (("--iterations", b.ppo_iterations), ("--num-envs", b.ppo_num_envs),
                          ("--steps-per-env", b.ppo_steps_per_env)):
        if value is not None:
            argv += [option, str(value)]
    argv += ["--domain", "real", "--episodes", str(b.eval_episodes), "--out", str(folder)]
    return Step(name="sweep", argv=tuple(argv), outputs=(str(folder / "sweep.json"),))


def run_fig4(c: Fig4Config) -> dict:
    """Run (or resume) the experiment; write ``fig4.json`` and ``fig4.png`` into its folder and return the former.

    Raises:
        ReproError: a step failed.
    """
    out = c.resolved_out
    report = c.header() | {"lambdas": list(c.resolved_lambdas), "domain": "real"}
    if c.dataset is None and c.world_model is None and not has_expert(c.task):
        report |= {"status": NO_EXPERT, "note": f"{c.task} has no shipped behaviour tiers to collect with: nothing "
                                                "was run; give --dataset and --world-model"}
        write_json(out / "fig4.json", report)
        return report
    runner = c.runner()
    dataset, world_model = dataset_and_model(c, runner, c.world_model, c.dataset)
    step = sweep_step(c, world_model, dataset)
    runner.run(step)
    sweep = json.loads(Path(step.outputs[0]).read_text())
    rows = []
    for run in sorted(sweep["runs"], key=lambda r: r["lambda"]):
        last = run["curve"][-1] if run["curve"] else {}
        score = run["score"]
        rows.append({"lambda": run["lambda"], "normalized_return": score["normalized_return_mean"],
                     "normalized_return_std": score["normalized_return_std"], "episodes": score["episodes"],
                     "failure_rate": score.get("failure_rate"), "imagined_task_reward": last.get("task_reward"),
                     "epistemic": last.get("epistemic"), "policy": str(Path(run["run"]) / "policy.pt")})
    best = max(rows, key=lambda r: r["normalized_return"]) if rows else None
    report |= {"status": "done", "dataset": dataset, "world_model": world_model, "sweep": step.outputs[0],
               "uncertainty": sweep.get("uncertainty"), "runs": rows,
               "best_lambda": best["lambda"] if best else None, "figure": str(out / "fig4.png")}
    write_json(out / "fig4.json", report)
    fig4_figure(report, out / "fig4.png")
    return report


def fig4_figure(report: dict, path: Path) -> Path:
    """True return (mean and std over episodes) at each lambda, evenly spaced (0 has no place on a log axis)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(4.8, 3.4))
    rows = report["runs"]
    xs = list(range(len(rows)))
    ax.errorbar(xs, [r["normalized_return"] for r in rows], yerr=[r["normalized_return_std"] for r in rows],
                marker="o", color="#1f3b73", capsize=3)
    ax.set_xticks(xs, [f"{r['lambda']:g}" for r in rows])
    ax.set_xlabel("uncertainty penalty lambda")
    ax.set_ylabel("normalized return (real)")
    ax.set_title(f"{report['task']}: MOPO-PPO over lambda ({report['budget']} budget)", fontsize=9)
    return write_figure(fig, path)


__all__ = ["Fig4Config", "fig4_figure", "run_fig4", "sweep_step"]
