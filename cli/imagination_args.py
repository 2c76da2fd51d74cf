"""The options of imagination and of PPO in it, declared once for ``rwmu-train policy``, ``rwmu-train sweep`` and
``rwmu-eval imagination``.

Each ``add_*_args`` function adds one section of ``--help`` (an argparse argument group). Its options take their
defaults from :data:`~rwmu_rl.policy_config.DEFAULTS`, their choices from the library's constants, and the settings'
keys (:class:`~rwmu_rl.policy_config.PolicyTrainConfig`) as their ``dest``, so that :func:`recipe_config` builds the
nested config from the parsed arguments. A research departure (in neither rwm-u.tex nor the authors' code) is tagged
:data:`DEPARTURE` in its help: a whole option at the start of its help, a departing value right after the value.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from types import SimpleNamespace

from rwmu_rl.policy_config import DEFAULTS, DOTTED, PolicyTrainConfig, default_lambda
from rwmu_rl.policy_config import option as settings_option

# The choices' constants (rwmu_rl.imagination.config, which imports torch; rwmu_data.catalog, pyarrow) are imported
# where they are used, so that `rwmu-viz`, which takes only --lambda from here, starts without them.
from rwmu_rl.policy_presets import PRESET_NAMES, PRESETS
from rwmu_rl.recipes import RECIPES, recipe_help

C = SimpleNamespace(**DEFAULTS)
DEPARTURE = "[departure]"
"""The tag of a research departure in ``--help``."""
LAMBDA_RULE = (f"{default_lambda('mopo-ppo'):g} for mopo-ppo / mopo, {default_lambda('mbpo-ppo'):g} for mbpo-ppo / "
               "mbpo")
"""``rwmu-train policy``'s default lambda, in words."""


PER_RUN = ("out", "resume")
"""Where and how this invocation runs, not what it trains: never taken from a ``--config`` file."""


class RecipeDefault:
    """An option's default that a ``--recipe`` may replace: shown in ``--help`` as the value itself."""

    def __init__(self, value):
        self.value = value

    def __str__(self) -> str:
        return str(self.value)


