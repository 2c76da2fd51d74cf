"""Score a trained policy on its "real" robot and add it to results/TASK/results.json (the manifest of
``rwmu_rl.results``), its weights and its world model's copied beside it.

Usage (after the runs of docs/results/quadruped.md):
    python scripts/results_table.py --id mopo-ppo-paper --policy runs/policy/mopo/policy.pt --algo mopo-ppo \
        --title "MOPO-PPO, --recipe paper" --recipe paper --world-model runs/wm/mix-cpu/best.pt \
        --wm-id world-model-mix --dataset anymal-mix@v1 --train-wall-s 1830 --command "rwmu-train policy ..."

The policy is scored with ``rwmu-eval policy``'s function on "real", 64 episodes of the task's length, at each of
``--seeds`` (default: 1), under the task's failure rule (the paper's for the legged robots); over several seeds the
scores are means over the seeds, with the standard error of the normalized return. An entry with the same id is
replaced; the manifest and results/README.md are rewritten through a temporary file.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from rwmu_data.catalog import Catalog
from rwmu_models.checkpoint import load_checkpoint, save_checkpoint
from rwmu_rl.behaviour.evaluate import evaluate_policy
from rwmu_rl.repro.plan import mean_sem
from rwmu_rl.results import ALGOS, SCHEMA, config_hash, load_manifest, render_readme, sha256_file, write_manifest


def _relative(obj, root: str):
    """``obj`` (a checkpoint's lineage or config) with every string's repository prefix ``root`` removed."""
    if isinstance(obj, dict):
        return {k: _relative(v, root) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(_relative(v, root) for v in obj)
    return obj.replace(root, "") if isinstance(obj, str) else obj


def _write(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    tmp.replace(path)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--id", required=True, help="the entry's short canonical name, also its file's stem")
    p.add_argument("--policy", type=Path, required=True)
    p.add_argument("--algo", choices=ALGOS, required=True)
    p.add_argument("--title", required=True, help="what the row is, in words")
    p.add_argument("--recipe", help="the --recipe it was trained with (default: none)")
    p.add_argument("--departure", action="store_true", help="its settings are in neither rwm-u.tex nor the authors' code")
    p.add_argument("--headline", action="store_true", help="the README's row for its algo and recipe")
    p.add_argument("--world-model", type=Path, help="the world model it trained in (copied, weights only)")
    p.add_argument("--wm-id", help="with --world-model: its entry's id (default: world-model)")
    p.add_argument("--dataset", required=True, help="the dataset version it trained on")
    p.add_argument("--command", help="the command that trained it")
    p.add_argument("--train-wall-s", type=float)
    p.add_argument("--docs", help="the docs page that tells its story")
    p.add_argument("--notes")
    p.add_argument("--catalog", type=Path)
    p.add_argument("--episodes", type=int, default=64)
    p.add_argument("--seeds", type=int, nargs="+", default=[1], help="evaluation seeds (default: 1)")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--out", type=Path, default=Path("results/anymal-velocity"), help="results folder of the task")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    catalog = Catalog(args.catalog)
    ref = catalog.resolve(args.dataset)
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    manifest = (load_manifest(out) if (out / "results.json").exists()
                else {"schema": SCHEMA, "task": out.name, "eval": {}, "entries": []})
    root = str(Path.cwd().resolve()) + "/"
    entries = [e for e in manifest["entries"] if e["id"] != args.id]
    wm_id = None
    if args.world_model:
        wm_id = args.wm_id or "world-model"
        ckpt = load_checkpoint(args.world_model)
        wm_file = wm_id.replace("-", "_") + ".pt"
        save_checkpoint(out / wm_file, {k: ckpt[k] if k == "model" else _relative(ckpt[k], root)
                                        for k in ("model_config", "train_config", "model", "lineage", "metrics",
                                                  "iteration") if k in ckpt})
        entries = [e for e in entries if e["id"] != wm_id] + [{
            "id": wm_id, "role": "world_model", "title": f"world model of {args.id}", "file": wm_file,
            "sha256": sha256_file(out / wm_file), "algo": None, "recipe": None, "departure": False,
            "headline": False, "world_model": None, "dataset": None, "config_hash": None, "command": None,
            "train_wall_s": None, "scores": {}, "docs": args.docs, "notes": None}]
    blob = torch.load(args.policy, weights_only=True)
    blob["meta"] = blob["meta"].replace(root, "")  # the weights and their sha256 unchanged
    dst = out / f"{args.id}.pt"
    torch.save(blob, dst)
    runs = [evaluate_policy(dst, "real", args.episodes, seed) for seed in args.seeds]
    for seed, score in zip(args.seeds, runs):
        print(f"{args.id}, seed {seed}: {score.describe()}")

    def mean(field: str) -> float:
        return round(sum(getattr(s, field, 0.0) for s in runs) / len(runs), 4)

    score = runs[0]
    legged = hasattr(score, "lin_vel_error_mps")
    scores = {"domain": "real", "episodes": score.episodes, "eval_seed": args.seeds[0],
              "failure_rule": "paper" if legged else None,
              "normalized_return_mean": mean("normalized_return_mean"),
              "normalized_return_std": mean("normalized_return_std"), "failure_rate": mean("failure_rate")}
    if len(runs) > 1:
        means = [s.normalized_return_mean for s in runs]
        scores |= {"eval_seeds": list(args.seeds), "seed_means": [round(m, 4) for m in means],
                   "normalized_return_sem": round(mean_sem(means)[1], 4)}
    if legged:
        scores["tracking_error_mps"] = mean("lin_vel_error_mps")
    else:
        scores |= {"final_position_error_m": mean("final_position_error_m"),
                   "final_orientation_error_rad": mean("final_orientation_error_rad")}
    entries.append({"id": args.id, "role": "policy", "title": args.title, "file": dst.name, "sha256": sha256_file(dst),
                    "algo": args.algo, "recipe": args.recipe, "departure": args.departure, "headline": args.headline,
                    "world_model": wm_id, "dataset": {"ref": str(ref), "content_hash": catalog.lineage(ref)["content_hash"]},
                    "config_hash": config_hash(json.loads(blob["meta"])), "command": args.command,
                    "train_wall_s": args.train_wall_s, "scores": scores, "docs": args.docs, "notes": args.notes})
    manifest["entries"] = entries
    write_manifest(out, manifest)
    load_manifest(out)
    _write(out.parent / "README.md", render_readme(out.parent))
    print(f"wrote {out / 'results.json'} and {out.parent / 'README.md'}")


if __name__ == "__main__":
    main()
