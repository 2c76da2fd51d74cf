"""``rwmu-eval``: evaluate policies on the MuJoCo robots (sim and real dynamics), and world models on datasets."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cli.common import add_catalog_arg, finite_numbers, run_main, seed
from cli.imagination_args import RecipeDefault, add_help_args, add_imagination_args, add_lambda_arg
from rwmu_data.catalog import DOMAINS
from rwmu_rl.imagination.config import START_PLACES
from rwmu_rl.recipes import RECIPES
from rwmu_rl.tasks.registry import TASKS

EPILOG = """examples:
  rwmu-eval policy --task anymal-velocity --domain real --policy rwmu_rl/behaviour/checkpoints/policy_00400.pt
  rwmu-eval policy --domain real --policy rwmu_rl/behaviour/checkpoints/reach-franka/policy_00800.pt
  rwmu-eval world-model --world-model runs/wm/best.pt --dataset anymal-real@v1 --noise-std 0.0 0.1
  rwmu-eval imagination --world-model runs/wm/best.pt --dataset anymal-mix@v1 --compare real \
      --policy rwmu_rl/behaviour/checkpoints/policy_00000.pt rwmu_rl/behaviour/checkpoints/policy_00400.pt
"""


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rwmu-eval", description=__doc__, epilog=EPILOG,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    add_catalog_arg(p, top=True)
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    pol = sub.add_parser("policy", help="score a policy: normalized return, failure rate, tracking error",
                         description="Run one episode per env with the policy's mean action. Normalized return = "
                                     "return / the return of perfect tracking at zero penalty over a full episode. "
                                     "reach-franka also reports the final position and orientation errors.")
    pol.add_argument("--task", choices=list(TASKS),
                     help="robot and task; must match the policy's own (default: the policy's, from its checkpoint)")
    pol.add_argument("--domain", default="sim", choices=["sim", "real"], help="sim: nominal MuJoCo; real: the gap (default: %(default)s)")
    pol.add_argument("--policy", required=True, type=Path,
                     help="policy checkpoint (.pt, weights only), or random:STD[:TASK] for Gaussian actions of that "
                          "std (the floor of a ranking)")
    pol.add_argument("--episodes", type=int, default=64, help="episodes, one per env (default: %(default)s)")
    pol.add_argument("--seed", type=seed, default=1, help="seed of commands and noise (default: %(default)s)")
    pol.add_argument("--out", type=Path, help="JSON file for the score (default: POLICY.DOMAIN.score.json next to the "
                                               "policy; for a shipped policy under runs/eval/)")
    pol.add_argument("--rrd", type=Path, metavar="FILE.rrd",
                     help="also record the first --rrd-episodes episodes for rerun: the robot in 3D (a legged robot at "
                          "its true base pose), the command over what the robot reached (velocity; the arm's "
                          "end-effector position, its target a point in 3D), reward terms, falls (open with "
                          "`rerun FILE.rrd`)")
    pol.add_argument("--rrd-episodes", type=int, default=4, help="episodes in --rrd (default: %(default)s)")
    pol.add_argument("--failure-rule", choices=["paper", "thigh"], default="paper",
                     help="legged robots: what ends an episode as a failure. paper: the base touching the ground or a "
                          "tilt past 70 deg (rwm-u.tex; a thigh contact is a penalty); thigh: a thigh contact too "
                          "(rwmu's rule before the twentieth session, to re-score old results) (default: %(default)s)")
    wm = sub.add_parser("world-model", help="autoregressive error and uncertainty of a world model on a dataset",
                        description="Roll the model out for --horizon steps from --history logged frames on held-out "
                                    "episodes (the checkpoint's validation episodes on its own dataset, else all), "
                                    "feeding back its own predictions. Writes report.json (relative L1 error, "
                                    "epistemic and aleatoric uncertainty per step and feature group, their "
                                    "correlation, contact and termination accuracy, per noise level) and figure.png.")
    wm.add_argument("--world-model", "--checkpoint", dest="world_model", required=True, type=Path, metavar="CKPT",
                    nargs="+", help="world-model checkpoint, best.pt or last.pt (--checkpoint: the old name); with "
                                    "--kick, several models side by side")
    wm.add_argument("--dataset", metavar="NAME@vN", help="dataset version in the catalog (not with --kick)")
    wm.add_argument("--kick", type=Path, metavar="POLICY",
                    help="the kick test instead (rwmu_rl.diagnostics.kick): POLICY (a walking checkpoint, e.g. BC's) "
                         "walks on MuJoCo twice with the same seed, the second time with a random offset on every "
                         "joint's action; of the robots that fall, how many does each model call open loop under the "
                         "true actions, from warm (--history frames) and cold (one frame) starts, with how many "
                         "false alarms on the plain run; and the curve over the termination threshold")
    wm.add_argument("--kick-domain", choices=["sim", "real"], default="real",
                    help="with --kick: the MuJoCo world of the true runs (default: %(default)s)")
    wm.add_argument("--kick-std", type=float, default=1.5,
                    help="with --kick: std of each joint's offset, policy units (default: %(default)s)")
    wm.add_argument("--kick-length", type=int, default=10, help="with --kick: kicked steps (default: %(default)s)")
    wm.add_argument("--kick-episodes", type=int, default=128, help="with --kick: robots (default: %(default)s)")
    wm.add_argument("--failure-rule", choices=["paper", "thigh"], default="paper",
                    help="with --kick: what a true fall is and what the task-rule calls check (default: %(default)s)")
    wm.add_argument("--horizon", type=int, default=200, help="predicted steps (default: %(default)s)")
    wm.add_argument("--history", type=int, default=32, help="M, logged history frames (default: %(default)s)")
    wm.add_argument("--termination-forecast", type=int, nargs="+", default=[8, 40], metavar="N",
                    help="score the termination head on held-out failures after N predicted steps, open loop, for "
                         "each N: 8 is the training forecast, 40 how far an imagined fall unfolds (default: 8 40)")
    wm.add_argument("--episodes", type=int, metavar="K", help="at most K held-out episodes (default: all)")
    wm.add_argument("--starts-per-episode", type=int, default=8, help="rollout starts per episode (default: %(default)s)")
    wm.add_argument("--noise-std", type=float, nargs="+", default=[0.0], metavar="STD",
                    help="Gaussian noise on the history states, normalized units; 0.0 always runs (default: 0.0)")
    wm.add_argument("--seed", type=seed, default=0, help="seed of the input noise (default: %(default)s)")
    wm.add_argument("--out", type=Path, help="report folder (default: next to the checkpoint, eval-NAME-vN/); with "
                                             "--kick a JSON file (default: runs/eval/kick-POLICY-DOMAIN.json)")
    add_catalog_arg(wm)
    im = sub.add_parser("imagination", help="score policies in imagination: the gate before training in it",
                        description="For each policy, one imagined episode per env with its mean action, every policy "
                                    "from the same dataset start histories and commands: imagined normalized return "
                                    "(the normaliser of `rwmu-eval policy`), failure rate (task rules on the predicted "
                                    "state, or the termination head), mean epistemic uncertainty, and the break-even "
                                    "lambda: the penalty weight above which the policy's imagined steps cost more "
                                    "than they earn, so that PPO at that lambda learns to end episodes. With --compare, "
                                    "also the true score on MuJoCo, side by side, and their Spearman rank correlation: "
                                    "imagination is fit to train in when it ranks policies as the true robot does.",
                        add_help=False)
    add_help_args(im)
    _add_scoring_args(im, candidates="policy checkpoints, or random:STD for Gaussian actions of that std (the "
                                     "gate's random policy)")
    im.add_argument("--compare", choices=DOMAINS, help="also score each policy on this MuJoCo world")
    im.add_argument("--true-episodes", type=int, default=64, help="with --compare: episodes (default: %(default)s)")
    im.add_argument("--true-from", type=Path, metavar="GATE_JSON",
                    help="take each policy's true score from an earlier --compare report (--json) instead of running "
                         "the MuJoCo world again, e.g. to gate several world models against one truth (default: none)")
    im.add_argument("--json", type=Path, metavar="OUT", help="write {\"policies\": [...]} here")

    sel = sub.add_parser("select", help="pick a policy from logs alone: rank candidates (lambdas, checkpoints) offline",
                         description="Offline policy selection: score each candidate policy by its imagined "
                                     "normalized return (as `imagination` does: the same starts and commands for "
                                     "every one), rank them and pick the best, without the robot. Measured on the "
                                     "arm (docs/experiments/005): reliable within one learner (a run's checkpoints, "
                                     "a sweep's lambdas: regret 0.007 and 0); across learners imagination underrates "
                                     "policies trained on the true robot (regret 0.053). With --true-from, also how "
                                     "good the pick was: its true score against the best candidate's (the regret) "
                                     "and the rank correlation.", add_help=False)
    add_help_args(sel)
    _add_scoring_args(sel, candidates="candidate policy checkpoints",
                      world_model="needed by --estimator imagination")
    sel.add_argument("--estimator", choices=["imagination", "fqe"], default="imagination",
                     help="imagination: each candidate's imagined normalized return in --world-model; fqe: fitted-Q "
                          "evaluation on --dataset's logged transitions, the discounted return from the episodes' "
                          "starts, no world model. Measured on the arm (docs/experiments/008): fqe picks a run's best "
                          "checkpoint (regret 0) but ranks learners whose actions leave the data backwards (Spearman "
                          "-0.55), and 5000 steps do not converge it (default: %(default)s)")
    sel.add_argument("--fqe-steps", type=int, default=5000, help="fqe: gradient steps per candidate (default: %(default)s)")
    sel.add_argument("--gamma", type=float, default=0.99, help="fqe: discount (default: %(default)s)")
    sel.add_argument("--true-from", type=Path, metavar="JSON",
                     help="true scores to measure the selection against: a gate report (`imagination --compare "
                          "--json`) or a results manifest (results/TASK/results.json) (default: none)")
    sel.add_argument("--json", type=Path, metavar="OUT", help="write the ranking and the pick here (default: none)")

    dg = sub.add_parser("diagnose", help="is a world model fit to train a policy in? four checks, one verdict each",
                        description="Four diagnostics of a world model, each ending in a PASS / FAIL line that says "
                                    "what to do: the kick test (of the falls a kick to POLICY's actions causes on "
                                    "MuJoCo, the share the termination head calls open loop, bar 50% with at most "
                                    "10% false alarms), open-loop falls (rolled out to the dataset's logged falls "
                                    "under the logged actions, how far the model tilts, bar half the true tilt and "
                                    "p(fail) 0.5 at the fall) and latent distance (how far a random policy drives "
                                    "the GRU state from the data's, bar 2x the data's own) and the penalty (in the "
                                    "imagination of --recipe, does WALKER's imagined step earn more task reward than "
                                    "lambda * u costs? If not, ending an episode pays and PPO learns to fall). "
                                    "Minutes on 2 cores; run it before any PPO budget.")
    dg.add_argument("--world-model", required=True, type=Path, nargs="+", metavar="CKPT", help="world models to check")
    dg.add_argument("--dataset", required=True, metavar="NAME@vN",
                    help="a dataset with logged falls (open-loop check) and the imagined starts (latent check)")
    dg.add_argument("--policy", required=True, type=Path, metavar="WALKER",
                    help="a walking policy checkpoint (e.g. BC's or the collecting expert's)")
    dg.add_argument("--checks", nargs="+", choices=DIAGNOSTICS, default=list(DIAGNOSTICS),
                    help="which checks (default: all)")
    dg.add_argument("--kick-domain", choices=DOMAINS, default="real",
                    help="the MuJoCo world of the kick's true runs (default: %(default)s)")
    dg.add_argument("--kick-std", type=float, default=1.5, help="std of the kick's joint offsets (default: %(default)s)")
    dg.add_argument("--kick-length", type=int, default=10, help="kicked steps (default: %(default)s)")
    dg.add_argument("--kick-episodes", type=int, default=128, help="kicked robots (default: %(default)s)")
    dg.add_argument("--failure-rule", choices=["paper", "thigh"], default="paper",
                    help="what a true fall is in the kick test (default: %(default)s)")
    dg.add_argument("--history", type=int, default=32, help="M, history frames (default: %(default)s)")
    dg.add_argument("--horizon", type=int, default=40,
                    help="open-loop steps to each logged fall (default: %(default)s)")
    dg.add_argument("--episodes", type=int, default=256,
                    help="logged falls (open loop) and imagined episodes per policy (latent) (default: %(default)s)")
    dg.add_argument("--latent-steps", type=int, default=99, help="imagined steps of the latent check (default: %(default)s)")
    dg.add_argument("--recipe", choices=[r.name for r in RECIPES.values() if not r.needs], default="paper",
                    help="penalty check: the imagination (starts, noise, pushes, u's definition) and lambda of this "
                         "`rwmu-train policy` recipe, at the raw penalty lambda * u (default: %(default)s)")
    add_lambda_arg(dg, "the recipe's (1 for mopo-ppo)")
    dg.add_argument("--penalty-steps", type=int, default=256,
                    help="penalty check: imagined steps per episode, --episodes episodes (default: %(default)s)")
    dg.add_argument("--json", type=Path, metavar="OUT", help="write the reports and verdicts here (default: none)")
    add_catalog_arg(dg)

    res = sub.add_parser("results", help="the shipped results: list, filter and check results/<task>/results.json",
                         description="List the entries of the results manifests (results/<task>/results.json: one "
                                     "entry per kept policy, world model and report, with stable keys: id, role, "
                                     "algo, recipe, departure, headline, scores, file, sha256), filtered by key. "
                                     "--check verifies every file's sha256 and that no file is unlisted; "
                                     "--write-readme regenerates results/README.md.")
    res.add_argument("--results", type=Path, default=Path("results"), help="the results folder (default: %(default)s)")
    res.add_argument("--task", choices=list(TASKS), help="one task's manifest (default: every task's)")
    res.add_argument("--role", help="policy, world_model, gate, sweep, world_model_eval or experiment (default: all)")
    res.add_argument("--algo", help="a policy's algo key: expert, bc, iql, cql, mopo-ppo, mbpo-ppo, mopo or mbpo "
                                    "(default: all)")
    res.add_argument("--recipe", help="entries trained with this --recipe (default: all)")
    res.add_argument("--headline", action="store_true", help="only the README's headline rows")
    res.add_argument("--paper-only", action="store_true", help="no departures from the paper")
    res.add_argument("--json", action="store_true", help="print the matching entries as JSON")
    res.add_argument("--check", action="store_true", help="verify files against the manifests; exit 1 on a mismatch")
    res.add_argument("--write-readme", action="store_true", help="regenerate results/README.md from the manifests")
    return finite_numbers(p)


def cmd_results(args) -> int:
    import json

    from rwmu_rl.results import ResultsError, check_manifest, find, load_manifest, render_readme

    folders = [args.results / args.task] if args.task else sorted(
        f for f in args.results.iterdir() if (f / "results.json").is_file()) if args.results.is_dir() else []
    if not folders:
        raise ResultsError(f"{args.results}: no results/<task>/results.json here; give --results FOLDER")
    if args.check:
        problems = [p for f in folders for p in check_manifest(f)]
        for line in problems:
            print(line)
        print(f"{len(problems)} problem(s) in {len(folders)} manifest(s)")
        if problems:
            return 1
    if args.write_readme:
        path = args.results / "README.md"
        path.write_text(render_readme(args.results))
        print(f"wrote {path}")
    if args.check or args.write_readme:
        return 0
    rows = []
    for f in folders:
        m = load_manifest(f)
        rows += [{"task": m["task"], **e} for e in find(m, role=args.role, algo=args.algo, recipe=args.recipe,
                                                        headline=True if args.headline else None,
                                                        departure=False if args.paper_only else None)]
    if args.json:
        print(json.dumps(rows, indent=1))
        return 0
    for e in rows:
        s = e["scores"]
        score = (f"{s['normalized_return_mean']:.3f}, {100 * s['failure_rate']:.1f}% falls" if s else "")
        print(f"{e['task']:16s} {e['id']:36s} {e['role']:16s} {e['algo'] or '':8s} {score}")
    print(f"{len(rows)} entr{'y' if len(rows) == 1 else 'ies'}")
    return 0


DIAGNOSTICS = ("kick", "open-loop", "latent", "penalty")


def cmd_diagnose(args) -> int:
    """Each check's report and verdict per model; exit 1 when a model fails one (so scripts can gate on it)."""

    from rwmu_data.catalog import Catalog
    from rwmu_models.checkpoint import load_world_model
    from rwmu_rl.diagnostics import verdicts

    catalog = Catalog(args.catalog)
    ref = catalog.resolve(args.dataset)
    models = [(path, load_world_model(path)[0]) for path in args.world_model]  # every file checked first
    runs = None
    if "kick" in args.checks:
        from rwmu_rl.diagnostics.kick import KickConfig, kick_report, true_runs

        kick = KickConfig(policy=str(args.policy), domain=args.kick_domain, kick=args.kick_std,
                          length=args.kick_length, episodes=args.kick_episodes, history=args.history,
                          failure_rule=args.failure_rule)
        runs = true_runs(kick)
    results, failed = [], False
    for path, model in models:
        entry, found = {"world_model": str(path)}, []
        if runs is not None:
            entry["kick"] = kick_report(model, runs, kick)
            found.append(verdicts.kick_verdict(entry["kick"]))
        if "open-loop" in args.checks:
            from rwmu_rl.diagnostics.open_loop import open_loop_report

            entry["open_loop"] = open_loop_report(model, catalog.frames(ref), dt=1.0 / catalog.info(ref)["fps"],
                                                  history=args.history, horizon=args.horizon, episodes=args.episodes)
            found.append(verdicts.open_loop_verdict(entry["open_loop"]))
        if "latent" in args.checks:
            entry["latent"] = _latent(args, path, model, ref, catalog)
            found.append(verdicts.latent_verdict(entry["latent"], "walker", "random:1.0"))
        if "penalty" in args.checks:
            entry["penalty"] = _penalty(args, path, model, ref, catalog)
            found.append(verdicts.penalty_verdict(entry["penalty"]))
        entry["verdicts"] = [{"check": v.check, "passed": v.passed, "line": v.line} for v in found]
        failed |= not all(v.passed for v in found)
        results.append(entry)
        print(f"{path}")
        for v in found:
            print(f"  {v}")
    if args.json:
        from rwmu_data.files import write_json

        write_json(args.json, {"dataset": str(ref), "policy": str(args.policy), "models": results})
        print(f"saved {args.json}")
    return 1 if failed else 0


