"""``rwmu-train sweep``: the lambda sweep (rwm-u.tex Figure 4), one MOPO-PPO run per lambda, scored on MuJoCo."""

from __future__ import annotations

from pathlib import Path

from cli.common import add_catalog_arg, count, finite_float, seed
from rwmu_rl.imagination.config import BEHAVIOUR_FORMS, PENALTY_FORMS
from rwmu_rl.policy_presets import PENALTY_REFERENCE, PENALTY_UNCERTAINTY
from rwmu_rl.policy_training import PolicyTrainConfig


def add_sweep_parser(sub) -> None:
    """Add ``sweep`` to ``rwmu-train``'s subparsers (``add_subparsers()``'s result): ``rwmu-train policy``'s
    imagination settings, applied to every lambda."""
    sw = sub.add_parser("sweep", help="the lambda sweep (rwm-u.tex Figure 4): MOPO-PPO per lambda, scored on MuJoCo",
                        description="Train one MOPO-PPO policy per --lambda value on the same world model and "
                                    "dataset, record imagined task reward and epistemic uncertainty per iteration, "
                                    "score each final policy on the true dynamics (--domain), and write sweep.json "
                                    "and sweep.png to --out. Rerunning the same command resumes unfinished runs.")
    sw.add_argument("--lambda", dest="lambdas", required=True, metavar="L1,L2,...",
                    type=lambda text: [finite_float(v) for v in text.split(",") if v.strip()],
                    help="penalty weights, e.g. 0,0.2,0.5,1,2,5")
    sw.add_argument("--world-model", type=Path, required=True, metavar="CKPT", help="RWM-U checkpoint")
    sw.add_argument("--dataset", required=True, metavar="NAME@vN", help="dataset version of the start histories")
    sw.add_argument("--preset", choices=["cpu", "paper"], default="cpu", help="PPO budget per lambda, as `policy` "
                                                                             "(default: %(default)s)")
    sw.add_argument("--uncertainty", metavar="STAT-REDUCE", default=PENALTY_UNCERTAINTY,
                    help="epistemic definition of the penalty, e.g. std-sum or var-mean (default: %(default)s)")
    sw.add_argument("--penalty-reference", metavar="none|data|CKPT", default=PENALTY_REFERENCE,
                    help="as `rwmu-train policy --penalty-reference` (default: %(default)s)")
    sw.add_argument("--penalty-form", choices=PENALTY_FORMS, default=PolicyTrainConfig.penalty_form,
                    help="as `rwmu-train policy --penalty-form` (default: %(default)s)")
    sw.add_argument("--num-envs", type=int, help="imagined envs (default: the preset's)")
    sw.add_argument("--iterations", type=int, help="PPO iterations per lambda (default: the preset's)")
    sw.add_argument("--steps-per-env", type=int, help="imagined steps per env per iteration (default: the preset's)")
    sw.add_argument("--history", type=int, default=32, help="M (default: 32)")
    sw.add_argument("--horizon", type=int, help="imagined episode length in steps (default: the task's, 1000 for "
                                                "the legged robots, 600 for the arm); every env "
                                                "restarts from the dataset every --steps-per-env steps regardless")
    sw.add_argument("--head-mode", choices=["random_per_env", "ensemble_mean", "head_trajectories"],
                    default="random_per_env", help="as `rwmu-train policy --head-mode` (default: %(default)s)")
    sw.add_argument("--fall-rule", choices=["followed_head", "any_head"], default="followed_head",
                    help="as `rwmu-train policy --fall-rule` (default: %(default)s)")
    sw.add_argument("--obs-noise", type=float, default=1.0, help="observation noise in units of the real robot's "
                                                                  "(default: %(default)s)")
    sw.add_argument("--gravity", choices=["predicted", "integrated"], default="predicted",
                    help="as `rwmu-train policy --gravity` (default: %(default)s)")
    sw.add_argument("--imagine-domain", choices=["real", "sim"], default="real",
                    help="as `rwmu-train policy --imagine-domain` (default: %(default)s)")
    sw.add_argument("--init-policy", type=Path, metavar="CKPT",
                    help="as `rwmu-train policy --init-policy`, for every lambda (default: random)")
    sw.add_argument("--penalty-model", type=Path, metavar="CKPT",
                    help="as `rwmu-train policy --penalty-model`, for every lambda (default: the dynamics model's)")
    sw.add_argument("--ensemble-with", type=Path, nargs="+", default=(), metavar="CKPT",
                    help="as `rwmu-train policy --ensemble-with`, for every lambda (default: none)")
    sw.add_argument("--behaviour-policy", type=Path, metavar="CKPT",
                    help="as `rwmu-train policy --behaviour-policy`, for every lambda (default: off)")
    sw.add_argument("--behaviour-weight", type=float, default=1.0,
                    help="as `rwmu-train policy --behaviour-weight` (default: %(default)s)")
    sw.add_argument("--behaviour-form", choices=BEHAVIOUR_FORMS, default=PolicyTrainConfig.behaviour_form,
                    help="as `rwmu-train policy --behaviour-form` (default: %(default)s)")
    sw.add_argument("--behaviour-clone-epochs", type=int, default=PolicyTrainConfig.behaviour_clone_epochs,
                    metavar="N", help="as `rwmu-train policy --behaviour-clone-epochs`, for every lambda "
                                      "(default: %(default)s, off)")
    sw.add_argument("--behaviour-clone-lr", type=float, default=PolicyTrainConfig.behaviour_clone_lr, metavar="LR",
                    help="as `rwmu-train policy --behaviour-clone-lr` (default: %(default)s)")
    sw.add_argument("--task-penalty-start", type=float, default=PolicyTrainConfig.task_penalty_start,
                    help="as `rwmu-train policy --task-penalty-start`, for every lambda (default: %(default)s = none)")
    sw.add_argument("--task-penalty-ramp", type=int, default=PolicyTrainConfig.task_penalty_ramp,
                    help="as `rwmu-train policy --task-penalty-ramp` (default: %(default)s)")
    sw.add_argument("--domain", choices=["sim", "real"], default="real", help="true dynamics to score on "
                                                                              "(default: %(default)s)")
    sw.add_argument("--episodes", type=count, default=32, help="scoring episodes per lambda (default: %(default)s)")
    sw.add_argument("--eval-steps", type=count, help="steps per scoring episode (default: the task's: 1000 for the "
                                                     "legged robots, 600 for the arm)")
    sw.add_argument("--seed", type=seed, default=0)
    sw.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N (default: %(default)s)")
    sw.add_argument("--out", type=Path, default=Path("runs/sweep"), help="sweep folder (default: %(default)s)")
    add_catalog_arg(sw)