class _PaperHelp(argparse.Action):
    """``-h``: ``--help`` with every :data:`DEPARTURE` option left out, so that the paper's settings read first."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None):
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        hidden = [a for a in parser._actions if a.help and a.help.startswith(DEPARTURE)]
        helps = [a.help for a in hidden]
        for a in hidden:
            a.help = argparse.SUPPRESS
        try:
            parser.print_help()
        finally:
            for a, text in zip(hidden, helps):
                a.help = text
        print(f"\n{len(hidden)} {DEPARTURE} options (research settings in neither rwm-u.tex nor the authors' code) "
              "are left out here: --help-all shows them, --settings lists every setting.")
        parser.exit()


def add_help_args(parser: argparse.ArgumentParser) -> None:
    """``-h/--help`` without the departures and ``--help-all`` with them, on a parser made with
    ``add_help=False``: the training commands have too many research options for one screen."""
    parser.add_argument("-h", "--help", action=_PaperHelp, help="show the paper's and the authors' options and exit")
    parser.add_argument("--help-all", action="help", help="show every option, the departures too, and exit")


def add_recipe_arg(parser: argparse.ArgumentParser, note: str = "") -> None:
    """``--recipe``, ``--config`` and ``--set``; call :func:`mark_recipe_defaults` once every option is declared."""
    parser.add_argument("--recipe", choices=list(RECIPES), default=C.recipe,
                        help="a named set of settings measured together; it sets the defaults of the options it "
                             f"names, and an option you give wins{note}. " + recipe_help() + " (default: %(default)s)")
    parser.add_argument("--config", type=Path, metavar="RUN_JSON",
                        help="settings from a JSON object of `rwmu-train policy` settings, e.g. an earlier run's "
                             "run.json (every run writes one): they replace the recipe's (and its recipe is the recipe "
                             "unless you give --recipe), all but its out and resume; an option you give wins "
                             "(default: none)")
    parser.add_argument("--set", dest="set_values", action="append", default=[], metavar="KEY=VALUE",
                        help="one setting by its run.json key or its dotted name, VALUE as JSON (a bare word is a "
                             "string), e.g. --set imagination.exits.rule=head_and_rules --set push_interval=[48,96]; "
                             "repeatable; wins over --config (default: none)")
    parser.add_argument("--settings", action=_ListSettings,
                        help="list every setting: its dotted name, key (a flat run.json's), option and default, then exit")


NONE_MEANS = {"dataset": "required", "catalog": "$RWMU_CATALOG, else ~/.cache/rwmu/catalog",
              "num_envs": "the preset's", "iterations": "the preset's", "steps_per_env": "the preset's",
              "updates_per_step": "the preset's", "gradient_steps": "the preset's", "penalty_lambda": LAMBDA_RULE,
              "horizon": "the task's episode length", "restart_every": "steps_per_env"}
"""What a setting left at None means, in words."""


def settings_table() -> str:
    """Every setting of ``rwmu-train policy``: dotted name, key, option and default, one line each."""
    rows = [(name, key) for name, key in DOTTED.items() if key not in PER_RUN]
    width = max(len(k) for k, _ in rows)
    lines = [f"{'name':<{width}}  {'key':<22}  {'option':<26}  default"]
    for key, name in rows:
        option = settings_option(name)
        default = DEFAULTS[name]
        shown = default if default is not None else NONE_MEANS.get(name, "none")
        lines.append(f"{key:<{width}}  {name:<22}  {option:<26}  {shown}")
    return "\n".join(lines)


class _ListSettings(argparse.Action):
    """``--settings``: print :func:`settings_table` and exit, as ``--help`` does (no other option is needed)."""

    def __init__(self, option_strings, dest, **kwargs):
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        print(settings_table())
        parser.exit()


def mark_recipe_defaults(parser: argparse.ArgumentParser) -> None:
    """Mark every setting's default, so that a recipe or ``--config`` may fill an option not given; ``--help``
    still shows the values."""
    # An option this parser declares has the config's (non-None) default; get_default is None for one it lacks.
    parser.set_defaults(**{key: RecipeDefault(value) for key, value in DEFAULTS.items()
                           if key not in PER_RUN and value is not None and parser.get_default(key) is not None})


def _set_values(items: list[str]) -> dict:
    import json

    from rwmu_rl.errors import ImaginationError

    out = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise ImaginationError(f"--set {item!r}: write KEY=VALUE, e.g. --set exits=head_and_rules")
        try:
            out[key.strip()] = json.loads(text)
        except ValueError:
            out[key.strip()] = text
    return PolicyTrainConfig.field_values(out, "--set")


def _config_file(path: Path | None) -> dict:
    import json

    from rwmu_rl.errors import ImaginationError

    if path is None:
        return {}
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError) as e:
        raise ImaginationError(f"--config {path}: cannot read it as JSON ({e})") from None
    if not isinstance(data, dict):
        raise ImaginationError(f"--config {path}: must hold a JSON object of settings, e.g. a run's run.json")
    return PolicyTrainConfig.field_values(data, f"--config {path}")


def recipe_config(args: argparse.Namespace, *, exclude: tuple[str, ...] = (), **fixed) -> PolicyTrainConfig:
    """The config of the recipe under ``--config``'s settings, ``--set``'s and the options given in ``args`` (and
    ``fixed``), in that order of precedence from low to high, validated.

    Fields ``args`` lacks or holds as None or an unreplaced :class:`RecipeDefault` are not given; ``exclude`` names
    attributes of ``args`` that mean something else in the command. A file's ``out`` and ``resume`` (:data:`PER_RUN`)
    are ignored; its recipe is the recipe unless ``--recipe`` is given.

    Raises:
        ImaginationError: an unknown key, a setting out of range, or settings that do not fit together, before any
            model loads.
    """
    given = {key: getattr(args, key, None) for key in DEFAULTS if key != "recipe" and key not in exclude}
    given = {k: v for k, v in given.items() if v is not None and not isinstance(v, RecipeDefault)}
    layered = _config_file(getattr(args, "config", None)) | _set_values(getattr(args, "set_values", []))
    recipe = args.recipe if not isinstance(args.recipe, RecipeDefault) else layered.get("recipe", C.recipe)
    layered = {k: v for k, v in layered.items() if k not in ("recipe", *PER_RUN, *exclude)}
    return PolicyTrainConfig.from_recipe(recipe, **layered | given | fixed)


def add_lambda_arg(parser, default: str, *aliases: str, scale: str = "--uncertainty") -> None:
    """``--lambda``, the penalty weight; ``default`` says in words what an absent one means, ``scale`` what sets
    lambda's scale."""
    parser.add_argument("--lambda", *aliases, dest="penalty_lambda", type=float,
                        help=f"uncertainty penalty weight lambda; its scale follows {scale} (default: {default})")


def _budget_text(learner: str, shape: str) -> str:
    return "; ".join(f"{name} = " + shape.format(p=PRESETS[(learner, name)]) for name in PRESET_NAMES)


