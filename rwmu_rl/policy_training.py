"""``rwmu-train policy`` as a library call: one typed config, one function for every offline learner.

:class:`PolicyTrainConfig` holds every setting the command takes (its flags read their defaults from it), and
:func:`train_policy` decides what the command used to decide in the CLI: the learner's budget from its preset, the
default lambda (1 for the penalised learners, 0 otherwise), the imagination env, and the checkpoint metadata
(every policy file names its task, action scale and default pose, whichever learner wrote it)::

    from rwmu_rl.policy_training import PolicyTrainConfig, train_policy

    train_policy(PolicyTrainConfig(algo="mopo-ppo", world_model="runs/wm/best.pt", dataset="anymal-mix@v1"))
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING

from rwmu_data.counts import fmt_count
from rwmu_rl.errors import ImaginationError
from rwmu_rl.policy_presets import (
    ALGORITHMS,
    PENALTY_REFERENCE,
    PENALTY_UNCERTAINTY,
    PRESET_NAMES,
    PRESETS,
    PolicyPreset,
    learner,
)

if TYPE_CHECKING:  # the config stays importable without torch: the CLI reads its defaults for --help
    from rwmu_data.catalog import Catalog, DatasetRef
    from rwmu_rl.imagination.config import (
        BehaviourForm,
        Exits,
        FallRule,
        Feedback,
        Gravity,
        HeadMode,
        ObsNoiseForm,
        PenaltyForm,
        Starts,
    )
    from rwmu_rl.imagination.env import ImaginationConfig, ImaginationEnv


def default_lambda(algo: str) -> float:
    """The penalty weight ``algo`` trains with when none is given: 1 for the penalised learners (mopo-ppo, mopo), else 0."""
    return 1.0 if algo.startswith("mopo") else 0.0


NAMES = {"mopo-ppo": "MOPO-PPO", "mbpo-ppo": "MBPO-PPO", "mopo": "MOPO (SAC)", "mbpo": "MBPO (SAC)"}
"""Imagination learners' names in messages and checkpoints."""


SETTING_GROUPS: dict = {
    "budget": {"preset": "preset", "num_envs": "num_envs", "iterations": "iterations",
               "steps_per_env": "steps_per_env"},
    "imagination": {
        "starts": {"history": "history", "pool": "history_pool", "warmup": "warmup", "restart_every": "restart_every"},
        "heads": {"mode": "head_mode", "fall_rule": "fall_rule", "feedback": "feedback",
                  "ensemble_with": "ensemble_with"},
        "exits": {"rule": "exits", "horizon": "horizon"},
        "noise": {"obs": "obs_noise", "form": "obs_noise_form"},
        "pushes": {"interval": "push_interval", "speed": "push_speed"},
        "domain": "imagine_domain", "gravity": "gravity"},
    "penalty": {"lambda": "penalty_lambda", "uncertainty": "uncertainty", "reference": "penalty_reference",
                "form": "penalty_form", "model": "penalty_model"},
    "ppo": {"init_std": "init_std", "obs_normalization": "obs_normalization", "save_interval": "save_interval",
            "init_policy": "init_policy", "task_penalty_start": "task_penalty_start",
            "task_penalty_ramp": "task_penalty_ramp"},
    "behaviour": {"policy": "behaviour_policy", "weight": "behaviour_weight", "form": "behaviour_form",
                  "clone_epochs": "behaviour_clone_epochs", "clone_lr": "behaviour_clone_lr"},
    "sac": {"rollout_length": "rollout_length", "real_ratio": "real_ratio", "updates_per_step": "updates_per_step"},
    "offline": {"gradient_steps": "gradient_steps", "cql_alpha": "cql_alpha", "batch_size": "batch_size"},
}
"""The settings as a tree, as ``--set``, ``--sweep`` and a ``--config`` file may name them (``imagination.exits.rule``):
group -> name -> :class:`PolicyTrainConfig` field. The fields outside it (dataset, recipe, algo, world_model, catalog,
seed, device, out, resume) are named by themselves. The config itself stays one flat dataclass, whose field names
``run.json`` keeps, so every earlier run's file still loads."""


def _dotted(tree: dict, prefix: str = "") -> dict[str, str]:
    out = {}
    for name, node in tree.items():
        key = prefix + name
        out.update(_dotted(node, key + ".") if isinstance(node, dict) else {key: node})
    return out