def _latent(args, path, model, ref, catalog) -> dict:
    from rwmu_rl.behaviour.policy import load_policy
    from rwmu_rl.diagnostics.latent import latent_report
    from rwmu_rl.imagination import ImaginationConfig, ImaginationEnv

    cfg = ImaginationConfig(world_model=str(path), dataset=str(ref), catalog=str(catalog.root),
                            num_envs=args.episodes, history=args.history, head_mode="ensemble_mean", obs_noise=1.0,
                            max_episode_length=args.latent_steps + 1, restart_every=0, penalty_lambda=0.0, seed=0)
    base = ImaginationEnv(cfg, model=model)
    policies = {"walker": load_policy(args.policy), "random:1.0": load_policy("random:1.0")}
    return latent_report(lambda: ImaginationEnv(cfg, model=base.model, histories=base.histories,
                                                profile=base.profile),
                         policies, steps=args.latent_steps)


def _penalty(args, path, model, ref, catalog) -> dict:
    """WALKER's task reward and raw penalty per imagined step in --recipe's imagination."""
    from dataclasses import replace

    from rwmu_rl.imagination import ImaginationEnv
    from rwmu_rl.imagination.evaluate import evaluate_in_imagination
    from rwmu_rl.policy_config import PolicyTrainConfig
    from rwmu_rl.policy_training import imagination_config

    lam = {} if args.penalty_lambda is None else {"penalty_lambda": args.penalty_lambda}
    config = PolicyTrainConfig.from_recipe(args.recipe, dataset=str(ref), world_model=str(path), **lam)
    cfg = replace(imagination_config(config, str(ref), str(catalog.root)), num_envs=args.episodes,
                  penalty_reference="none", penalty_model=None)
    env = ImaginationEnv(replace(cfg, penalty_lambda=0.0, restart_every=0, max_episode_length=args.penalty_steps),
                         model=model)
    score = evaluate_in_imagination([str(args.policy)], cfg, episodes=args.episodes, steps=args.penalty_steps,
                                    env=env)[0]
    return {"recipe": args.recipe, "lambda": config.resolved_lambda(), "uncertainty": env.uncertainty,
            **score.as_dict()}


