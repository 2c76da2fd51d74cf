"""``rwmu-repro``: one command per paper experiment (Table 1, Figures 3 and 4, Table 2), each step one of our
commands in a subprocess, recorded in ``commands.json`` and resumable (:mod:`rwmu_rl.repro.steps`)."""

from rwmu_rl.repro.budgets import BUDGETS, EXPERIMENTS, ReproBudget, budget
from rwmu_rl.repro.fig3 import Fig3Config, run_fig3
from rwmu_rl.repro.fig4 import Fig4Config, run_fig4
from rwmu_rl.repro.plan import NO_EXPERT, ReproConfig, mean_sem
from rwmu_rl.repro.steps import Step, StepResult, StepRunner
from rwmu_rl.repro.table1 import Table1Config, run_table1
from rwmu_rl.repro.table2 import Table2Config, run_table2

__all__ = ["BUDGETS", "EXPERIMENTS", "NO_EXPERT", "Fig3Config", "Fig4Config", "ReproBudget", "ReproConfig", "Step",
           "StepResult", "StepRunner", "Table1Config", "Table2Config", "budget", "mean_sem", "run_fig3", "run_fig4",
           "run_table1", "run_table2"]
