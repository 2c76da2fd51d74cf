"""Offline policy selection: rank candidate policies from logs alone, and measure the pick where truth is known.

A lab cannot try each lambda or checkpoint on the robot. ``rwmu-eval select`` scores every candidate by the same
estimate from logged data (today: its imagined normalized return in a world model, from the dataset's start
histories, ``rwmu_rl.imagination.evaluate``; or fitted-Q evaluation on the logged transitions, :func:`fqe_estimates`),
ranks them and picks the best. Where true scores exist (a gate
report or a results manifest), it reports what a user cares about: the rank correlation with the truth, the true
score of the pick against the best candidate's, and the regret between them. On the arm (docs/experiments/005)
the ranking holds within one learner (a run's checkpoints, a sweep's lambdas) and not across learners: imagination
underrates policies trained on the true robot, with the model they were scored in or one no candidate trained in.
"""

from __future__ import annotations

import json
from pathlib import Path

from rwmu_data.errors import ConfigError
from rwmu_models.evaluate import spearman


def true_scores(path: str | Path, candidates: list[str]) -> dict[str, float]:
    """Each candidate's true normalized return, from a gate report (``rwmu-eval imagination --compare --json``)
    or a results manifest (``results/<task>/results.json``: an entry's ``file`` beside it, its ``scores``).

    Raises:
        ConfigError: the file is neither, or lacks a candidate.
    """
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
        if "entries" in doc:  # a results manifest: files are relative to its folder
            known = {str((path.parent / e["file"]).resolve()): e["scores"]["normalized_return_mean"]
                     for e in doc["entries"] if (e.get("scores") or {}).get("normalized_return_mean") is not None}
        else:
            known = {str(Path(r["policy"]).resolve()): r["true"]["normalized_return"]
                     for r in doc["policies"] if "true" in r}
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ConfigError(f"--true-from {path}: not a gate report (--compare --json) or a results manifest "
                          f"({type(err).__name__}: {err})") from None
    out, missing = {}, []
    for c in candidates:
        key = str(Path(c).resolve())
        if key in known:
            out[c] = float(known[key])
        else:
            missing.append(c)
    if missing:
        raise ConfigError(f"--true-from {path}: no true score for {missing[0]}"
                          + (f" and {len(missing) - 1} more" if len(missing) > 1 else "")
                          + "; drop --true-from, or give a report that scored them")
    return out


def select(estimates: dict[str, float], truth: dict[str, float] | None = None) -> dict:
    """Rank candidates by their estimate (highest first) and pick the first; with ``truth``, how good that was.

    Returns:
        {"ranking": [{"policy", "estimate", "rank", "true"?, "true_rank"?}], "picked": policy, and with truth
        "spearman", "picked_true", "best", "best_true", "regret" (best_true - picked_true, >= 0), "picked_true_rank"}.
    """
    if not estimates:
        raise ConfigError("no candidate policies to select from")
    order = sorted(estimates, key=lambda p: -estimates[p])
    ranking = [{"policy": p, "estimate": estimates[p], "rank": i + 1} for i, p in enumerate(order)]
    report = {"ranking": ranking, "picked": order[0]}
    if truth is not None:
        by_truth = sorted(truth, key=lambda p: -truth[p])
        for row in ranking:
            row["true"] = truth[row["policy"]]
            row["true_rank"] = by_truth.index(row["policy"]) + 1
        best = by_truth[0]
        report.update(spearman=spearman([estimates[p] for p in order], [truth[p] for p in order]),
                      picked_true=truth[order[0]], best=best, best_true=truth[best],
                      regret=truth[best] - truth[order[0]], picked_true_rank=ranking[0]["true_rank"])
    return report


def fqe_estimates(candidates: list[str], dataset: str, catalog, config=None) -> dict:
    """Each candidate's fitted-Q estimate (:mod:`rwmu_rl.fqe`) on ``dataset``'s transitions, scored by its task's
    rewards: the discounted return from the logged episodes' starts. No world model.

    Returns:
        {"estimates": {policy: estimate}, "data_value": {policy: mean Q(s, pi(s)) over the logged states},
        "td_loss": {policy: ...}, "dataset": NAME@vN, "task", "steps", "gamma", "transitions", "starts"}.

    Raises:
        ConfigError: a candidate made for another task than the dataset's robot.
    """
    from rwmu_rl.fqe import episode_starts, fqe_values
    from rwmu_rl.offline import dataset_transitions
    from rwmu_rl.policy_io import load_policy
    from rwmu_rl.tasks.registry import TASKS, task_of_profile

    ref = catalog.resolve(dataset)
    profile = catalog.profile(ref)
    task_name = task_of_profile(profile.name)
    policies = [load_policy(c) for c in candidates]
    for c, p in zip(candidates, policies):
        theirs = p.meta.get("task", task_name)
        if theirs != task_name:
            raise ConfigError(f"{c}: a policy for {theirs}, but {ref} holds {profile.name} episodes ({task_name}); "
                              "give candidates of the dataset's task")
    frames = catalog.frames(ref)
    info = TASKS[task_name]
    transitions = dataset_transitions(frames, profile, info.resolve("task_config")(), action_scale=info.action_scale)
    bounds = frames.episode_bounds()
    out = fqe_values(policies, transitions, episode_starts(bounds[:, 1] - bounds[:, 0]), config)
    return {"estimates": dict(zip(candidates, out.pop("estimate"))),
            "data_value": dict(zip(candidates, out.pop("data_value"))),
            "td_loss": dict(zip(candidates, out.pop("td_loss"))), "dataset": str(ref), "task": task_name, **out}


__all__ = ["fqe_estimates", "select", "true_scores"]
