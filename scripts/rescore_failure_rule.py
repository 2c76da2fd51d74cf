"""Re-score policies under both failure rules of the legged task (issue 32, part 1): what moved when a thigh contact
stopped ending an episode.

Each policy runs ``--episodes`` episodes of 20 s on each ``--domain`` with the same seed under ``paper`` (base
contact or tilt past 70 deg) and ``thigh`` (a thigh contact too, rwmu's rule before the twentieth session); the
table gives the normalized return and the failure rate of both, and the JSON keeps every score.

    python scripts/rescore_failure_rule.py --out results/anymal-velocity/experiments/002/rescore_failure_rule.json
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

from rwmu_rl.behaviour.evaluate import evaluate_policy
from rwmu_rl.behaviour.tiers import shipped_dir

ROOT = Path(__file__).resolve().parents[1]


def default_policies() -> list[Path]:
    """The shipped quadruped tier checkpoints, then the results' BC, IQL and collecting expert."""
    tiers = sorted(shipped_dir().glob("policy_*.pt"))
    results = ROOT / "results" / "anymal-velocity"
    return tiers + [results / n for n in ("bc-re-collected-mix.pt", "iql-re-collected-mix.pt", "collecting-expert.pt")
                    if (results / n).is_file()]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--policy", type=Path, nargs="+", help="policies (default: the shipped tiers, BC, IQL, expert)")
    p.add_argument("--domain", nargs="+", default=["sim", "real"], choices=["sim", "real"])
    p.add_argument("--episodes", type=int, default=64)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--out", type=Path, required=True, help="JSON report")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    rows = []
    print(f"{'policy':<28} {'domain':<5} {'paper: return / falls':>24} {'thigh: return / falls':>24}")
    for policy in args.policy or default_policies():
        for domain in args.domain:
            row = {"policy": str(policy.resolve().relative_to(ROOT)) if policy.resolve().is_relative_to(ROOT)
                   else str(policy), "domain": domain}
            for rule in ("paper", "thigh"):
                t0 = time.perf_counter()
                s = evaluate_policy(policy, domain, args.episodes, args.seed, failure_rule=rule)
                row[rule] = {"normalized_return_mean": s.normalized_return_mean,
                             "normalized_return_std": s.normalized_return_std, "failure_rate": s.failure_rate,
                             "mean_length_s": s.mean_length_s, "wall_s": time.perf_counter() - t0}
            rows.append(row)
            a, b = row["paper"], row["thigh"]
            print(f"{policy.name:<28} {domain:<5} {a['normalized_return_mean']:>14.3f} / {a['failure_rate']:>6.1%} "
                  f"{b['normalized_return_mean']:>14.3f} / {b['failure_rate']:>6.1%}", flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"episodes": args.episodes, "seed": args.seed, "episode_s": 20.0,
                                    "command": "python scripts/rescore_failure_rule.py --out " + str(args.out),
                                    "rows": rows}, indent=2))
    print(f"saved {args.out}")


if __name__ == "__main__":
    main()
