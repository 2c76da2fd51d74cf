"""What every ``rwmu-repro`` experiment shares: its config, dataset names, and the steps it builds from our commands.

Each ``*_step`` function returns the :class:`~rwmu_rl.repro.steps.Step` of one command at a budget's settings;
the experiments (one module each) put them in order and read their outputs.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from rwmu_rl.errors import ReproError
from rwmu_rl.repro.budgets import BUDGETS, ReproBudget, budget
from rwmu_rl.repro.steps import Step, StepRunner

NO_EXPERT = "no expert yet"
"""A task without shipped behaviour tiers (the humanoid): nothing to collect its data with, so no row is run."""

IMAGINATION_LEARNERS = ("mopo-ppo", "mbpo-ppo", "mopo", "mbpo")
"""Learners that train in a world model (the others learn from the dataset alone)."""
PPO_LEARNERS = ("mopo-ppo", "mbpo-ppo")
"""Learners whose runs resume part-way (``rwmu-train policy --resume`` from ``runner_last.pt``)."""


@dataclass(kw_only=True)
class ReproConfig:
    """The settings every experiment has."""

    task: str = "anymal-velocity"
    """Robot and task (``rwmu_rl.tasks.registry.TASKS``)."""
    budget: Literal["smoke", "cpu", "paper"] = "smoke"
    """Named budget (:data:`~rwmu_rl.repro.budgets.BUDGETS`)."""
    out: Path | None = None
    """Experiment folder; None: ``runs/repro/<task>/<experiment>/`` at smoke, else ``results/<task>/<experiment>/``."""
    catalog: Path | None = None
    """Catalog folder passed to every command; None: theirs ($RWMU_CATALOG, else the default)."""

    experiment = "experiment"
    """The subcommand's name (a class attribute of each experiment's config)."""

    def __post_init__(self):
        from rwmu_rl.tasks.registry import TASKS

        if self.task not in TASKS:
            raise ReproError(f"--task {self.task!r} is not a task; choose one of {', '.join(TASKS)}")
        budget(self.budget)  # raises on an unknown name

    @property
    def settings(self) -> ReproBudget:
        return BUDGETS[self.budget]

    @property
    def resolved_out(self) -> Path:
        if self.out is not None:
            return Path(self.out)
        root = Path("runs/repro") if self.budget == "smoke" else Path("results")
        return root / self.task / self.experiment

    def runner(self) -> StepRunner:
        return StepRunner(out=self.resolved_out, experiment=self.experiment, catalog=self.catalog,
                          settings={"task": self.task, "budget": self.budget, "budget_settings": self.settings.as_dict()})

    def dataset_name(self, *parts: str) -> str:
        """Deterministic: ``repro-TASK-EXPERIMENT-BUDGET-PARTS``, so that a rerun finds what an earlier run made."""
        return "-".join(("repro", self.task, self.experiment, self.budget, *parts))

    def header(self) -> dict:
        """The keys every experiment's JSON starts with."""
        return {"experiment": self.experiment, "task": self.task, "budget": self.budget,
                "budget_settings": self.settings.as_dict(), "commands": str(self.resolved_out / "commands.json")}


def has_expert(task: str) -> bool:
    """Whether ``task`` has shipped behaviour tiers to collect with (the humanoid has none yet)."""
    from rwmu_rl.behaviour.tiers import shipped_dir

    return (shipped_dir(task) / "tiers.json").is_file()


def collect_step(c: ReproConfig, domain: str, tier: str, transitions: int, name: str, *, seed: int = 0) -> Step:
    """``rwmu-data collect`` on ``domain`` with the task's shipped ``tier``, ingested as ``name``."""
    logs = c.resolved_out / "mcap" / f"{domain}-{tier}"
    return Step(name=f"collect-{domain}-{tier}", dataset=name,
                argv=("rwmu-data", "collect", "--task", c.task, "--tier", tier, "--domain", domain, "--transitions",
                      str(transitions), "--num-envs", str(c.settings.collect_envs), "--seed", str(seed), "--out",
                      str(logs), "--ingest", name))


def world_model_step(c: ReproConfig, dataset: str, folder: str) -> Step:
    """``rwmu-train world-model`` (RWM-U, B = 5) on ``dataset`` at the budget, into ``OUT/world-models/FOLDER``."""
    b, out = c.settings, c.resolved_out / "world-models" / folder
    argv = ["rwmu-train", "world-model", "--dataset", dataset, "--preset", b.world_model_preset]
    if b.world_model_iterations is not None:
        argv += ["--iterations", str(b.world_model_iterations), "--val-every", str(b.world_model_iterations)]
    for option, value in (("--batch-size", b.world_model_batch_size), ("--val-windows", b.world_model_val_windows)):
        if value is not None:
            argv += [option, str(value)]
    argv += ["--no-progress", "--out", str(out)]
    return Step(name=f"world-model-{folder}", argv=tuple(argv), outputs=(str(out / "best.pt"),),
                resume_from=str(out / "last.pt"))


