"""``rwmu-repro table2``: MOPO-PPO on sim:real mixtures, scored on "real", against the collecting policy.

rwm-u.tex, "Offline Learning with Real-World Data" (its table of normalized policy performance on ANYmal D with
different data mixtures): 1M:0, 800k:200k, 600k:400k and 400k:600k sim:real transitions, scaled by the budget.
Collects the mixed tier on sim and the expert tier on real (as the README's whole pipeline does; each with a 15%
margin over the most any of the paper's mixtures takes of it, since ingest drops a few frames), mixes each share with
``rwmu-data mix``, trains one RWM-U and one MOPO-PPO (the recipe's defaults) per mixture, scores each on real at
every evaluation seed, and scores the collecting policy (the expert tier) the same way. Writes ``table2.json``
and ``table2.png``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from rwmu_data.counts import fmt_count
from rwmu_data.files import write_json
from rwmu_rl.errors import ReproError
from rwmu_rl.repro.budgets import SIM_SHARES
from rwmu_rl.repro.plan import (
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
from rwmu_rl.repro.steps import Step

MARGIN = 1.15
"""Each domain is collected at this factor over the most a mixture takes of it (the README: 900k sim for 800k)."""

PAPER_SCALE = 1_000_000
"""The paper's transitions per mixture: the labels (``800k:200k``) are at this scale whatever the budget."""


@dataclass(kw_only=True)
class Table2Config(ReproConfig):
    """``rwmu-repro table2``'s settings."""

    sim_shares: tuple[float, ...] | None = None
    """The sim share of each mixture; None: all four of the paper's (1.0, 0.8, 0.6, 0.4), at smoke the first two."""
    algo: str = "mopo-ppo"
    """The learner trained on each mixture."""

    experiment = "table2"

    def __post_init__(self):
        super().__post_init__()
        shares = self.resolved_shares
        if not shares or len(set(shares)) != len(shares) or any(not 0 <= s <= 1 for s in shares):
            raise ReproError(f"--sim-shares must be distinct shares in [0, 1], at least one, got {list(shares)}")

    @property
    def resolved_shares(self) -> tuple[float, ...]:
        if self.sim_shares is not None:
            return tuple(self.sim_shares)
        return SIM_SHARES[:2] if self.budget == "smoke" else SIM_SHARES


def _split(total: int, share: float) -> tuple[int, int]:
    sim = round(total * share)
    return sim, total - sim


def run_table2(c: Table2Config) -> dict:
    """Run (or resume) the experiment; write ``table2.json`` and ``table2.png`` into its folder and return the former.

    Raises:
        ReproError: a step failed.
    """
    out, b = c.resolved_out, c.settings
    total, shares = b.mix_transitions, c.resolved_shares
    report = c.header() | {"domain": "real", "algo": c.algo, "metric": "normalized_return_mean",
                           "eval_seeds": list(b.eval_seeds), "eval_episodes": b.eval_episodes,
                           "transitions_per_mixture": total,
                           "online_model_free_policy": "not run: the paper's tuned-simulator baseline is not part of "
                                                       "this experiment"}
    if not has_expert(c.task):
        report |= {"status": NO_EXPERT, "mixtures": [{"label": _label(s), "result": NO_EXPERT} for s in shares],
                   "collecting_policy": NO_EXPERT,
                   "note": f"{c.task} has no shipped behaviour tiers to collect with (its behaviour policy does not "
                           "walk yet): nothing was run"}
        write_json(out / "table2.json", report)
        return report
    from rwmu_rl.behaviour.tiers import tier_policies

    runner = c.runner()
    # Enough of each domain for every paper mixture (and any share asked), whatever subset this run mixes, so that
    # a later run with more shares finds the same datasets; the amount is in the name all the same.
    n_sim = round(MARGIN * max(_split(total, s)[0] for s in (*SIM_SHARES, *shares)))
    n_real = round(MARGIN * max(_split(total, s)[1] for s in (*SIM_SHARES, *shares)))
    sim = runner.run(collect_step(c, "sim", "mixed", n_sim, c.dataset_name("sim", "mixed", fmt_count(n_sim)))).dataset
    real = runner.run(collect_step(c, "real", "expert", n_real, c.dataset_name("real", "expert", fmt_count(n_real)),
                                   seed=1)).dataset
    mixtures = []
    for share in shares:
        n_sim, n_real = _split(total, share)
        tag = f"{round(10 * share)}-{round(10 * (1 - share))}"
        name = c.dataset_name("mix", tag)
        argv = ["rwmu-data", "mix"]
        if n_sim:
            argv += ["--sim", str(n_sim), "--sim-from", sim]
        if n_real:
            argv += ["--real", str(n_real), "--real-from", real]
        data = runner.run(Step(name=f"mix-{tag}", argv=(*argv, "--seed", "0", "--name", name), dataset=name)).dataset
        wm = world_model_step(c, data, f"mix-{tag}")
        runner.run(wm)
        train = policy_step(c, c.algo, data, wm.outputs[0], f"mix-{tag}-{c.algo}")
        runner.run(train)
        evals = eval_steps(c, train.outputs[0], f"mix-{tag}-{c.algo}")
        for step in evals:
            runner.run(step)
        mixtures.append({"label": _label(share), "sim": n_sim, "real": n_real, "dataset": data,
                         "world_model": wm.outputs[0], "policy": train.outputs[0]} | seed_scores(evals))
    expert = tier_policies("expert", task=c.task)[0]
    evals = eval_steps(c, expert, "collecting-policy")
    for step in evals:
        runner.run(step)
    report |= {"status": "done", "mixtures": mixtures, "collecting_policy": {"policy": expert} | seed_scores(evals),
               "figure": str(out / "table2.png")}
    write_json(out / "table2.json", report)
    table2_figure(report, out / "table2.png")
    return report


def _label(share: float) -> str:
    """``800k:200k``: the mixture at the paper's scale."""
    n_sim, n_real = _split(PAPER_SCALE, share)
    return f"{fmt_count(n_sim)}:{fmt_count(n_real)}"


def table2_figure(report: dict, path: Path) -> Path:
    """One bar per mixture (s.e. over seeds), the collecting policy's score as a dashed line."""
    plt = pyplot()
    rows = report["mixtures"]
    fig, ax = plt.subplots(figsize=(1.5 + 1.1 * len(rows), 3.4))
    xs = list(range(len(rows)))
    ax.bar(xs, [r["mean"] or 0.0 for r in rows], 0.6, yerr=[r["sem"] or 0.0 for r in rows], capsize=3,
           color="#1f3b73", label=report["algo"].upper())
    collecting = report["collecting_policy"]
    if collecting.get("mean") is not None:
        ax.axhline(collecting["mean"], color="grey", linestyle="--", label="collecting policy")
    ax.set_xticks(xs, [f"{r['label']}\nsim:real" for r in rows], fontsize=7)
    ax.set_ylabel("normalized return (real)")
    ax.set_title(f"{report['task']}: data mixtures ({report['budget']} budget)", fontsize=9)
    ax.legend(fontsize=7)
    return write_figure(fig, path)


__all__ = ["Table2Config", "run_table2", "table2_figure"]
