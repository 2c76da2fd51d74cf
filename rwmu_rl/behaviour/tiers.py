"""Behaviour tiers from one PPO run: random = the initial policy, expert = the final one, medium = the
checkpoint whose sim score is nearest half the expert's, mixed = checkpoints spread over the whole run.

The chosen checkpoints ship in ``rwmu_rl/behaviour/checkpoints/`` with ``tiers.json`` (their scores and
the command that made them).
"""

from __future__ import annotations

import json
import shutil
from importlib import resources
from pathlib import Path

from rwmu_rl.behaviour.evaluate import evaluate_policy
from rwmu_rl.behaviour.ppo import PolicyError, load_policy

TIERS = ("random", "medium", "expert", "mixed")


def shipped_dir(task: str = "anymal-velocity") -> Path:
    """Where a task's shipped tier checkpoints live: the quadruped's at the top, other tasks in a sub-folder."""
    root = Path(str(resources.files("rwmu_rl") / "behaviour" / "checkpoints"))
    return root if task == "anymal-velocity" else root / task


def tier_policies(tier: str, folder: Path | None = None, task: str = "anymal-velocity") -> list[str]:
    """Checkpoint paths of a tier from ``tiers.json`` (the shipped ones by default).

    Raises:
        PolicyError: no tiers file, or the tier has no checkpoints.
    """
    folder = Path(folder) if folder else shipped_dir(task)
    index = folder / "tiers.json"
    if not index.is_file():
        raise PolicyError(f"{index} does not exist: train a behaviour policy (`rwmu-train behaviour`) and select its "
                          "tiers, or pass --policy CKPT")
    tiers = json.loads(index.read_text())["tiers"]
    if tier not in tiers or not tiers[tier]:
        raise PolicyError(f"{index} has no checkpoints for tier {tier!r}; it has {sorted(tiers)}")
    return [str(folder / name) for name in tiers[tier]]


def select_tiers(run: Path, out: Path, *, episodes: int = 32, steps: int = 500, mixed: int = 6,
                 command: str = "") -> dict:
    """Score every ``policy_*.pt`` of a run on sim, choose the tiers, copy their checkpoints to ``out``."""
    run, out = Path(run), Path(out)
    ckpts = sorted(run.glob("policy_*.pt"))
    if len(ckpts) < 2:
        raise PolicyError(f"{run}: needs at least the initial and one trained checkpoint, found {len(ckpts)}")
    task = load_policy(ckpts[0]).meta.get("task", "anymal-velocity")
    _check_same_task(out, task)
    scores = {c.name: evaluate_policy(c, "sim", episodes, steps=steps).normalized_return_mean for c in ckpts}
    expert = ckpts[-1].name
    half = scores[ckpts[0].name] + 0.5 * (scores[expert] - scores[ckpts[0].name])
    medium = min(scores, key=lambda n: abs(scores[n] - half) if n != expert else float("inf"))
    step = max(1, (len(ckpts) - 1) // (mixed - 1))
    spread = sorted({c.name for c in ckpts[::step]} | {expert})
    tiers = {"random": [ckpts[0].name], "medium": [medium], "expert": [expert], "mixed": spread}
    out.mkdir(parents=True, exist_ok=True)
    for name in sorted({n for names in tiers.values() for n in names}):
        shutil.copy2(run / name, out / name)
    real = {n: evaluate_policy(out / n, "real", episodes, steps=steps).normalized_return_mean
            for n in (ckpts[0].name, medium, expert)}
    curve = [json.loads(x) for x in (run / "curve.jsonl").read_text().splitlines()] if (run / "curve.jsonl").exists() else []
    index = {"task": task, "tiers": tiers, "sim_score": scores, "real_score": real,
             "score": f"normalized return, {episodes} episodes of {steps} steps (rwmu_rl.behaviour.evaluate)",
             "command": command, "curve": curve}
    (out / "tiers.json").write_text(json.dumps(index, indent=2))
    return index


def _check_same_task(out: Path, task: str) -> None:
    """Refuse to replace another task's tiers (the default ``--out`` holds the shipped quadruped tiers)."""
    index = out / "tiers.json"
    if not index.is_file():
        return
    old = json.loads(index.read_text())
    theirs = old.get("task")
    if theirs is None:  # written before tiers recorded their task: ask a checkpoint
        first = next((out / n for names in old.get("tiers", {}).values() for n in names if (out / n).is_file()), None)
        theirs = load_policy(first).meta.get("task", "anymal-velocity") if first else task
    if theirs != task:
        raise PolicyError(f"{index} holds the tiers of task {theirs!r}, this run is {task!r}: pass another --out "
                          "(e.g. the run's own folder / tiers)")


__all__ = ["TIERS", "select_tiers", "shipped_dir", "tier_policies"]