def policy_step(c: ReproConfig, algo: str, dataset: str, world_model: str | None, folder: str) -> Step:
    """``rwmu-train policy --algo ALGO`` with the recipe's defaults at the budget, into ``OUT/policies/FOLDER``."""
    b, out = c.settings, c.resolved_out / "policies" / folder
    argv = ["rwmu-train", "policy", "--algo", algo, "--dataset", dataset, "--preset", b.policy_preset]
    if algo in IMAGINATION_LEARNERS:
        if world_model is None:
            raise ReproError(f"--algo {algo} trains in a world model, and none was planned for {folder}")
        argv += ["--world-model", world_model]
        for option, value in (("--iterations", b.ppo_iterations), ("--num-envs", b.ppo_num_envs),
                              ("--steps-per-env", b.ppo_steps_per_env)):
            if value is not None:
                argv += [option, str(value)]
    elif b.gradient_steps is not None:
        argv += ["--gradient-steps", str(b.gradient_steps)]
    argv += ["--out", str(out)]
    resume = str(out / "runner_last.pt") if algo in PPO_LEARNERS else None  # PPO's --resume; the others restart
    return Step(name=f"policy-{folder}", argv=tuple(argv), outputs=(str(out / "policy.pt"),), resume_from=resume)


def eval_steps(c: ReproConfig, policy: str, folder: str, domain: str = "real") -> list[Step]:
    """``rwmu-eval policy`` on ``domain`` once per evaluation seed, scores to ``OUT/scores/FOLDER-seedS.json``."""
    b, steps = c.settings, []
    for seed in b.eval_seeds:
        out = c.resolved_out / "scores" / f"{folder}-seed{seed}.json"
        steps.append(Step(name=f"eval-{folder}-seed{seed}", outputs=(str(out),),
                          argv=("rwmu-eval", "policy", "--task", c.task, "--domain", domain, "--policy", policy,
                                "--episodes", str(b.eval_episodes), "--seed", str(seed), "--out", str(out))))
    return steps


def mean_sem(values: list[float]) -> tuple[float | None, float | None]:
    """Mean and standard error of the mean (sample std / sqrt n); None where undefined (no value, or one for s.e.).

    For 0.2, 0.4, 0.6: mean 0.4, sample std sqrt(((-0.2)^2 + 0 + 0.2^2) / 2) = 0.2, s.e. 0.2 / sqrt 3 = 0.11547.
    """
    vals = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    if not vals:
        return None, None
    mean = sum(vals) / len(vals)
    if len(vals) < 2:
        return mean, None
    std = math.sqrt(sum((v - mean) ** 2 for v in vals) / (len(vals) - 1))
    return mean, std / math.sqrt(len(vals))


def seed_scores(steps: list[Step]) -> dict:
    """The scores of one policy's evaluation steps: mean and s.e. of the normalized return over seeds, each seed."""
    seeds = []
    for step in steps:
        path = Path(step.outputs[0])
        score = json.loads(path.read_text())
        seed = int(step.argv[step.argv.index("--seed") + 1])
        seeds.append({"seed": seed, "normalized_return": score["normalized_return_mean"],
                      "normalized_return_std": score["normalized_return_std"], "episodes": score["episodes"],
                      "failure_rate": score.get("failure_rate"), "score": str(path)})
    mean, sem = mean_sem([s["normalized_return"] for s in seeds])
    falls = [s["failure_rate"] for s in seeds if s["failure_rate"] is not None]
    return {"mean": mean, "sem": sem, "failure_rate": mean_sem(falls)[0] if falls else None, "seeds": seeds}


def write_figure(fig, path: Path) -> Path:
    """Save a matplotlib figure to ``path`` (a temporary name renamed into place) and close it."""
    import matplotlib.pyplot as plt

    from rwmu_data.files import atomic_write

    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=120, bbox_inches="tight", format="png"))
    plt.close(fig)
    return path


def pyplot():
    """matplotlib's pyplot on the Agg backend (files only, no display)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


__all__ = ["IMAGINATION_LEARNERS", "NO_EXPERT", "ReproConfig", "collect_step", "eval_steps", "has_expert", "mean_sem",
           "policy_step", "pyplot", "seed_scores", "world_model_step", "write_figure"]