SETTING_KEYS: dict[str, str] = _dotted(SETTING_GROUPS)
"""Dotted setting name -> :class:`PolicyTrainConfig` field (``"penalty.lambda": "penalty_lambda"``)."""
_GROUPS = {".".join(key.split(".")[:i]) for key in SETTING_KEYS for i in range(1, key.count(".") + 1)}


@dataclass(kw_only=True)
class PolicyTrainConfig:
    """Everything ``rwmu-train policy`` takes; None where the preset or the learner decides."""

    dataset: str
    """Dataset version (NAME@vN): start histories, real transitions (SAC), or the training data (cql, bc, iql)."""
    recipe: str = "paper"
    """The named recipe these settings came from (:data:`~rwmu_rl.recipes.RECIPES`; :meth:`from_recipe` fills its
    fields): recorded in the run's config and the policy's metadata."""
    algo: str = "mopo-ppo"
    """One of :data:`~rwmu_rl.policy_presets.ALGORITHMS`."""
    world_model: str | Path | None = None
    """World-model checkpoint; every learner but cql, bc and iql needs one."""
    catalog: str | Path | None = None
    """Catalog folder; None: ``$RWMU_CATALOG``, else ``~/.cache/rwmu/catalog``."""
    preset: str = "cpu"
    """Budget (:data:`~rwmu_rl.policy_presets.PRESETS`): ``cpu`` or ``paper``."""
    penalty_lambda: float | None = None
    """Uncertainty penalty weight; None: 1 for mopo-ppo / mopo, 0 for the others."""
    uncertainty: str = PENALTY_UNCERTAINTY
    penalty_reference: str = PENALTY_REFERENCE
    penalty_form: PenaltyForm = "excess"
    """How u is priced against ``penalty_reference`` (:attr:`ImaginationConfig.penalty_form`)."""
    num_envs: int | None = None
    iterations: int | None = None
    steps_per_env: int | None = None
    history: int = 32
    history_pool: int = 0
    horizon: int | None = None
    """PPO: imagined episode length; None: the task's."""
    rollout_length: int = 5
    """SAC: steps of each branch before it restarts from the dataset."""
    real_ratio: float = 0.05
    updates_per_step: int | None = None
    gradient_steps: int | None = None
    cql_alpha: float = 5.0
    batch_size: int = 256
    head_mode: HeadMode = "random_per_env"
    fall_rule: FallRule = "followed_head"
    feedback: Feedback = "mean"
    obs_noise: float = 1.0
    imagine_domain: str = "real"
    """PPO: the world a domain-conditioned world model imagines (``ImaginationConfig.domain``)."""
    gravity: Gravity = "predicted"
    """Imagined gravity: the model's, or ``integrated`` from its angular velocity (``ImaginationConfig.gravity``)."""
    warmup: Starts = "warm"
    """PPO / SAC: how a reset encodes its start history, ``warm`` or ``cold`` (``ImaginationConfig.warmup``)."""
    exits: Exits = "termination_head"
    """What ends an imagined episode (``ImaginationConfig.exits``): the termination head, or also the task's rules."""
    push_interval: tuple[int, int] = (0, 0)
    """Imagined pushes every U[lo, hi] steps (``ImaginationConfig.push_interval``); (0, 0): none."""
    push_speed: float = 0.5
    """Largest imagined push per axis, m/s."""
    obs_noise_form: ObsNoiseForm = "gaussian"
    """``gaussian`` (the real robot's sensor stds) or ``uniform`` (the authors' widths), times ``obs_noise``."""
    init_std: float = 0.5
    """PPO: the actor's initial action std (Isaac Lab and the authors: 1.0)."""
    obs_normalization: bool = True
    """PPO: rsl_rl's running observation normaliser (the authors' offline recipe: off)."""
    restart_every: int | None = None
    """PPO: restart every env from a fresh history this often; None: every iteration (``steps_per_env``)."""
    init_policy: str | Path | None = None
    task_penalty_start: float = 1.0
    """PPO: the task's negative-weight terms scaled by this at iteration 0, ramped to 1 (``train_in_imagination``)."""
    task_penalty_ramp: int = 0
    """PPO: iterations of that ramp; 0: no curriculum, as the paper."""
    penalty_model: str | Path | None = None
    ensemble_with: tuple[str | Path, ...] = ()
    behaviour_policy: str | Path | None = None
    behaviour_weight: float = 1.0
    behaviour_form: BehaviourForm = "penalty"
    behaviour_clone_epochs: int = 0
    """PPO: passes of cloning ``behaviour_policy``'s mean action after every update (ClonePPO); 0: off."""
    behaviour_clone_lr: float = 1e-3
    """PPO: the cloning phase's Adam learning rate."""
    save_interval: int = 50
    seed: int = 0
    device: str = "cpu"
    out: str | Path | None = None
    """Run folder; None: ``runs/policy/NAME-vN-ALGO[-lambdaL]``."""
    resume: bool = False

    @classmethod
    def from_recipe(cls, recipe: str = "paper", **given) -> PolicyTrainConfig:
        """A config of recipe ``recipe`` (:data:`~rwmu_rl.recipes.RECIPES`); ``given`` fields win over it.

        Raises:
            ImaginationError: an unknown recipe, or one that needs a field not given.
        """
        from rwmu_rl.recipes import recipe_settings

        return cls(**recipe_settings(recipe, given), recipe=recipe)

    def to_dict(self) -> dict:
        """The settings as JSON values (paths as strings), as ``run.json`` holds them."""
        return {f.name: _plain(getattr(self, f.name)) for f in fields(self)}

    def to_tree(self) -> dict:
        """The settings as :data:`SETTING_GROUPS`' tree (JSON values), the ungrouped fields at the top: a
        ``--config`` file in this form loads as the flat ``run.json`` does."""
        grouped = set(SETTING_KEYS.values())
        tree: dict = {f.name: _plain(getattr(self, f.name)) for f in fields(self) if f.name not in grouped}
        for key, name in SETTING_KEYS.items():
            *path, leaf = key.split(".")
            node = tree
            for part in path:
                node = node.setdefault(part, {})
            node[leaf] = _plain(getattr(self, name))
        return tree

    @classmethod
    def field_name(cls, key: str, where: str) -> str:
        """The field a setting's name stands for: its run.json key (``exits``) or dotted name
        (``imagination.exits.rule``).

        Raises:
            ImaginationError: a name that is neither, with the nearest one.
        """
        names = {f.name for f in fields(cls)}
        if key in names:
            return key
        if key in SETTING_KEYS:
            return SETTING_KEYS[key]
        import difflib

        near = difflib.get_close_matches(key, [*names, *SETTING_KEYS], n=1)
        if key in _GROUPS:
            what = "a group, not a setting: name one of " + ", ".join(k for k in SETTING_KEYS if k.startswith(key + "."))
        else:
            what = "no setting of `rwmu-train policy`" + (f" (did you mean {near[0]!r}?)" if near else "")
        raise ImaginationError(f"{where}: {key!r} is {what}; the settings are a run.json's keys or their dotted "
                               "names (`rwmu-train policy --settings` lists both)")

    @classmethod
    def field_values(cls, data: dict, where: str) -> dict:
        """``data`` (a ``run.json``, a :meth:`to_tree` file, or ``--set`` values) as fields of this config: dotted
        names and nested groups become fields, lists the tuples the config holds. ``where`` names the source in
        errors.

        Raises:
            ImaginationError: a key that is no setting, or one setting given twice.
        """
        names = {f.name: f for f in fields(cls)}

        def flat(node: dict, prefix: str = "") -> list[tuple[str, object]]:
            items = []
            for key, value in node.items():
                dotted = prefix + str(key)
                if isinstance(value, dict) and dotted in _GROUPS:
                    items += flat(value, dotted + ".")
                else:
                    items.append((dotted, value))
            return items

        out: dict = {}
        for key, value in flat(data):
            name = cls.field_name(key, where)
            if name in out:
                raise ImaginationError(f"{where}: {key!r} sets `{name}`, which is given twice; give it once")
            out[name] = value

        def typed(name: str, value):
            path = "Path" in str(names[name].type)  # as the CLI gives them: Path, not str
            if isinstance(value, list) and isinstance(getattr(cls, name, None), tuple):
                return tuple(Path(v) if path and isinstance(v, str) else v for v in value)
            return Path(value) if path and isinstance(value, str) else value

        return {k: typed(k, v) for k, v in out.items()}

    def __post_init__(self) -> None:
        from rwmu_rl.recipes import RECIPES

        if self.recipe not in RECIPES:
            raise ImaginationError(f"`recipe` must be one of {', '.join(RECIPES)}, got {self.recipe!r}")
        self.push_interval = tuple(self.push_interval)
        self.ensemble_with = tuple(self.ensemble_with or ())
        if not (math.isfinite(self.init_std) and self.init_std > 0):
            raise ImaginationError(f"`init_std` must be a finite number > 0, got {self.init_std!r}")
        if self.algo not in ALGORITHMS:
            raise ImaginationError(f"algo {self.algo!r} is not one of {sorted(ALGORITHMS)}")
        if self.preset not in PRESET_NAMES:
            raise ImaginationError(f"preset {self.preset!r} is not one of {', '.join(PRESET_NAMES)}")
        # A budget of 0 is refused, never read as "the preset's" (None is the preset's).
        for name, low in (("num_envs", 1), ("iterations", 0), ("steps_per_env", 1), ("updates_per_step", 1),
                          ("gradient_steps", 1), ("horizon", 1), ("restart_every", 0), ("history_pool", 0),
                          ("rollout_length", 1), ("batch_size", 1), ("behaviour_clone_epochs", 0),
                          ("task_penalty_ramp", 0), ("save_interval", 1)):
            value = getattr(self, name)
            if value is not None and (not isinstance(value, int) or isinstance(value, bool) or value < low):
                raise ImaginationError(f"`{name}` (--{name.replace('_', '-')}) must be a whole number >= {low}, "
                                       f"got {value!r}")
        for name in ("penalty_lambda", "real_ratio", "cql_alpha", "obs_noise", "task_penalty_start",
                     "behaviour_weight", "behaviour_clone_lr"):
            value = getattr(self, name)
            if value is not None and not math.isfinite(value):
                raise ImaginationError(f"`{name}` must be a finite number, got {value!r}")
        from rwmu_rl.imagination import config as imagination

        for name, choices in (("head_mode", imagination.HEAD_MODES), ("fall_rule", imagination.FALL_RULES),
                              ("feedback", imagination.FEEDBACKS), ("warmup", imagination.WARMUPS),
                              ("exits", imagination.EXITS), ("obs_noise_form", imagination.OBS_NOISE_FORMS),
                              ("gravity", imagination.GRAVITIES), ("penalty_form", imagination.PENALTY_FORMS),
                              ("behaviour_form", imagination.BEHAVIOUR_FORMS)):
            if getattr(self, name) not in choices:
                raise ImaginationError(f"`{name}` must be one of {', '.join(choices)}, got {getattr(self, name)!r}")
        # Checks of settings that do not fit together: here, so that they fail before any model loads.
        if not self.behaviour_clone_lr > 0:
            raise ImaginationError(f"--behaviour-clone-lr must be a finite number > 0, got {self.behaviour_clone_lr!r}")
        kind = learner(self.algo)
        if kind == "sac" and (self.task_penalty_start != 1.0 or self.task_penalty_ramp):
            raise ImaginationError(f"--task-penalty-start / --task-penalty-ramp are a PPO curriculum; --algo "
                                   f"{self.algo} trains SAC: drop them")
        if self.behaviour_clone_epochs and kind in ("ppo", "sac"):
            if not self.behaviour_policy:
                raise ImaginationError("--behaviour-clone-epochs clones --behaviour-policy after each PPO update: "
                                       "give --behaviour-policy CKPT")
            if kind != "ppo":
                raise ImaginationError("--behaviour-clone-epochs clones --behaviour-policy after each PPO update: it "
                                       f"needs a PPO --algo (mopo-ppo, mbpo-ppo), not {self.algo}")

    @property
    def penalised(self) -> bool:
        return self.algo.startswith("mopo")

    def resolved_lambda(self) -> float:
        return self.penalty_lambda if self.penalty_lambda is not None else default_lambda(self.algo)

    @property
    def budget(self) -> PolicyPreset:
        return PRESETS[(learner(self.algo), self.preset)]