IMAGINED = {"history": "history", "warmup": "warmup", "head_mode": "head_mode", "fall_rule": "fall_rule",
            "feedback": "feedback", "exits": "exits", "obs_noise": "obs_noise", "obs_noise_form": "obs_noise_form",
            "push_interval": "push_interval", "push_speed": "push_speed", "imagine_domain": "domain",
            "gravity": "gravity", "ensemble_with": "ensemble_with", "uncertainty": "uncertainty"}
"""``rwmu-eval imagination``'s options that a policy's stored imagination settings can fill: option dest ->
``ImaginationConfig`` field."""


def _add_scoring_args(parser: argparse.ArgumentParser, *, candidates: str, world_model: str = "") -> None:
    """The options ``imagination`` and ``select`` share: what to score, from which starts, in which imagination;
    ``world_model`` says when --world-model may be left out ("": never)."""
    parser.add_argument("--world-model", required=not world_model, type=Path, metavar="CKPT",
                        help="world-model checkpoint" + (f" ({world_model})" if world_model else ""))
    parser.add_argument("--dataset", required=True, metavar="NAME@vN",
                        help="dataset version of the start histories (logged episodes)")
    parser.add_argument("--policy", required=True, type=Path, nargs="+", metavar="P", help=candidates)
    parser.add_argument("--episodes", type=int, default=256, help="imagined episodes per policy (default: %(default)s)")
    parser.add_argument("--steps", type=int, help="steps per imagined episode (default: the task's episode length: "
                                                  "1000 = 20 s for the legged robots, 600 = 12 s for the arm)")
    parser.add_argument("--starts", choices=[p.replace("_", "-") for p in START_PLACES], default="anywhere",
                        help="start histories anywhere in the dataset's episodes (the paper's), or only each "
                             "episode's first --history frames, a robot just after its reset, as true episodes "
                             "start (default: %(default)s)")
    parser.add_argument("--seed", type=seed, default=0, help="seed of starts, heads, commands (default: %(default)s)")
    parser.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N (default: %(default)s)")
    add_catalog_arg(parser)
    add_imagination_args(parser, training=False)
    parser.add_argument("--settings-from", type=Path, metavar="POLICY",
                        help="take the imagination options not given (starts, heads, exits, noise, pushes, domain, "
                             "gravity, ensemble, uncertainty) from this policy checkpoint's training settings, to "
                             "score policies in the imagination POLICY trained in (default: the defaults shown)")
    parser.set_defaults(**{dest: RecipeDefault(parser.get_default(dest)) for dest in IMAGINED})