def add_budget_args(parser: argparse.ArgumentParser, *, sac: bool = True) -> None:
    """--preset and the budget it sets: envs, iterations, steps per env; ``sac``: also what they mean for SAC."""
    g = parser.add_argument_group("budget", "by default the --preset's")
    ppo = _budget_text("ppo", "{p.num_envs} envs x {p.steps_per_env} steps x {p.iterations} iterations")
    g.add_argument("--preset", choices=PRESET_NAMES, default=C.preset,
                   help=f"budget: {ppo} (cpu: about 30 min on 2 cores)"
                        + (f"; SAC: {_budget_text('sac', '{p.num_envs} branches x {p.steps_per_env} x {p.iterations}')}"
                           if sac else "") + " (default: %(default)s)")
    g.add_argument("--num-envs", type=int, help="imagined envs" + (", or SAC branches" if sac else "")
                                                + " (default: the preset's)")
    g.add_argument("--iterations", type=int, help="PPO iterations" + ("; SAC: iterations of --steps-per-env batched "
                                                                      "steps" if sac else "") + " (default: the preset's)")
    g.add_argument("--steps-per-env", type=int, help="imagined steps per env per iteration (default: the preset's)")


def add_imagination_args(parser: argparse.ArgumentParser, *, training: bool = True) -> None:
    """What an imagined episode is: starts, heads, exits, noise, pushes, domain, gravity, the ensemble.

    ``training`` False (``rwmu-eval imagination``): no --history-pool, and --uncertainty here, the column's
    definition, by default the world model's own.
    """
    from rwmu_data.catalog import DOMAINS
    from rwmu_rl.imagination.config import EXITS, FALL_RULES, FEEDBACKS, GRAVITIES, HEAD_MODES, OBS_NOISE_FORMS, WARMUPS

    g = parser.add_argument_group(
        "imagination", "what an imagined episode is" + (
            "; `rwmu-eval imagination` takes the same options, to score policies in the imagination they train in"
            if training else ", as `rwmu-train policy` takes them"))
    g.add_argument("--history", type=int, default=C.history,
                   help="M, dataset frames encoded at each reset (default: %(default)s)")
    if training:
        g.add_argument("--history-pool", type=int, default=C.history_pool,
                       help="encode this many start histories once and reset from them (no GRU work per reset); "
                            "0: encode each reset's fresh history (default: %(default)s)")
    g.add_argument("--warmup", choices=WARMUPS, default=C.warmup,
                   help="how an imagined episode starts: warm, the GRU run over the M - 1 dataset frames before the "
                        "start frame (rwm-u.tex); cold, the start frame alone from a zero GRU state, at every reset "
                        "(the authors' code) (default: %(default)s)")
    g.add_argument("--head-mode", choices=HEAD_MODES, default=C.head_mode,
                   help="random_per_env: one random head per env until reset, u the heads' one-step spread (the "
                        "authors'); ensemble_mean: the heads' mean; head_trajectories: every head on its own fed-back "
                        "trajectory (as in training), u their spread, which grows as they part; 3.3x the step time "
                        "(default: %(default)s)")
    g.add_argument("--fall-rule", choices=FALL_RULES, default=C.fall_rule,
                   help="with --head-mode head_trajectories: followed_head ends an episode as a failure when the "
                        f"head the env shows falls; any_head {DEPARTURE} when any head's own trajectory falls or its "
                        "termination head fires (pessimistic) (default: %(default)s)")
    g.add_argument("--feedback", choices=FEEDBACKS, default=C.feedback,
                   help="the next imagined state is the head's mean, or a draw from its predicted Gaussian, so that "
                        "the policy must hold up where the model says the robot scatters (default: %(default)s)")
    g.add_argument("--exits", choices=EXITS, default=C.exits,
                   help="what ends an imagined episode as a failure: the world model's termination head (the "
                        f"authors'), or head_and_rules {DEPARTURE}: also the task's rules on the predicted state and "
                        "contacts (tilt, terminating contacts; rwmu's before the twentieth session) "
                        "(default: %(default)s)")
    g.add_argument("--obs-noise", type=float, default=C.obs_noise,
                   help="observation noise on the policy's inputs in imagination, in units of the real robot's "
                        "sensor noise (a policy meant for the robot must bear it); 0: clean (default: %(default)s)")
    g.add_argument("--obs-noise-form", choices=OBS_NOISE_FORMS, default=C.obs_noise_form,
                   help="gaussian: --obs-noise times the real robot's sensor stds; uniform: U(-a, a) with the "
                        "authors' a (lin vel 0.1, ang vel 0.2, gravity 0.05, joint pos 0.01, joint vel 1.5) times "
                        "--obs-noise (default: %(default)s)")
    g.add_argument("--push-interval", type=int, nargs=2, metavar=("LO", "HI"), default=C.push_interval,
                   help="imagined pushes: every U[LO, HI] steps each env's predicted base x, y velocity gets a kick "
                        "of up to --push-speed (the authors': 48 96); 0 0: none (default: %(default)s)")
    g.add_argument("--push-speed", type=float, default=C.push_speed,
                   help="largest imagined push per axis, m/s (default: %(default)s)")
    g.add_argument("--imagine-domain", choices=DOMAINS, default=C.imagine_domain,
                   help="the world a world model trained with --domain-input imagines (its domain input, the start "
                        "histories' too: start from that domain's data); ignored by other models "
                        "(default: %(default)s)")
    g.add_argument("--gravity", choices=GRAVITIES, default=C.gravity,
                   help="imagined projected gravity: the model's prediction, or integrated "
                        f"{DEPARTURE}: the last one turned by the step's mean predicted angular velocity (dg/dt = g x "
                        "omega), so that the imagined tilt is what the predicted roll and pitch rates add up to "
                        "(legged robots) (default: %(default)s)")
    g.add_argument("--ensemble-with", type=Path, nargs="+", default=C.ensemble_with, metavar="CKPT",
                   help=f"{DEPARTURE} further world models trained apart on the robot's data (other seeds, draws or "
                        "losses); their heads join --world-model's as one deep ensemble: the env follows one of all "
                        "the heads, u is the spread of all of them, and --fall-rule any_head watches every member; "
                        "each step costs one step per model (default: none)")
    if not training:
        _add_uncertainty(g, None, "the world model's own: the paper's var-mean unless it was trained with another; "
                                  "`rwmu-train policy` prices " + C.uncertainty)


