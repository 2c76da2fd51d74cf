"""Score trained policies on their "real" robot and write results/TASK/results.json (+ weights).

Usage (after the runs of docs/results/quadruped.md):
    python bench/results_table.py --world-model runs/wm/mix-cpu/best.pt --dataset anymal-mix@v1 \
        --row MOPO-PPO=runs/policy/mopo/policy.pt:1830 --row BC=runs/policy/bc/policy.pt:40 ...

Each --row is ALGO=POLICY[:TRAIN_WALL_S]. Every policy is scored with ``rwmu-eval policy``'s function on
"real", 64 episodes of the task's length, seed 1; the policy and the world model are copied (weights only) beside
the table in --out (default results/anymal-velocity; the arm's: --out results/reach-franka).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import re
from pathlib import Path

import torch

from rwmu_data.catalog import Catalog
from rwmu_models.checkpoint import load_checkpoint, save_checkpoint
from rwmu_rl.behaviour.evaluate import evaluate_policy


def _copy_relative(src: Path, dst: Path) -> None:
    """Copy a policy checkpoint, its metadata's absolute paths made relative to the repository (the weights and
    their sha256 unchanged)."""
    blob = torch.load(src, weights_only=True)
    root = str(Path.cwd().resolve()) + "/"
    blob["meta"] = blob["meta"].replace(root, "")
    torch.save(blob, dst)


def _relative(obj, root: str):
    """``obj`` (a checkpoint's lineage or config) with every string's repository prefix ``root`` removed."""
    if isinstance(obj, dict):
        return {k: _relative(v, root) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(_relative(v, root) for v in obj)
    return obj.replace(root, "") if isinstance(obj, str) else obj


def _file_stem(algo: str) -> str:
    """The row's checkpoint name: its algo in lower-case words; a long one (a file name holds 255 bytes) is cut and
    ends on a hash of the whole, so that two long rows never share a file."""
    stem = re.sub(r"[^a-z0-9]+", "-", algo.lower()).strip("-")
    if len(stem) <= 240:
        return stem
    return stem[:200].rstrip("-") + "-" + hashlib.sha256(algo.encode()).hexdigest()[:12]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--world-model", type=Path, required=True)
    p.add_argument("--dataset", required=True)
    p.add_argument("--catalog", type=Path)
    p.add_argument("--row", action="append", required=True, metavar="ALGO=POLICY[:WALL_S]")
    p.add_argument("--episodes", type=int, default=64)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--wm-name", default="world_model.pt", help="file name of the world model's copy in results/")
    p.add_argument("--out", type=Path, default=Path("results/anymal-velocity"), help="results folder of the task")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    catalog = Catalog(args.catalog)
    ref = catalog.resolve(args.dataset)
    content = catalog.lineage(ref)["content_hash"]
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    ckpt = load_checkpoint(args.world_model)
    wm_out = out / args.wm_name
    root = str(Path.cwd().resolve()) + "/"
    save_checkpoint(wm_out, {k: ckpt[k] if k == "model" else _relative(ckpt[k], root)
                             for k in ("model_config", "train_config", "model", "lineage", "metrics", "iteration")
                             if k in ckpt})
    path = out / "results.json"
    rows = json.loads(path.read_text()) if path.exists() else []
    for spec in args.row:
        algo, rest = spec.split("=", 1)
        policy, _, wall = rest.partition(":")
        uses_wm = "PPO" in algo.upper() or algo.upper() in ("MOPO", "MBPO")
        dst = out / (_file_stem(algo) + ".pt")
        _copy_relative(Path(policy), dst)
        score = evaluate_policy(dst, "real", args.episodes, args.seed)
        print(f"{algo}: {score.describe()}")
        rows = [r for r in rows if r["algo"] != algo] + [{
            "algo": algo, "policy": str(dst), "world_model": str(wm_out) if uses_wm else None,
            "dataset": {"ref": str(ref), "content_hash": content}, "score_mean": round(score.normalized_return_mean, 4),
            "score_std": round(score.normalized_return_std, 4),
            "failure_rate": round(getattr(score, "failure_rate", 0.0), 4),  # the arm's episodes only time out
            **({"tracking_error_mps": round(score.lin_vel_error_mps, 4)} if hasattr(score, "lin_vel_error_mps") else
               {"final_position_error_m": round(score.final_position_error_m, 4),
                "final_orientation_error_rad": round(score.final_orientation_error_rad, 4)}),
            "episodes": score.episodes,
            "eval_seed": args.seed, "train_wall_s": float(wall) if wall else None}]
        path.write_text(json.dumps(rows, indent=2) + "\n")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