def resolve_imagination_options(args) -> dict:
    """Fill the imagination options not given from ``--settings-from``'s checkpoint (else their defaults), in place;
    returns the settings taken from it.

    Raises:
        PolicyError: the checkpoint cannot be read or was not trained in imagination.
    """
    import json

    import torch

    from rwmu_rl.errors import PolicyError

    stored = {}
    if args.settings_from is not None:
        try:
            meta = json.loads(torch.load(args.settings_from, map_location="cpu", weights_only=True)["meta"])
        except (OSError, RuntimeError, KeyError, TypeError, ValueError) as e:
            raise PolicyError(f"--settings-from {args.settings_from}: not a policy checkpoint ({e})") from None
        stored = meta.get("imagination") or {}
        if not stored:
            raise PolicyError(f"--settings-from {args.settings_from}: this {meta.get('algorithm', 'policy')} was "
                              "not trained in imagination (no stored settings); give the options instead")
    taken = {}
    for dest, field in IMAGINED.items():
        value = getattr(args, dest)
        if isinstance(value, RecipeDefault):
            if field in stored:
                value = taken[dest] = stored[field]
            else:
                value = value.value
            setattr(args, dest, tuple(value) if isinstance(value, list) else value)
    return taken


def _imagination_config(args):
    """(dataset ref, ImaginationConfig) of ``imagination``'s and ``select``'s options."""
    from rwmu_data.catalog import Catalog
    from rwmu_rl.imagination import ImaginationConfig

    catalog = Catalog(args.catalog)
    ref = catalog.resolve(args.dataset)
    return ref, ImaginationConfig(world_model=str(args.world_model), dataset=str(ref), catalog=str(catalog.root),
                                  num_envs=args.episodes, history=args.history, obs_noise=args.obs_noise,
                                  head_mode=args.head_mode, fall_rule=args.fall_rule, feedback=args.feedback,
                                  domain=args.imagine_domain, ensemble_with=tuple(str(p) for p in args.ensemble_with),
                                  starts=args.starts.replace("-", "_"), gravity=args.gravity, warmup=args.warmup,
                                  exits=args.exits, obs_noise_form=args.obs_noise_form,
                                  push_interval=tuple(args.push_interval), push_speed=args.push_speed,
                                  uncertainty=args.uncertainty, seed=args.seed, device=args.device)


