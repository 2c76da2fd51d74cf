"""``rwmu-train``: world models (RWM / RWM-U) and policies (MOPO-PPO in imagination)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cli.common import add_catalog_arg, fmt_count, run_main

EPILOG = """examples:
  rwmu-train world-model --dataset anymal-real@v1                 RWM-U (B = 5), CPU preset
  rwmu-train world-model --dataset anymal-real@v1 --ensemble 1    RWM (no uncertainty)
  rwmu-train world-model --dataset anymal-mix@v2 --preset paper --device cuda
  rwmu-train world-model --dataset anymal-real@v1 --out runs/wm --resume
"""


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rwmu-train", description=__doc__, epilog=EPILOG,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    w = sub.add_parser("world-model", help="train an RWM / RWM-U world model on a dataset version",
                       description="Autoregressive training (M history + N forecast frames) of a shared-GRU world "
                                   "model with B bootstrap heads. Writes best.pt, last.pt, run.json and TensorBoard "
                                   "scalars (tb/) to --out; --resume continues from last.pt exactly.")
    w.add_argument("--dataset", required=True, metavar="NAME@vN", help="dataset version in the catalog")
    w.add_argument("--ensemble", type=int, default=5, help="heads B: 5 is RWM-U, 1 is RWM (default: %(default)s)")
    w.add_argument("--preset", choices=["cpu", "paper"], default="cpu",
                   help="training preset: cpu (batch 256, lr 1e-3 cosine, 5000 it.) or paper (batch 1024, "
                        "lr 1e-4, 2500 it.) (default: %(default)s)")
    w.add_argument("--iterations", type=int, help="optimizer steps (default: the preset's)")
    w.add_argument("--batch-size", type=int, help="windows per step (default: the preset's)")
    w.add_argument("--history", type=int, help="M, history frames (default: 32)")
    w.add_argument("--forecast", type=int, help="N, forecast frames (default: 8)")
    w.add_argument("--lr", type=float, help="learning rate (default: the preset's)")
    w.add_argument("--loss", choices=["nll", "mse"], help="state loss (default: nll)")
    w.add_argument("--feedback", choices=["mean", "sample"], help="fed back in the forecast (default: mean)")
    w.add_argument("--precision", choices=["auto", "fp32", "bf16"], help="autocast (default: auto)")
    w.add_argument("--val-every", type=int, help="validate every this many iterations (default: the preset's)")
    w.add_argument("--val-windows", type=int, help="fixed validation windows (default: the preset's)")
    w.add_argument("--seed", type=int, help="seed (default: 0)")
    w.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N (default: %(default)s)")
    w.add_argument("--out", type=Path, help="run folder (default: runs/world-model/NAME-vN-bB-PRESET)")
    w.add_argument("--resume", action="store_true", help="continue the run in --out from its last.pt")
    w.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_catalog_arg(w)

    pol = sub.add_parser("policy", help="train a policy with MOPO-PPO in imagination (not yet available)")
    pol.add_argument("args", nargs="*", help="reserved")
    return p


def cmd_world_model(args) -> int:
    import torch

    from rwmu_data.catalog import Catalog
    from rwmu_models.config import TrainConfig
    from rwmu_models.errors import ModelError
    from rwmu_models.train import train_world_model

    if torch.device(args.device).type == "cuda" and not torch.cuda.is_available():
        raise ModelError(f"--device {args.device}: CUDA is not available here; use --device cpu")
    catalog = Catalog(args.catalog)
    ref = catalog.resolve(args.dataset)
    lin = catalog.lineage(ref)
    overrides = {k: v for k, v in {
        "iterations": args.iterations, "batch_size": args.batch_size, "history": args.history,
        "forecast": args.forecast, "lr": args.lr, "loss": args.loss, "feedback": args.feedback,
        "precision": args.precision, "val_every": args.val_every, "val_windows": args.val_windows,
        "seed": args.seed}.items() if v is not None}
    config = TrainConfig.preset(args.preset, device=args.device, **overrides)
    config.val_every = min(config.val_every, config.iterations)
    config.checkpoint_every = min(config.checkpoint_every, config.iterations)
    out = args.out or Path("runs") / "world-model" / f"{ref.name}-v{ref.version}-b{args.ensemble}-{args.preset}"
    kind = "RWM-U" if args.ensemble > 1 else "RWM"
    print(f"{'resuming' if args.resume else 'training'} {kind} (B = {args.ensemble}) on {ref} "
          f"({fmt_count(lin['frames'])} frames, {lin['episodes']} episodes): {config.iterations} iterations of "
          f"{config.batch_size} windows (M {config.history} + N {config.forecast}), {config.resolved_precision()} "
          f"on {config.device}")
    print(f"  checkpoints -> {out} (best.pt, last.pt, run.json, tb/)")
    result = train_world_model(
        catalog.path(ref), {"ensemble_size": args.ensemble}, config, out_dir=out, resume=args.resume,
        lineage={"dataset": str(ref), "content_hash": lin["content_hash"], "profile": lin["profile"]["name"]},
        progress=not args.no_progress)
    m = result.metrics
    print(f"done: {result.iterations} iterations in {result.seconds:.1f} s; final validation loss {m['loss']:.4f} "
          f"(forecast mse {m['mse']:.4g} normalized, rel L1 {m['rel_l1']:.4f})")
    print(f"  best {result.best}")
    print(f"  last {result.last}")
    return 0


def cmd_policy(args) -> int:
    print("rwmu-train policy: not yet available (the MOPO-PPO issue delivers it).", file=sys.stderr)
    return 2


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:  # bare `rwmu-train`: say what exists and what does not yet
        parser.print_usage(sys.stderr)
        print("rwmu-train: choose a command: world-model; policy is not yet available (the MOPO-PPO issue "
              "delivers it).", file=sys.stderr)
        return 2
    return run_main(lambda: {"world-model": cmd_world_model, "policy": cmd_policy}[args.command](args))


if __name__ == "__main__":
    sys.exit(main())