def train_policy(config: PolicyTrainConfig, say: Callable[[str], None] = print) -> Path:
    """Train ``config.algo`` offline and return its ``policy.pt``; ``say`` gets the progress messages.

    Raises:
        ImaginationError (an ``RwmuError``): no CUDA for ``device="cuda"``, no world model for an imagination
            learner, a lambda for an unpenalised learner, or an RWM (B = 1) for a penalised one.
    """
    import torch

    from rwmu_data.catalog import Catalog

    if torch.device(config.device).type == "cuda" and not torch.cuda.is_available():
        raise ImaginationError(f"--device {config.device}: CUDA is not available here; use --device cpu")
    catalog = Catalog(config.catalog)
    ref = catalog.resolve(config.dataset)
    if learner(config.algo) in ("cql", "bc", "iql"):
        return _train_on_dataset(config, catalog, ref, say)
    return _train_in_imagination(config, catalog, ref, say)


def _train_in_imagination(config: PolicyTrainConfig, catalog: Catalog, ref: DatasetRef, say) -> Path:
    """mopo-ppo / mbpo-ppo (PPO) and mopo / mbpo (SAC on branched rollouts) on the world model."""
    from rwmu_rl.imagination.env import ImaginationConfig, ImaginationEnv

    if config.world_model is None:
        raise ImaginationError(f"--algo {config.algo} trains in imagination: give --world-model CKPT (only cql, bc "
                               "and iql train without one)")
    lam, kind, budget = config.resolved_lambda(), learner(config.algo), config.budget
    if not config.penalised and lam != 0:
        raise ImaginationError(f"--algo {config.algo} has no uncertainty penalty; drop --lambda {lam:g} or use "
                               f"--algo {config.algo.replace('mbpo', 'mopo')}")
    num_envs = budget.num_envs if config.num_envs is None else config.num_envs
    steps_per_env = budget.steps_per_env if config.steps_per_env is None else config.steps_per_env
    iterations = config.iterations if config.iterations is not None else budget.iterations
    horizon = config.rollout_length if kind == "sac" else config.horizon
    restart = 0 if kind == "sac" else (steps_per_env if config.restart_every is None else config.restart_every)
    imagination = ImaginationConfig(
        world_model=str(config.world_model), dataset=str(ref), catalog=str(catalog.root), num_envs=num_envs,
        history=config.history, max_episode_length=horizon, restart_every=restart, penalty_lambda=lam,
        uncertainty=config.uncertainty, obs_noise=config.obs_noise, domain=config.imagine_domain,
        gravity=config.gravity, warmup=config.warmup, exits=config.exits, push_interval=config.push_interval,
        push_speed=config.push_speed, obs_noise_form=config.obs_noise_form,
        penalty_reference=config.penalty_reference if lam > 0 else "none", penalty_form=config.penalty_form,
        history_pool=config.history_pool,
        head_mode=config.head_mode, fall_rule=config.fall_rule, feedback=config.feedback,
        penalty_model=str(config.penalty_model) if config.penalty_model and lam > 0 else None,
        ensemble_with=tuple(str(p) for p in config.ensemble_with or ()),
        behaviour_policy=str(config.behaviour_policy) if config.behaviour_policy else None,
        behaviour_weight=config.behaviour_weight, behaviour_form=config.behaviour_form, seed=config.seed,
        device=config.device)
    env = ImaginationEnv(imagination)
    if config.penalised and env.ensemble_size < 2:
        raise ImaginationError(f"--algo {config.algo} penalises the ensemble's disagreement, but {config.world_model} "
                               f"is an RWM (B = 1); train RWM-U (--ensemble 5) or use --algo "
                               f"{config.algo.replace('mopo', 'mbpo')}")
    name = NAMES[config.algo]
    out = Path(config.out or Path("runs") / "policy" / f"{ref.name}-v{ref.version}-{config.algo}-lambda{lam:g}")
    shape = (f"{num_envs} branches of {horizon} steps, {iterations} x {steps_per_env} batched steps"
             if kind == "sac" else f"{num_envs} envs x {steps_per_env} steps, {iterations} iterations")
    say(f"{'resuming' if config.resume else 'training'} {name} in imagination ({config.preset} preset, recipe "
        f"{config.recipe}): world model "
        f"{config.world_model} (B = {env.ensemble_size}), histories of {imagination.history} frames from {ref}, "
        f"lambda {lam:g} on {env.uncertainty} uncertainty ("
        + (f"penalty x{imagination.penalty_scale:g} per unit" if env.u_data is None else
           f"{'above' if imagination.penalty_form == 'excess' else 'relative to'} the level {env.u_data:.4g} of "
           f"{imagination.penalty_reference}, x{lam * env.r_max / env.u_data:.4g} per unit") + "), "
        f"{shape} on {config.device}")
    if imagination.ensemble_with:
        say(f"  deep ensemble (departure): heads of {', '.join(imagination.ensemble_with)} join the dynamics model's")
    if imagination.penalty_model:
        say(f"  uncertainty priced by {imagination.penalty_model}'s heads (departure)")
    if imagination.behaviour_policy:
        from rwmu_rl.imagination.config import BEHAVIOUR_KERNEL_WIDTH_SQ

        measure = ("mean squared action distance" if imagination.behaviour_form == "penalty" else
                   f"exp(-mean squared action distance / {BEHAVIOUR_KERNEL_WIDTH_SQ:g}), a bonus,")
        say(f"  behaviour term (departure): {imagination.behaviour_weight:g} x r_max {env.r_max:.4g} x {measure} "
            f"from {imagination.behaviour_policy}")
    say(f"  policies -> {out} (policy.pt, curve.jsonl, config.json, run.json" + (", tb/)" if kind == "ppo" else ")"))
    _write_run(out, config)
    if config.behaviour_clone_epochs:
        say(f"  behaviour cloning (departure): {config.behaviour_clone_epochs} pass(es) over each rollout toward "
            f"{config.behaviour_policy}'s mean action after every PPO update (Adam, lr {config.behaviour_clone_lr:g})")
    if config.task_penalty_ramp:
        say(f"  task penalties x{config.task_penalty_start:g} at iteration 0, ramped to 1 over "
            f"{config.task_penalty_ramp} iterations (a curriculum: departure)")
    if kind == "sac":
        _train_sac(config, env, imagination, name, catalog, ref, steps_per_env * iterations,
                   budget.updates_per_step if config.updates_per_step is None else config.updates_per_step, out,
                   say)
    else:
        from rwmu_rl.imagination import imagination_ppo, train_in_imagination
        from rwmu_rl.imagination.train import clone_settings

        ppo = imagination_ppo(num_steps_per_env=steps_per_env, init_std=config.init_std,
                              obs_normalization=config.obs_normalization, **clone_settings(
            config.behaviour_policy, config.behaviour_clone_epochs, config.behaviour_clone_lr))
        curve = train_in_imagination(imagination, ppo, iterations, out,
                                     save_interval=min(config.save_interval, max(iterations, 1)),
                                     resume=config.resume, env=env, init_policy=config.init_policy,
                                     task_penalty_start=config.task_penalty_start,
                                     task_penalty_ramp=config.task_penalty_ramp, recipe=config.recipe)
        if curve:
            c = curve[-1]
            ret = "n/a (no episode ended)" if c["imagined_return"] is None else f"{c['imagined_return']:.3f}"
            say(f"done: {c['iteration']} iterations in {c['wall_s']:.1f} s; last iteration: imagined return {ret}, "
                f"step reward {c['step_reward']:.4g}, penalty {c['penalty']:.4g}, epistemic {c['epistemic']:.4g}")
        else:
            say("done: nothing to train (--iterations already reached)")
    return _scored(out, say)


