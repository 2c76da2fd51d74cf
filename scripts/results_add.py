"""List a report, figure or model file kept in ``results/<task>/`` in its manifest (``results.json``).

    python scripts/results_add.py --task anymal-velocity --file experiments/003/diagnose-1500.json \\
        --id exp003-diagnose-1500 --role experiment --title "..." --docs docs/experiments/003-training-history-data.md

Then ``rwmu-eval results --write-readme``. Policies are added by ``scripts/results_table.py``, which scores them.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rwmu_rl.results import ROLES, add_file


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", required=True)
    p.add_argument("--file", required=True, help="path inside results/TASK/")
    p.add_argument("--id", required=True)
    p.add_argument("--role", required=True, choices=[r for r in ROLES if r != "policy"])
    p.add_argument("--title", required=True)
    p.add_argument("--docs")
    p.add_argument("--command")
    p.add_argument("--notes")
    p.add_argument("--results", type=Path, default=Path("results"))
    a = p.parse_args()
    entry = add_file(a.results / a.task, a.file, id=a.id, role=a.role, title=a.title, docs=a.docs,
                     command=a.command, notes=a.notes)
    print(f"listed {entry['id']}: {a.results / a.task / entry['file']} ({entry['sha256'][:12]})")


if __name__ == "__main__":
    main()
