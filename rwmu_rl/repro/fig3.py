"""``rwmu-repro fig3``: does the world model's epistemic uncertainty follow its error over a long rollout?

rwm-u.tex, "Autoregressive Uncertainty Estimation" (Figure 3): from 32 logged history frames the model predicts a
long horizon feeding back its own predictions; the error grows, and the epistemic uncertainty should grow with it
while the aleatoric one stays low. Collects a real dataset of the mixed tier and trains RWM-U on it unless given
``--dataset`` / ``--world-model``, runs ``rwmu-eval world-model`` and writes ``fig3.json`` (error, epistemic and
aleatoric per step; their Spearman over all (rollout, step) pairs and per rollout) and ``fig3.png``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from rwmu_data.files import write_json
from rwmu_rl.errors import ReproError
from rwmu_rl.repro.plan import (
    NO_EXPERT,
    ReproConfig,
    collect_step,
    has_expert,
    mean_sem,
    pyplot,
    world_model_step,
    write_figure,
)
from rwmu_rl.repro.steps import Step

HISTORY = 32
"""M: the logged frames before the forecast (the paper's 32)."""


@dataclass(kw_only=True)
class Fig3Config(ReproConfig):
    """``rwmu-repro fig3``'s settings."""

    world_model: Path | None = None
    """A trained world model to evaluate; None: train one at the budget."""
    dataset: str | None = None
    """``NAME@vN`` to evaluate on (and train on); None: collect the mixed tier on real at the budget."""
    horizon: int | None = None
    """Predicted steps after the history; None: the budget's (smoke 40, else 200)."""

    experiment = "fig3"

    def __post_init__(self):
        super().__post_init__()
        if self.horizon is not None and self.horizon < 1:
            raise ReproError(f"--horizon must be >= 1, got {self.horizon}")

    @property
    def resolved_horizon(self) -> int:
        return self.horizon if self.horizon is not None else self.settings.horizon


def dataset_and_model(c: ReproConfig, runner, world_model: Path | None, dataset: str | None) -> tuple[str, str]:
    """The dataset and world model an experiment runs on: given, or collected (mixed tier, real) and trained."""
    if dataset is None:
        dataset = runner.run(collect_step(c, "real", "mixed", c.settings.transitions,
                                          c.dataset_name("real", "mixed"))).dataset
    if world_model is None:
        step = world_model_step(c, dataset, "mixed")
        runner.run(step)
        world_model = step.outputs[0]
    return dataset, str(world_model)


def run_fig3(c: Fig3Config) -> dict:
    """Run (or resume) the experiment; write ``fig3.json`` and ``fig3.png`` into its folder and return the former.

    Raises:
        ReproError: a step failed, or the report holds no noise-free result.
    """
    out = c.resolved_out
    report = c.header() | {"history": HISTORY, "horizon": c.resolved_horizon}
    if c.dataset is None and c.world_model is None and not has_expert(c.task):
        report |= {"status": NO_EXPERT, "note": f"{c.task} has no shipped behaviour tiers to collect with: nothing "
                                                "was run; give --dataset and --world-model"}
        write_json(out / "fig3.json", report)
        return report
    runner = c.runner()
    dataset, world_model = dataset_and_model(c, runner, c.world_model, c.dataset)
    folder = out / "world-model-eval"
    runner.run(Step(name="eval-world-model", outputs=(str(folder / "report.json"),),
                    argv=("rwmu-eval", "world-model", "--world-model", world_model, "--dataset", dataset,
                          "--history", str(HISTORY), "--horizon", str(c.resolved_horizon), "--out", str(folder))))
    wm = json.loads((folder / "report.json").read_text())
    report |= {"status": "done", "dataset": dataset, "world_model": world_model, "report": str(folder / "report.json"),
               "figure": str(out / "fig3.png")} | summarize(wm)
    write_json(out / "fig3.json", report)
    fig3_figure(report, wm.get("example"), out / "fig3.png")
    return report


def summarize(wm: dict) -> dict:
    """Figure 3's numbers from a ``rwmu-eval world-model`` report: the noise-free result's group ``all``.

    Raises:
        ReproError: the report has no noise-free result.
    """
    clean = next((r for r in wm["results"] if r["noise_std"] == 0), None)
    if clean is None:
        raise ReproError("the world-model report has no noise-free result (noise_std 0): rerun rwmu-eval world-model")
    per = clean.get("per_rollout_spearman")
    found = [v for v in per or [] if v is not None]
    mean, sem = mean_sem(found)
    return {"steps": wm["steps"], "num_starts": wm["num_starts"], "uncertainty": wm["uncertainty"],
            "error": clean["error"]["all"], "epistemic": clean["epistemic"]["all"],
            "aleatoric": clean["aleatoric"]["all"], "rel_l1": clean["rel_l1"]["all"],
            "correlation": clean["correlation"]["all"],
            "per_rollout_spearman": {
                "values": per, "mean": mean, "sem": sem,
                "median": sorted(found)[len(found) // 2] if found else None,
                "positive_share": sum(v > 0 for v in found) / len(found) if found else None,
                "note": None if per is not None else "the report predates per-rollout correlations: rerun the "
                                                     "eval-world-model step (delete its report.json)"}}


def fig3_figure(report: dict, example: dict | None, path: Path) -> Path:
    """Left: one rollout's truth (solid) and prediction (dashed) from t = 32; right: error and uncertainties."""
    plt = pyplot()
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 3.6))
    if example:
        m = example["history"]
        for k, name in enumerate(example["dims"]):
            truth = [row[k] for row in example["truth"]]
            pred = [row[k] for row in example["pred"]]
            line, = left.plot(range(len(truth)), truth, linewidth=1.0, label=name)
            left.plot(range(m, m + len(pred)), pred, "--", color=line.get_color(), linewidth=1.0)
        left.axvline(m, color="grey", linewidth=0.6)
        left.legend(fontsize=6)
    left.set_xlabel("step")
    left.set_title("autoregressive prediction (dashed) vs truth", fontsize=9)
    steps = [HISTORY + s for s in report["steps"]]
    right.plot(steps, report["error"], color="grey", label="prediction error")
    right.plot(steps, report["epistemic"], color="#1f3b73", label="epistemic")
    right.plot(steps, report["aleatoric"], color="#7fb2e5", label="aleatoric")
    right.set_xlabel("step")
    right.set_yscale("log")
    rho = report["per_rollout_spearman"]
    overall = report["correlation"].get("spearman")
    right.set_title(f"Spearman {_fmt(overall)} overall, per rollout mean {_fmt(rho['mean'])} "
                    f"(n = {report['num_starts']})", fontsize=9)
    right.legend(fontsize=7)
    return write_figure(fig, path)


def _fmt(v: float | None) -> str:
    return "n/a" if v is None else f"{v:.2f}"


__all__ = ["Fig3Config", "dataset_and_model", "fig3_figure", "run_fig3", "summarize"]