def cmd_select(args) -> None:
    from rwmu_data.errors import ConfigError
    from rwmu_data.files import write_json
    from rwmu_rl.imagination.evaluate import evaluate_in_imagination
    from rwmu_rl.selection import select, true_scores

    candidates = [str(p) for p in args.policy]
    truth = true_scores(args.true_from, candidates) if args.true_from else None  # a bad file fails before the work
    if args.estimator == "fqe":
        return _select_fqe(args, candidates, truth)
    if args.world_model is None:
        raise ConfigError("--estimator imagination scores candidates in a world model: give --world-model CKPT, "
                          "or use --estimator fqe")
    taken = resolve_imagination_options(args)
    if taken:
        print(f"from {args.settings_from}: " + ", ".join(f"{k} {v}" for k, v in taken.items()))
    ref, config = _imagination_config(args)
    scores = evaluate_in_imagination(candidates, config, episodes=args.episodes, steps=args.steps)
    report = select({s.policy: s.normalized_return for s in scores}, truth)
    epistemic = {s.policy: s.epistemic for s in scores}
    print(f"{len(candidates)} candidates scored in imagination on {args.world_model} from {ref} "
          f"({args.episodes} episodes of {scores[0].steps} steps each)")
    _print_selection(report, truth, epistemic, "epistemic")
    if args.json:
        write_json(args.json, {"method": "imagination", "world_model": str(args.world_model), "dataset": str(ref),
                               "episodes": args.episodes, "steps": scores[0].steps, "seed": args.seed,
                               "true_from": None if args.true_from is None else str(args.true_from),
                               **report, "epistemic": epistemic})
        print(f"saved {args.json}")


