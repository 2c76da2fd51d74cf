"""The humanoid's behaviour tiers, made by degrading its walking controller (:mod:`rwmu_rl.behaviour.walker`).

The G1 has no PPO run to pick tiers from (the quadruped's :func:`rwmu_rl.behaviour.tiers.select_tiers`), so its
tiers are the controller as built and two degradations of it (docs/experiments/006-humanoid-walking-plan.md):

- ``expert``: :class:`~rwmu_rl.behaviour.walker.WalkerConfig` as tuned on sim.
- ``medium``: half the commanded speed, noisier joint targets and foot placement.
- ``random``: the standing pose with Gaussian joint-target noise (no walking).
- ``mixed``: the three.

:func:`make_walker_tiers` writes one checkpoint per tier and a ``tiers.json`` in the quadruped's layout
(``rwmu_rl/behaviour/checkpoints/tiers.json``), with each tier's sim and real score, so that
:func:`~rwmu_rl.behaviour.tiers.tier_policies` and ``rwmu-data collect --tier`` read them alike.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from rwmu_rl.behaviour.evaluate import evaluate_policy
from rwmu_rl.behaviour.walker import WALKER_TASK, WalkerConfig, build_walker, save_walker

WALKER_TIERS: dict[str, dict] = {
    "expert": {},
    "medium": {"command_scale": 0.5, "action_noise_std": 0.1, "foot_noise_m": 0.02, "seed": 1},
    "random": {"gait": "stand", "action_noise_std": 0.2, "seed": 2},
}
"""Each tier's changes to the expert :class:`WalkerConfig` (:meth:`WalkerConfig.degraded`)."""


def make_walker_tiers(out: Path, *, expert: WalkerConfig | None = None, episodes: int = 32, steps: int = 1000,
                      command: str = "") -> dict:
    """Write the tiers' checkpoints (``walker_<tier>.pt``) and ``tiers.json`` to ``out``; score each on sim and real.

    Args:
        out: folder for the checkpoints and the index (``rwmu_rl/behaviour/checkpoints/g1-velocity`` ships them).
        expert: the expert controller; None: :class:`WalkerConfig`'s defaults.
        episodes: scoring episodes per tier and domain (:func:`~rwmu_rl.behaviour.evaluate.evaluate_policy`).
        steps: control steps per scoring episode (1000: the task's 20 s).
        command: the command line that made them, recorded in the index.

    Returns:
        The index written to ``tiers.json``.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    expert = expert or WalkerConfig()
    names = {tier: f"walker_{tier}.pt" for tier in WALKER_TIERS}
    for tier, changes in WALKER_TIERS.items():
        save_walker(out / names[tier], build_walker(expert.degraded(**changes), name=tier))
    scores = {domain: {names[t]: evaluate_policy(out / names[t], domain, episodes, steps=steps) for t in WALKER_TIERS}
              for domain in ("sim", "real")}
    index = {"task": WALKER_TASK,
             "tiers": {"random": [names["random"]], "medium": [names["medium"]], "expert": [names["expert"]],
                       "mixed": sorted(names.values())},
             "sim_score": {n: s.normalized_return_mean for n, s in scores["sim"].items()},
             "real_score": {n: s.normalized_return_mean for n, s in scores["real"].items()},
             "tracking": {d: {n: dataclasses.asdict(s) for n, s in by_name.items()} for d, by_name in scores.items()},
             "score": f"normalized return, {episodes} episodes of {steps} steps (rwmu_rl.behaviour.evaluate)",
             "degradations": WALKER_TIERS, "command": command}
    (out / "tiers.json").write_text(json.dumps(index, indent=2))
    return index


__all__ = ["WALKER_TIERS", "make_walker_tiers"]
