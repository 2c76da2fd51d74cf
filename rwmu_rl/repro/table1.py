"""``rwmu-repro table1``: offline learners on each behaviour tier's data, scored on the "real" robot.

rwm-u.tex, "Generality across Robotic Environments" (its figure of normalized episodic rewards per environment,
dataset type and learner). For each tier: collect on the task's real domain, train one RWM-U on it, train every
learner (the imagination learners in that world model), score each policy on real at every evaluation seed.
Writes ``table1.json`` (tier x learner: mean and standard error of the normalized return over the seeds, and each
seed) and ``table1.png`` (grouped bars per tier, as the paper lays them out).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

from rwmu_data.files import write_json
from rwmu_rl.errors import ReproError
from rwmu_rl.repro.budgets import TIERS
from rwmu_rl.repro.plan import (
    IMAGINATION_LEARNERS,
    NO_EXPERT,
    ReproConfig,
    collect_step,
    eval_steps,
    has_expert,
    policy_step,
    pyplot,
    seed_scores,
    world_model_step,
    write_figure,
)

log = logging.getLogger(__name__)


@dataclass(kw_only=True)
class Table1Config(ReproConfig):
    """``rwmu-repro table1``'s settings."""

    tiers: tuple[str, ...] | None = None
    """Behaviour tiers, one dataset each; None: the budget's (smoke: expert; else all four)."""
    learners: tuple[str, ...] | None = None
    """``rwmu-train policy --algo`` values; None: the budget's (smoke: bc, mbpo-ppo; else bc iql cql mbpo-ppo
    mopo-ppo)."""

    experiment = "table1"

    def __post_init__(self):
        super().__post_init__()
        from rwmu_rl.policy_presets import ALGORITHMS

        bad = [t for t in self.resolved_tiers if t not in TIERS]
        if bad:
            raise ReproError(f"--tiers {bad[0]!r} is not a tier; choose among {', '.join(TIERS)}")
        bad = [a for a in self.resolved_learners if a not in ALGORITHMS]
        if bad:
            raise ReproError(f"--learners {bad[0]!r} is not a learner; choose among {', '.join(ALGORITHMS)}")
        for name, values in (("--tiers", self.resolved_tiers), ("--learners", self.resolved_learners)):
            if not values or len(set(values)) != len(values):
                raise ReproError(f"{name} must name at least one value, each once, got {list(values)}")

    @property
    def resolved_tiers(self) -> tuple[str, ...]:
        return tuple(self.tiers) if self.tiers is not None else self.settings.tiers

    @property
    def resolved_learners(self) -> tuple[str, ...]:
        return tuple(self.learners) if self.learners is not None else self.settings.learners


def run_table1(c: Table1Config) -> dict:
    """Run (or resume) the experiment and write ``table1.json`` and ``table1.png`` into its folder.

    Returns:
        The table: ``table[tier][learner]`` holds ``mean``, ``sem``, ``failure_rate`` and ``seeds`` (each seed's
        normalized return and score file); for a task without shipped tiers every cell is ``"no expert yet"``.

    Raises:
        ReproError: a step failed (one line naming it and its log).
    """
    out = c.resolved_out
    tiers, learners = c.resolved_tiers, c.resolved_learners
    report = c.header() | {"domain": "real", "metric": "normalized_return_mean", "eval_seeds": list(c.settings.eval_seeds),
                           "eval_episodes": c.settings.eval_episodes, "tiers": list(tiers), "learners": list(learners)}
    if not has_expert(c.task):
        report |= {"status": NO_EXPERT, "table": {t: dict.fromkeys(learners, NO_EXPERT) for t in tiers},
                   "note": f"{c.task} has no shipped behaviour tiers to collect its data with (its behaviour policy "
                           "does not walk yet): nothing was run"}
        write_json(out / "table1.json", report)
        return report
    runner = c.runner()
    table: dict[str, dict] = {}
    for tier in tiers:
        data = runner.run(collect_step(c, "real", tier, c.settings.transitions, c.dataset_name("real", tier))).dataset
        world_model = None
        if any(a in IMAGINATION_LEARNERS for a in learners):
            step = world_model_step(c, data, tier)
            runner.run(step)
            world_model = step.outputs[0]
        table[tier] = {}
        for algo in learners:
            train = policy_step(c, algo, data, world_model, f"{tier}-{algo}")
            runner.run(train)
            evals = eval_steps(c, train.outputs[0], f"{tier}-{algo}")
            for step in evals:
                runner.run(step)
            table[tier][algo] = seed_scores(evals) | {"dataset": data, "policy": train.outputs[0]}
    report |= {"status": "done", "table": table, "figure": str(out / "table1.png")}
    write_json(out / "table1.json", report)
    table1_figure(report, out / "table1.png")
    return report


def table1_figure(report: dict, path: Path) -> Path:
    """Grouped bars: one group per tier, one bar per learner, the s.e. over seeds as error bars."""
    plt = pyplot()
    tiers, learners = report["tiers"], report["learners"]
    fig, ax = plt.subplots(figsize=(1.6 + 1.4 * len(tiers) * max(1, len(learners)) / 3, 3.6))
    width = 0.8 / len(learners)
    for j, algo in enumerate(learners):
        cells = [report["table"][t][algo] for t in tiers]
        means = [cell["mean"] if cell["mean"] is not None else 0.0 for cell in cells]
        errs = [cell["sem"] or 0.0 for cell in cells]
        xs = [i - 0.4 + width * (j + 0.5) for i in range(len(tiers))]
        ax.bar(xs, means, width, yerr=errs, capsize=3, label=algo.upper())
    ax.set_xticks(range(len(tiers)), [t.capitalize() for t in tiers])
    ax.axhline(0.0, color="black", linewidth=0.6)
    ax.set_ylabel("normalized return (real)")
    ax.set_title(f"{report['task']}: offline learners per dataset ({report['budget']} budget, "
                 f"{len(report['eval_seeds'])} seeds)", fontsize=9)
    ax.legend(fontsize=7, ncol=min(5, len(learners)), loc="upper left")
    return write_figure(fig, path)


__all__ = ["Table1Config", "run_table1", "table1_figure"]