def _train_sac(config: PolicyTrainConfig, env: ImaginationEnv, imagination: ImaginationConfig, name: str,
               catalog: Catalog, ref: DatasetRef, steps: int, updates_per_step: int, out: Path, say) -> None:
    """MOPO / MBPO: SAC on branched rollouts plus ``real_ratio`` dataset transitions."""
    from rwmu_data.files import write_json
    from rwmu_rl.algorithms import SACConfig, train_branched_sac
    from rwmu_rl.offline import dataset_transitions
    from rwmu_rl.tasks.registry import task_of_profile

    if config.resume:
        print("note: SAC runs do not resume (they are short); starting a new run", file=sys.stderr)
    real = None
    if config.real_ratio > 0:
        real = dataset_transitions(catalog.frames(ref), catalog.profile(ref), imagination.task,
                                   action_scale=imagination.action_scale)
    batch = 1024
    sac = SACConfig(action_scale=2.0, batch_size=batch, real_ratio=config.real_ratio,
                    updates_per_step=updates_per_step, learning_starts=min(batch, steps * env.num_envs),
                    seed=config.seed)
    meta = {"baseline": name.split()[0], "imagination": asdict(imagination), "rollout_length": env.max_episode_length,
            "task": task_of_profile(env.profile.name), "action_scale": imagination.action_scale,
            "default_pose": env.default_pose.tolist(),
            "lineage": {"world_model": str(Path(config.world_model).resolve()), "dataset": str(ref),
                        "ensemble_size": env.ensemble_size}}
    _, curve = train_branched_sac(env, real, sac, steps, out=out, meta=meta)
    write_json(out / "config.json", {"algorithm": name, **meta, "sac": asdict(sac), "steps": steps})
    last = curve[-1] if curve else {}
    say(f"done: {steps} batched steps x {env.num_envs} branches ({fmt_count(steps * env.num_envs)} model "
        f"transitions, {config.real_ratio:.0%} of each batch from {fmt_count(0 if real is None else len(real['obs']))} "
        f"real ones); last Q {last.get('q/mean', float('nan')):.4g}, alpha {last.get('alpha', float('nan')):.3g}")


