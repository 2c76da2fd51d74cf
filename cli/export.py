"""``rwmu-export``: a policy checkpoint as ONNX or TorchScript for deployment, with its observation layout."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cli.common import finite_numbers, run_main


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rwmu-export", description=__doc__,
                                epilog="example:\n  rwmu-export --policy runs/mopo/policy.pt --format onnx",
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--policy", required=True, type=Path, help="policy checkpoint (.pt, weights only)")
    p.add_argument("--format", default="onnx", choices=["onnx", "torchscript"])
    p.add_argument("--out", type=Path, help="default: the policy's path with .onnx or .ts.pt")
    return finite_numbers(p)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)

    def run() -> None:
        from rwmu_rl.behaviour.export import export_policy

        out = args.out or args.policy.with_suffix(".onnx" if args.format == "onnx" else ".ts.pt")
        path = export_policy(args.policy, out, args.format)
        print(f"exported {path} (layout in {path.name}.json)")

    return run_main(run)


if __name__ == "__main__":
    sys.exit(main())