def _add_uncertainty(group, default: str | None, shown: str = "%(default)s") -> None:
    group.add_argument("--uncertainty", metavar="STAT-REDUCE", default=default,
                       help="epistemic definition u: std-sum (the authors' code; at lambda 1 about as large as the "
                            "task reward on our data), var-sum (~30x smaller: PPO exploited the model) or var-mean "
                            f"(the paper's formula, ~1000x smaller): lambda's scale follows it (default: {shown})")


def add_penalty_args(parser: argparse.ArgumentParser, *, lambda_option: bool = True) -> None:
    """The uncertainty penalty: lambda (``lambda_option``), u's definition, its reference, form and model."""
    from rwmu_rl.imagination.config import PENALTY_FORMS

    g = parser.add_argument_group("uncertainty penalty", "the reward is the task's minus lambda * u, u the "
                                                         "ensemble's epistemic uncertainty (times dt, as the rewards)")
    if lambda_option:
        add_lambda_arg(g, LAMBDA_RULE)
    _add_uncertainty(g, C.uncertainty)
    g.add_argument("--penalty-reference", metavar="none|data|CKPT", default=C.penalty_reference,
                   help="none: lambda * u * dt, the paper's; data or CKPT "
                        f"{DEPARTURE}: charge only uncertainty above a reference level, lambda * r_max * max(0, u / "
                        "u_ref - 1), so that behaving like the data is never worth less than falling: data (the model "
                        "on the logged frames) or a policy checkpoint imitating the data (e.g. --algo bc's policy.pt, "
                        "run in this imagination) (default: %(default)s)")
    g.add_argument("--penalty-form", choices=PENALTY_FORMS, default=C.penalty_form,
                   help="with a --penalty-reference: excess charges only u above u_ref (the formula above); ratio "
                        "charges lambda * r_max * u / u_ref, the paper's penalty in the task's units (lambda 1 at "
                        "the reference's u costs what perfect tracking earns), so one lambda fits every task "
                        "(default: %(default)s)")
    g.add_argument("--only-positive-rewards", action="store_true",
                   help=f"{DEPARTURE} clip each imagined step's total reward (task minus penalty) at 0, as "
                        "legged_gym: ending an episode never pays, where lambda makes every step of a walk net "
                        "negative (experiment 009; `rwmu-eval diagnose --checks penalty`) (default: off)")
    g.add_argument("--penalty-model", type=Path, metavar="CKPT",
                   help=f"{DEPARTURE} price the uncertainty with this world model's heads (e.g. one trained on the "
                        "real data alone) along the imagined trajectory, instead of the dynamics model's "
                        "(default: the dynamics model's)")


