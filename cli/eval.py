"""``rwmu-eval``: evaluate policies on the MuJoCo robots (sim and real dynamics), and world models on datasets."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cli.common import run_main

EPILOG = """examples:
  rwmu-eval policy --task anymal-velocity --domain real --policy rwmu_rl/behaviour/checkpoints/anymal_expert.pt
"""


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rwmu-eval", description=__doc__, epilog=EPILOG,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    pol = sub.add_parser("policy", help="score a policy: normalized return, failure rate, tracking error",
                         description="Run one episode per env with the policy's mean action. Normalized return = "
                                     "return / the return of perfect tracking at zero penalty over a full episode.")
    pol.add_argument("--task", default="anymal-velocity", choices=["anymal-velocity"])
    pol.add_argument("--domain", default="sim", choices=["sim", "real"], help="sim: nominal MuJoCo; real: the gap")
    pol.add_argument("--policy", required=True, type=Path, help="policy checkpoint (.pt, weights only)")
    pol.add_argument("--episodes", type=int, default=64)
    pol.add_argument("--seed", type=int, default=1)
    pol.add_argument("--out", type=Path, help="JSON file for the score (default: next to the policy)")
    wm = sub.add_parser("world-model", help="autoregressive error and uncertainty of a world model (not yet)")
    wm.add_argument("args", nargs="*")
    return p


def cmd_policy(args) -> None:
    from rwmu_rl.behaviour.evaluate import evaluate_policy, save_score

    score = evaluate_policy(args.policy, args.domain, args.episodes, args.seed)
    print(score.describe())
    out = args.out or args.policy.with_name(f"{args.policy.stem}.{args.domain}.score.json")
    save_score(score, out, str(args.policy))
    print(f"saved {out}")


def cmd_world_model(args) -> int:
    print("rwmu-eval world-model: not yet available (the world-model evaluation lands with issue 4).", file=sys.stderr)
    return 2


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return run_main(lambda: {"policy": cmd_policy, "world-model": cmd_world_model}[args.command](args))


if __name__ == "__main__":
    sys.exit(main())
