"""The gate's rank correlation on the subsets a choice is made among, from `rwmu-eval imagination --json` reports.

A Spearman over policies that range from falling every episode to walking is carried by the falls: any model that
sees a random policy fall ranks it last. What decides a PPO run is the order among the walkers, so each report is
also ranked over the policies whose true fall rate is at most ``--walker-falls`` (default 0.5), and over the
issue's gate set (the shipped behaviour checkpoints and the random policy). Printed per report: Spearman and the
largest fall-rate gap over each subset, with the number of policies in it.

    python experiments/sessions-01-20/gate_subsets.py runs/gate_base.json runs/gate_domain_real.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from rwmu_models.evaluate import spearman


def subsets(rows: list[dict], walker_falls: float) -> dict[str, list[dict]]:
    """Named subsets of a report's rows (each with a ``true`` entry)."""
    return {
        "all": rows,
        "walkers": [r for r in rows if r["true"]["failure_rate"] <= walker_falls],
        "behaviour checkpoints + random": [r for r in rows if "behaviour/checkpoints/" in r["policy"]
                                           or r["policy"].startswith("random:")],
        "offline learners": [r for r in rows if "behaviour/checkpoints/" not in r["policy"]
                             and not r["policy"].startswith("random:")],
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("reports", type=Path, nargs="+", help="gate reports written with --compare or --true-from")
    p.add_argument("--walker-falls", type=float, default=0.5,
                   help="largest true fall rate of a 'walker' (default: %(default)s)")
    args = p.parse_args()
    for path in args.reports:
        report = json.loads(path.read_text())
        rows = [r for r in report["policies"] if "true" in r]
        if not rows:
            print(f"{path}: no policy has a true score; write it with --compare or --true-from")
            continue
        print(f"{path} (world model {report.get('world_model')}, imagined as {report.get('imagine_domain', '-')})")
        for name, part in subsets(rows, args.walker_falls).items():
            if len(part) < 2:
                continue
            rho = spearman([r["normalized_return"] for r in part], [r["true"]["normalized_return"] for r in part])
            gap = max(abs(r["failure_rate"] - r["true"]["failure_rate"]) for r in part)
            print(f"  {name:<32} n = {len(part):>2}  Spearman {'n/a' if rho is None else f'{rho:6.3f}'}  "
                  f"largest fall gap {100 * gap:5.1f} points")


if __name__ == "__main__":
    main()
