"""Experiment 007's probe: is the termination head or the state prediction what misses a fall?

For up to 256 logged falls of a dataset (72-frame windows ending at the failure frame), the termination head's
p(failure) on the failure frame (1) teacher-forced, every true frame in, and (2) open loop from 40 frames before
the fall under the logged actions (the model's own states in), with the rate of p > 0.5 on true frames at least 10
frames before a fall (false alarms). A head that fires on true falls but not in open loop says the dynamics, not
the head, miss the fall.

    python experiments/007/teacher_forced_falls.py --dataset anymal-mix-history@v1 --json OUT.json CKPT [CKPT ...]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from rwmu_data.catalog import Catalog
from rwmu_data.dataset import DONE_KEY
from rwmu_models.checkpoint import load_world_model

WINDOW, HISTORY = 72, 32


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("models", nargs="+", type=Path)
    p.add_argument("--dataset", required=True)
    p.add_argument("--catalog", default="runs/catalog")
    p.add_argument("--json", type=Path)
    args = p.parse_args()
    torch.set_num_threads(1)
    catalog = Catalog(args.catalog)
    ref = catalog.resolve(args.dataset)
    frames = catalog.frames(ref)
    ends = np.flatnonzero(frames.columns[DONE_KEY].astype(bool))
    ends = np.random.default_rng(0).choice(ends, size=min(256, len(ends)), replace=False)
    starts = frames.episode_bounds()[:, 0]
    ends = [e for e in ends if e - WINDOW + 1 >= starts[np.searchsorted(starts, e, side="right") - 1]]
    rows = np.stack([np.arange(e - WINDOW + 1, e + 1) for e in ends])
    states = torch.as_tensor(frames.columns["observation.state"][rows])
    actions = torch.as_tensor(frames.columns["action"][rows])
    report = {"dataset": str(ref), "falls": len(ends), "window": WINDOW, "history": HISTORY, "models": []}
    for path in args.models:
        model = load_world_model(path)[0]
        with torch.no_grad():
            forced = model.teacher_forced(states[:, :-1], actions[:, :-1])["termination"]  # frames 1 .. WINDOW-1
            loop = model.rollout(states[:, :HISTORY], actions[:, :HISTORY], actions[:, HISTORY:-1])["termination"]
        at_fall, open_at_fall, early = forced[:, -1], loop[:, -1], forced[:, :-11].flatten()
        row = {"world_model": str(path), "aux_trunk": model.config.aux_trunk,
               "teacher_forced_median": at_fall.median().item(), "teacher_forced_called": (at_fall > 0.5).float().mean().item(),
               "false_alarms_10_before": (early > 0.5).float().mean().item(),
               "open_loop_median": open_at_fall.median().item(), "open_loop_called": (open_at_fall > 0.5).float().mean().item()}
        report["models"].append(row)
        print(f"{path}: teacher-forced p(fail) at the fall median {row['teacher_forced_median']:.2f}, called "
              f"{row['teacher_forced_called']:.0%} (false alarms 10+ frames before {row['false_alarms_10_before']:.1%}); "
              f"open loop from {WINDOW - HISTORY} frames before: median {row['open_loop_median']:.2f}, called "
              f"{row['open_loop_called']:.0%}")
    if args.json:
        args.json.write_text(json.dumps(report, indent=1) + "\n")


if __name__ == "__main__":
    main()