def _train_on_dataset(config: PolicyTrainConfig, catalog: Catalog, ref: DatasetRef, say) -> Path:
    """cql, bc, iql: gradient steps on the dataset's transitions (scored by the task's rewards); no world model."""
    from rwmu_rl.offline import dataset_transitions
    from rwmu_rl.tasks.registry import TASKS, task_of_profile

    profile = catalog.profile(ref)
    task_name = task_of_profile(profile.name)
    info = TASKS[task_name]
    task = info.resolve("task_config")()
    scale = info.action_scale
    default_pose = list(task.default_joint_pos)
    transitions = dataset_transitions(catalog.frames(ref), profile, task, action_scale=scale)
    layout = {"task": task_name, "action_scale": scale, "default_pose": default_pose}
    lineage = {"dataset": str(ref), "content_hash": catalog.lineage(ref)["content_hash"]}
    steps = config.budget.gradient_steps if config.gradient_steps is None else config.gradient_steps
    out = Path(config.out or Path("runs") / "policy" / f"{ref.name}-v{ref.version}-{config.algo}")
    n = transitions["obs"].shape[0]
    _write_run(out, config)
    say(f"training {config.algo.upper()} on {ref}: {fmt_count(n)} transitions, "
        f"{int(transitions['terminated'].sum())} terminal; {steps} gradient steps on {config.device}")
    t0 = time.perf_counter()
    if config.algo == "cql":
        from rwmu_rl.algorithms.cql import CQLConfig, train_cql
        from rwmu_rl.algorithms.sac import SACConfig

        cql = CQLConfig(sac=SACConfig(action_scale=2.0, batch_size=config.batch_size, seed=config.seed),
                        cql_alpha=config.cql_alpha)
        curve = train_cql(transitions, cql, steps, out=out, device=config.device,
                          meta={"dataset": str(ref), **layout, "lineage": lineage})
    else:
        from rwmu_rl.algorithms.bc import BCConfig, policy_meta, train_bc
        from rwmu_rl.algorithms.iql import IQLConfig, train_iql
        from rwmu_rl.behaviour.ppo import PPOConfig

        meta = policy_meta(task_name, transitions["obs"].shape[1], transitions["action"].shape[1], scale,
                           default_pose, PPOConfig(), config.algo.upper(), {"lineage": lineage})
        if config.algo == "bc":
            curve = train_bc(transitions, BCConfig(seed=config.seed), steps, meta=meta, out=out, device=config.device)
        else:
            curve = train_iql(transitions, IQLConfig(seed=config.seed, batch_size=config.batch_size), steps,
                              meta=meta, out=out, device=config.device)
    last = curve[-1] if curve else {}
    say(f"done in {time.perf_counter() - t0:.0f} s: " + ", ".join(f"{k} {v:.4g}" for k, v in last.items()
                                                                  if k != "step"))
    return _scored(out, say)


def _plain(value):
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def _write_run(out: Path, config: PolicyTrainConfig) -> None:
    """``out/run.json``: every setting of this run, so that ``rwmu-train policy --config out/run.json`` repeats it."""
    from rwmu_data.files import write_json

    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "run.json", config.to_dict())


def _scored(out: Path, say) -> Path:
    policy = out / "policy.pt"
    say(f"  policy {policy}  (score it: rwmu-eval policy --policy {policy} --domain real)")
    return policy


__all__ = ["NAMES", "PolicyTrainConfig", "default_lambda", "train_policy"]