def cmd_sweep(args) -> int:
    import logging

    from rwmu_data.catalog import Catalog
    from rwmu_rl.imagination import ImaginationConfig, imagination_ppo
    from rwmu_rl.imagination.sweep import lambda_sweep
    from rwmu_rl.policy_presets import PRESETS

    logging.getLogger("rwmu_rl").setLevel(logging.INFO)
    preset = PRESETS[("ppo", args.preset)]
    catalog = Catalog(args.catalog)
    ref = catalog.resolve(args.dataset)
    if args.behaviour_clone_epochs and not args.behaviour_policy:
        from rwmu_rl.imagination import ImaginationError

        raise ImaginationError("--behaviour-clone-epochs clones --behaviour-policy: give --behaviour-policy CKPT")
    from rwmu_rl.imagination.train import clone_settings

    steps_per_env = preset.steps_per_env if args.steps_per_env is None else args.steps_per_env  # 0 is refused
    ppo = imagination_ppo(num_steps_per_env=steps_per_env, **clone_settings(
        args.behaviour_policy, args.behaviour_clone_epochs, args.behaviour_clone_lr))
    config = ImaginationConfig(world_model=str(args.world_model), dataset=str(ref), catalog=str(catalog.root),
                               num_envs=preset.num_envs if args.num_envs is None else args.num_envs,
                               history=args.history,
                               max_episode_length=args.horizon, restart_every=ppo.num_steps_per_env,
                               obs_noise=args.obs_noise, uncertainty=args.uncertainty, seed=args.seed,
                               domain=args.imagine_domain, gravity=args.gravity,
                               penalty_reference=args.penalty_reference, penalty_form=args.penalty_form,
                               head_mode=args.head_mode, fall_rule=args.fall_rule,
                               penalty_model=str(args.penalty_model) if args.penalty_model else None,
                               ensemble_with=tuple(str(p) for p in args.ensemble_with),
                               behaviour_policy=str(args.behaviour_policy) if args.behaviour_policy else None,
                               behaviour_weight=args.behaviour_weight, behaviour_form=args.behaviour_form,
                               device=args.device)
    iterations = args.iterations if args.iterations is not None else preset.iterations
    print(f"lambda sweep {', '.join(f'{v:g}' for v in args.lambdas)} on {args.world_model} / {ref}: "
          f"{config.num_envs} envs x {ppo.num_steps_per_env} steps x {iterations} iterations each, scored on "
          f"{args.domain} ({args.episodes} episodes) -> {args.out}")
    report = lambda_sweep(args.lambdas, config, ppo, iterations, args.out, domain=args.domain,
                          episodes=args.episodes, eval_steps=args.eval_steps, init_policy=args.init_policy,
                          task_penalty_start=args.task_penalty_start, task_penalty_ramp=args.task_penalty_ramp)
    print(f"uncertainty {report['uncertainty']}; normalized return on {args.domain}:")
    for run in report["runs"]:
        last = run["curve"][-1] if run["curve"] else {}
        sc = run["score"]
        how = (f"failures {100 * sc['failure_rate']:.0f}%" if "failure_rate" in sc else  # the arm cannot fall
               f"final position error {1000 * sc['final_position_error_m']:.1f} mm")
        print(f"  lambda {run['lambda']:<5g} {sc['normalized_return_mean']:.3f} +- {sc['normalized_return_std']:.3f} "
              f"({how}); last iteration: task reward "
              f"{last.get('task_reward', float('nan')):.4g}, epistemic {last.get('epistemic', float('nan')):.4g}")
    print(f"wrote {args.out / 'sweep.json'} and {args.out / 'sweep.png'}")
    return 0