def _print_selection(report: dict, truth, extra: dict[str, float], extra_name: str) -> None:
    print(f"{'rank':>4}  {'policy':<52}{'estimate':>10}{extra_name:>11}" + (f"{'true':>9}{'rank':>6}" if truth else ""))
    for r in report["ranking"]:
        print(f"{r['rank']:>4}  {str(r['policy'])[-51:]:<52}{r['estimate']:>10.3f}{extra[r['policy']]:>11.3g}"
              + (f"{r['true']:>9.3f}{r['true_rank']:>6}" if truth else ""))
    print(f"picked {report['picked']}")
    if truth:
        rho = report["spearman"]
        print(f"  true {report['picked_true']:.3f} against the best candidate's {report['best_true']:.3f} "
              f"({report['best']}): regret {report['regret']:.3f}, true rank {report['picked_true_rank']} of "
              f"{len(report['ranking'])}; Spearman (estimate vs true) {'n/a' if rho is None else f'{rho:.3f}'}")


def _select_fqe(args, candidates: list[str], truth) -> None:
    import time

    from rwmu_data.catalog import Catalog
    from rwmu_data.files import write_json
    from rwmu_rl.fqe import FQEConfig
    from rwmu_rl.selection import fqe_estimates, select

    t0 = time.perf_counter()
    out = fqe_estimates(candidates, args.dataset, Catalog(args.catalog),
                        FQEConfig(steps=args.fqe_steps, gamma=args.gamma, seed=args.seed))
    seconds = time.perf_counter() - t0
    report = select(out.pop("estimates"), truth)
    print(f"{len(candidates)} candidates scored by fitted-Q evaluation on {out['dataset']} ({out['transitions']} "
          f"transitions, {out['starts']} episode starts, gamma {out['gamma']}, {out['steps']} steps) in {seconds:.0f} s")
    _print_selection(report, truth, out["td_loss"], "TD loss")
    if args.json:
        write_json(args.json, {"method": "fqe", **out, "seed": args.seed, "seconds": round(seconds, 1),
                               "true_from": None if args.true_from is None else str(args.true_from), **report})
        print(f"saved {args.json}")