def add_ppo_args(parser: argparse.ArgumentParser) -> None:
    """PPO in imagination: the horizon, restarts, the actor's start, checkpoints."""
    g = parser.add_argument_group("PPO in imagination")
    g.add_argument("--horizon", type=int, help="imagined episode length in steps (default: the task's: 1000 for the "
                                               "legged robots, 600 for the arm)")
    g.add_argument("--restart-every", type=int,
                   help="every env restarts from a fresh dataset history every this many steps, as rwm-u.tex "
                        "Algorithm 1; 0: only failures and --horizon restart (default: --steps-per-env)")
    g.add_argument("--init-std", type=float, default=C.init_std,
                   help="the actor's initial action std (Isaac Lab and the authors: 1.0) (default: %(default)s)")
    g.add_argument("--no-obs-normalization", dest="obs_normalization", action="store_false",
                   help="no running observation normaliser in the actor and critic (the authors' offline recipe) "
                        "(default: normalised)")
    g.add_argument("--save-interval", type=int, default=C.save_interval,
                   help="policy checkpoint every N iterations (default: %(default)s)")


def add_departure_args(parser: argparse.ArgumentParser) -> None:
    """Training departures: the actor's start, a task-penalty curriculum, the behaviour term and cloning."""
    from rwmu_rl.imagination.config import BEHAVIOUR_FORMS, BEHAVIOUR_KERNEL_WIDTH_SQ

    g = parser.add_argument_group(
        "departures from the paper", f"{DEPARTURE}: in neither rwm-u.tex nor the authors' code; each is off by "
                                     "default and recorded in the policy's checkpoint")
    g.add_argument("--init-policy", type=Path, metavar="CKPT",
                   help=f"{DEPARTURE} PPO: start the actor from this policy (e.g. --algo bc's policy.pt) instead of "
                        "at random, recorded in the policy's lineage (default: random)")
    g.add_argument("--task-penalty-start", type=float, default=C.task_penalty_start,
                   help=f"{DEPARTURE} PPO: scale the task's negative-weight reward terms (torque, tilt, ...) by this "
                        "at iteration 0 and ramp it to 1 over --task-penalty-ramp iterations, as `rwmu-train "
                        "behaviour`'s curriculum (0.1 over 400 there) (default: %(default)s = none)")
    g.add_argument("--task-penalty-ramp", type=int, default=C.task_penalty_ramp,
                   help=f"{DEPARTURE} PPO: iterations of that ramp (default: %(default)s)")
    g.add_argument("--behaviour-policy", type=Path, metavar="CKPT",
                   help=f"{DEPARTURE} PPO / SAC in imagination: also charge each step behaviour-weight * r_max * the "
                        "mean squared distance of the action from this policy's (e.g. --algo bc's policy.pt) on the "
                        "same observation, keeping the policy near the data's actions (default: off)")
    g.add_argument("--behaviour-weight", type=float, default=C.behaviour_weight,
                   help=f"{DEPARTURE} weight of --behaviour-policy's term: at 1 an RMS deviation of one action unit "
                        "costs what perfect tracking earns (default: %(default)s)")
    g.add_argument("--behaviour-form", choices=BEHAVIOUR_FORMS, default=C.behaviour_form,
                   help=f"{DEPARTURE} --behaviour-policy's term: `penalty` charges the squared distance; `kernel` "
                        f"pays instead weight * r_max * exp(-mean squared distance / {BEHAVIOUR_KERNEL_WIDTH_SQ:g}), a "
                        "bounded bonus that never makes ending an episode pay, for PPO from a random policy "
                        "(default: %(default)s)")
    g.add_argument("--behaviour-clone-epochs", type=int, default=C.behaviour_clone_epochs, metavar="N",
                   help=f"{DEPARTURE} PPO in imagination: after every update, N passes of behaviour cloning over the "
                        "rollout's observations pull the actor's mean action toward --behaviour-policy's (MSE, its own "
                        "Adam at --behaviour-clone-lr); a direct pull where a reward term mostly prices the "
                        "exploration noise; combine with --behaviour-weight 0 for cloning alone "
                        "(default: %(default)s, off)")
    g.add_argument("--behaviour-clone-lr", type=float, default=C.behaviour_clone_lr, metavar="LR",
                   help=f"{DEPARTURE} the cloning phase's Adam learning rate: with the passes, how hard the pull is "
                        "(default: %(default)s)")


__all__ = ["DEPARTURE", "LAMBDA_RULE", "RecipeDefault", "add_budget_args", "add_departure_args", "add_help_args",
           "add_imagination_args", "add_lambda_arg", "add_penalty_args", "add_ppo_args", "add_recipe_arg",
           "mark_recipe_defaults", "recipe_config"]