def cmd_imagination(args) -> None:

    from rwmu_data.files import write_json
    from rwmu_models.evaluate import spearman
    from rwmu_rl.behaviour.evaluate import evaluate_policy
    from rwmu_rl.imagination.evaluate import evaluate_in_imagination

    taken = resolve_imagination_options(args)
    if taken:
        print(f"from {args.settings_from}: " + ", ".join(f"{k} {v}" for k, v in taken.items()))
    ref, config = _imagination_config(args)
    known = _true_scores(args.true_from, [str(p) for p in args.policy]) if args.true_from else None
    scores = evaluate_in_imagination([str(p) for p in args.policy], config, episodes=args.episodes, steps=args.steps)
    from rwmu_rl.imagination.evaluate import to_dict

    rows = to_dict(scores)["policies"]
    truth = next(iter(known.values()))["domain"] if known else args.compare  # the world the true column comes from
    if known is not None:
        for row in rows:
            row["true"] = known[row["policy"]]
    elif args.compare:
        for row in rows:
            true = evaluate_policy(row["policy"], args.compare, args.true_episodes)
            row["true"] = {"domain": args.compare, "normalized_return": true.normalized_return_mean,
                           "failure_rate": getattr(true, "failure_rate", 0.0),  # the arm's episodes only time out
                           "episodes": true.episodes}
    print(f"imagination on {args.world_model} from {ref}, {args.episodes} episodes of "
          f"{scores[0].steps} steps per policy, obs noise x{args.obs_noise:g}")
    head = f"{'policy':<48}{'imagined':>10}{'falls':>8}{'epistemic':>11}{'break-even lambda':>19}"
    print(head + (f"{'true ' + truth:>11}{'falls':>8}" if truth else ""))
    for r in rows:
        even = "n/a" if r["break_even_lambda"] is None else f"{r['break_even_lambda']:.3g}"
        line = (f"{str(r['policy'])[-47:]:<48}{r['normalized_return']:>10.3f}{100 * r['failure_rate']:>7.1f}%"
                f"{r['epistemic']:>11.3g}{even:>19}")
        if truth:
            line += f"{r['true']['normalized_return']:>11.3f}{100 * r['true']['failure_rate']:>7.1f}%"
        print(line)
    report = {"world_model": str(args.world_model), "dataset": str(ref), "episodes": args.episodes,
              "steps": scores[0].steps, "obs_noise": args.obs_noise, "imagine_domain": args.imagine_domain,
              "starts": args.starts, "gravity": args.gravity, "warmup": args.warmup, "exits": args.exits,
              "obs_noise_form": args.obs_noise_form, "push_interval": list(args.push_interval),
              "push_speed": args.push_speed, "head_mode": args.head_mode, "fall_rule": args.fall_rule,
              "feedback": args.feedback, "uncertainty": args.uncertainty,
              "settings_from": None if args.settings_from is None else str(args.settings_from), "policies": rows}
    if truth:
        rho = spearman([r["normalized_return"] for r in rows], [r["true"]["normalized_return"] for r in rows])
        gap = max(abs(r["failure_rate"] - r["true"]["failure_rate"]) for r in rows)
        report.update(spearman=rho, max_failure_rate_gap=gap)
        print(f"Spearman (imagined vs true normalized return): {'n/a' if rho is None else f'{rho:.3f}'}; "
              f"largest failure-rate gap {100 * gap:.1f} points")
    if args.json:
        write_json(args.json, report)
        print(f"saved {args.json}")


def _true_scores(path: Path, policies: list[str]) -> dict[str, dict]:
    """Each policy's ``true`` entry in an earlier gate report; a clear error for a policy or file it lacks."""
    import json

    from rwmu_data.errors import ConfigError

    try:
        rows = json.loads(Path(path).read_text())["policies"]
        known = {str(r["policy"]): r["true"] for r in rows if "true" in r}
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ConfigError(f"--true-from {path}: not a gate report written with --compare and --json ({err})") from None
    missing = [p for p in policies if p not in known]
    if missing:
        raise ConfigError(f"--true-from {path}: no true score for {missing[0]}" + (f" and {len(missing) - 1} more"
                         if len(missing) > 1 else "") + "; run with --compare for them, or drop --true-from")
    if len({t["domain"] for t in known.values()}) != 1:
        raise ConfigError(f"--true-from {path}: its true scores come from more than one domain")
    return known


def cmd_policy(args) -> None:
    from rwmu_rl.behaviour.evaluate import evaluate_policy, save_score

    recorder = None
    if args.rrd:
        from rwmu_rl.behaviour.ppo import load_policy
        from rwmu_rl.tasks.registry import resolve_task
        from rwmu_viz import TrueEpisodeRecorder

        args.task = resolve_task(load_policy(args.policy).meta, args.task, args.policy)
        recorder = TrueEpisodeRecorder(min(args.rrd_episodes, args.episodes))
    score = evaluate_policy(args.policy, args.domain, args.episodes, args.seed, task=args.task, observer=recorder,
                            failure_rule=args.failure_rule)
    print(score.describe())
    if recorder is not None:
        _save_rrd(args, recorder, score)
    out = args.out or _score_path(args.policy, args.domain)
    save_score(score, out, str(args.policy))
    print(f"saved {out}")


def _save_rrd(args, recorder, score) -> None:
    from rwmu_data.profile import load_profile
    from rwmu_viz import log_true_episodes, open_recording

    rec, _ = open_recording("eval", save=args.rrd)
    title = f"{args.policy} on {args.domain}: {score.describe()}"
    rec.send_blueprint(log_true_episodes(rec, recorder, load_profile(TASKS[args.task].profile), title))
    rec.flush()
    rec.disconnect()
    print(f"saved {args.rrd}: {recorder.k} episode(s) (open it with `rerun {args.rrd}`)")


def _score_path(policy: Path, domain: str) -> Path:
    """Next to the policy, except for the shipped ones: the installed package is not a place to write."""
    from rwmu_rl.behaviour.ppo import RANDOM_POLICY
    from rwmu_rl.behaviour.tiers import shipped_dir

    if str(policy).startswith(RANDOM_POLICY):
        return Path("runs/eval") / f"{str(policy).replace(':', '-')}.{domain}.score.json"
    name = f"{policy.stem}.{domain}.score.json"
    if shipped_dir().resolve() in policy.resolve().parents:
        return Path("runs/eval") / name
    return policy.with_name(name)


def cmd_kick(args) -> None:
    import json

    from rwmu_models.checkpoint import load_world_model
    from rwmu_rl.diagnostics.kick import KickConfig, config_dict, format_kick, kick_report, true_runs

    config = KickConfig(policy=str(args.kick), domain=args.kick_domain, kick=args.kick_std, length=args.kick_length,
                        episodes=args.kick_episodes, history=args.history, failure_rule=args.failure_rule,
                        seed=args.seed if args.seed else KickConfig.seed)
    models = [(path, load_world_model(path)[0]) for path in args.world_model]  # every file checked before the runs
    runs = true_runs(config)
    print(f"{args.kick} on {config.domain}: the two runs differ by {runs.identical_before_kick:.1e} before the kick")
    reports = []
    for path, model in models:
        report = kick_report(model, runs, config) | {"world_model": str(path)}
        reports.append(report)
        print(f"\n{path}\n{format_kick(report, config)}")
    out = args.out or Path("runs/eval") / f"kick-{args.kick.stem}-{config.domain}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"config": config_dict(config), "models": reports}, indent=2))
    print(f"saved {out}")


def cmd_world_model(args) -> None:
    if args.kick is not None:
        return cmd_kick(args)
    from rwmu_models.errors import ModelError

    if args.dataset is None:
        raise ModelError("rwmu-eval world-model needs --dataset NAME@vN (or --kick POLICY for the kick test)")
    if len(args.world_model) != 1:
        raise ModelError("rwmu-eval world-model: one --world-model at a time (several only with --kick)")
    args.world_model = args.world_model[0]
    from rwmu_data.catalog import Catalog
    from rwmu_models.checkpoint import load_world_model
    from rwmu_models.evaluate import (
        EvalConfig,
        evaluate_world_model,
        held_out_episodes,
        save_report,
        termination_scores,
    )

    model, ckpt = load_world_model(args.world_model)
    catalog = Catalog(args.catalog)
    ref = catalog.resolve(args.dataset)
    episodes = held_out_episodes(ckpt["lineage"], str(ref), catalog.lineage(ref)["content_hash"])
    config = EvalConfig(history=args.history, horizon=args.horizon, episodes=episodes, max_episodes=args.episodes,
                        starts_per_episode=args.starts_per_episode, noise_std=tuple(args.noise_std), seed=args.seed)
    frames = catalog.frames(ref)
    report = evaluate_world_model(model, frames, catalog.profile(ref), config)
    by_forecast = [termination_scores(model, frames, episodes, history=args.history, forecast=n)
                   for n in args.termination_forecast]
    report.update(checkpoint=str(args.world_model), dataset=str(ref), termination_held_out=by_forecast[0],
                  termination_held_out_by_forecast=by_forecast)
    which = "the checkpoint's validation episodes" if episodes is not None else "all episodes (not its training data)"
    print(f"{ref}, {which}: {len(report['episodes'])} episode(s), {report['num_starts']} starts, "
          f"{args.history} history + {args.horizon} predicted steps")
    print(format_table(report))

    def pct(v):
        return "n/a" if v is None else f"{100 * v:.1f}%"

    for t in by_forecast:
        print(f"termination head on {t['failures']} held-out failures, open loop ({t['forecast']} predicted steps "
              f"after {args.history} logged, p > {t['threshold']:g}): recall {pct(t['recall'])}, precision "
              f"{pct(t['precision'])}, false alarms {pct(t['false_alarm_rate'])} of {t['frames']} frames")
    json_path, png_path = save_report(report, args.out or args.world_model.parent / f"eval-{ref.name}-v{ref.version}")
    print(f"saved {json_path}\nsaved {png_path}")


def format_table(report: dict) -> str:
    """Relative L1 at a few steps and the epistemic-error correlation, per group and noise level."""
    steps = sorted({s for s in (1, 50, report["steps"][-1]) if s <= report["steps"][-1]})
    head = f"{'noise':>5}  {'group':<26}" + "".join(f"{f'rel L1 @{s}':>12}" for s in steps) + "   pearson  spearman"
    lines = [head]

    def fmt(v: float | None) -> str:
        return "n/a" if v is None else f"{v:.3f}"

    for res in report["results"]:
        for group, curve in res["rel_l1"].items():
            corr = res["correlation"][group]
            lines.append(f"{res['noise_std']:>5g}  {group:<26}" + "".join(f"{fmt(curve[s - 1]):>12}" for s in steps)
                         + f"{fmt(corr['pearson']):>10}{fmt(corr['spearman']):>10}")
        extra = [f"{name} accuracy {res[key]['overall']:.3f}" for key, name in
                 (("contact_accuracy", "contact"), ("termination_accuracy", "termination")) if res[key]]
        if extra:
            lines.append(f"{'':>5}  " + ", ".join(extra))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return run_main(lambda: {"policy": cmd_policy, "world-model": cmd_world_model,
                             "imagination": cmd_imagination, "select": cmd_select, "diagnose": cmd_diagnose,
                             "results": cmd_results}[args.command](args))


if __name__ == "__main__":
    sys.exit(main())
