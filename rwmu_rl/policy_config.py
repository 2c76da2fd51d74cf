"""What ``rwmu-train policy`` trains, as nested typed configs: a budget, the imagination (starts, heads, exits,
noise, pushes), the uncertainty penalty, and one group per learner (PPO, its departures, SAC, the dataset learners).

Each setting has three names, all stable:

- its place in the tree, the dotted name (``imagination.exits.rule``), which ``--set``, ``--sweep`` and a nested
  ``--config`` file take and ``run.json`` is written in;
- its key (``exits``): the ``dest`` of its command-line option (``--exits``) and the key of a flat ``run.json``
  written before the tree, which still loads;
- its attribute path (``config.imagination.exits.rule``) for library callers.

Each group checks its own values when it is built (ranges, choices); :class:`PolicyTrainConfig` checks the ones that
must fit together. All of it runs before any model loads. The module imports no torch: the CLI reads the defaults
from it for ``--help``::

    from rwmu_rl.policy_config import PenaltySettings, PolicyTrainConfig

    PolicyTrainConfig(dataset="anymal-mix@v1", world_model="runs/wm/best.pt", penalty=PenaltySettings(lambda_=0.5))
    PolicyTrainConfig.from_settings(dataset="anymal-mix@v1", world_model="runs/wm/best.pt", penalty_lambda=0.5)
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, ClassVar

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


def default_lambda(algo: str) -> float:
    """The penalty weight ``algo`` trains with when none is given: 1 for the penalised learners (mopo-ppo, mopo), else 0."""
    return 1.0 if algo.startswith("mopo") else 0.0


def setting(default: Any = None, *, key: str | None = None, flag: str | None = None, low: int | None = None,
            finite: bool = False, positive: bool = False, choices: str | tuple[str, ...] | None = None,
            path: bool = False) -> Any:
    """A leaf setting: its default, its key where it is not the attribute's name (and its option where that is not
    ``--KEY``), and the checks its group runs.

    ``low``: a whole number >= low (None passes: the preset's or the task's). ``finite`` / ``positive``: a finite
    number (> 0). ``choices``: the allowed values, or the name of their tuple in :mod:`rwmu_rl.imagination.config`
    (read when checked, which imports torch). ``path``: a file path (a string given becomes a ``Path``)."""
    meta = {"key": key, "flag": flag, "low": low, "finite": finite, "positive": positive, "choices": choices,
            "path": path}
    if isinstance(default, tuple):
        return field(default_factory=lambda: default, metadata=meta)
    return field(default=default, metadata=meta)


def group(cls: type) -> Any:
    """A nested group of settings."""
    return field(default_factory=cls, metadata={"group": cls})


_NO_CHECKS = {"key": None, "flag": None, "low": None, "finite": False, "positive": False, "choices": None, "path": False}


class _Group:
    """A group of settings that checks its own values when built."""

    PATH: ClassVar[str] = ""
    """The group's dotted name in the tree."""

    def __post_init__(self) -> None:
        for f in fields(self):  # type: ignore[arg-type]
            if "group" in f.metadata:
                continue
            meta = {**_NO_CHECKS, **f.metadata}
            value = _typed(_key(f), getattr(self, f.name), meta)
            setattr(self, f.name, value)
            if value is None:
                continue
            flag = option(_key(f))
            name = f"`{_key(f)}` (" + (f"{self.PATH}.{_leaf(f)}, {flag})" if self.PATH else f"{flag})")
            if meta["low"] is not None and (not isinstance(value, int) or isinstance(value, bool) or value < meta["low"]):
                raise ImaginationError(f"{name} must be a whole number >= {meta['low']}, got {value!r}")
            if (meta["finite"] or meta["positive"]) and (
                    not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value)
                    or (meta["positive"] and not value > 0)):
                raise ImaginationError(f"{name} must be a finite number{' > 0' if meta['positive'] else ''}, "
                                       f"got {value!r}")
            choices = meta["choices"]
            if isinstance(choices, str):
                from rwmu_rl.imagination import config as imagination

                choices = getattr(imagination, choices)
            if choices is not None and value not in choices:
                raise ImaginationError(f"{name} must be one of {', '.join(choices)}, got {value!r}")


def option(key: str) -> str:
    """A setting's command-line option: ``--KEY`` with dashes unless the setting names another."""
    return LEAVES[key].metadata.get("flag") or "--" + key.replace("_", "-")


def _key(f: dataclasses.Field) -> str:
    return f.metadata.get("key") or f.name


def _leaf(f: dataclasses.Field) -> str:
    return f.name.rstrip("_")  # lambda_ -> lambda


@dataclass(kw_only=True)
class BudgetSettings(_Group):
    """How much a learner trains; None: the ``preset``'s (:data:`~rwmu_rl.policy_presets.PRESETS`)."""

    PATH: ClassVar[str] = "budget"
    preset: str = setting("cpu", choices=PRESET_NAMES)
    """``cpu`` (about 30 minutes on 2 cores) or ``paper`` (rwm-u.tex's table)."""
    num_envs: int | None = setting(low=1)
    """Imagined envs (PPO) or branches (SAC)."""
    iterations: int | None = setting(low=0)
    """PPO iterations; 0 trains nothing (a resumed run that is done)."""
    steps_per_env: int | None = setting(low=1)
    """Imagined steps per env per iteration."""


@dataclass(kw_only=True)
class StartSettings(_Group):
    """Where an imagined episode starts and how its GRU state is encoded."""

    PATH: ClassVar[str] = "imagination.starts"
    history: int = setting(32, low=2)
    """M, the dataset frames encoded at each reset (rwm-u.tex: 32)."""
    pool: int = setting(0, key="history_pool", low=0)
    """Encode this many start histories once and reset from them; 0: encode each reset's own."""
    warmup: str = setting("warm", choices="WARMUPS")
    """``warm`` (the GRU over the M - 1 frames before the start) or ``cold`` (the start frame from a zero state, the
    authors' code) (``ImaginationConfig.warmup``)."""
    restart_every: int | None = setting(low=0)
    """PPO: restart every env from a fresh history this often; None: every iteration (``steps_per_env``); 0: only
    failures and the horizon restart one."""


@dataclass(kw_only=True)
class HeadSettings(_Group):
    """Which ensemble head an imagined trajectory follows, and how its predictions feed back."""

    PATH: ClassVar[str] = "imagination.heads"
    mode: str = setting("random_per_env", key="head_mode", choices="HEAD_MODES")
    """``ImaginationConfig.head_mode``."""
    fall_rule: str = setting("followed_head", choices="FALL_RULES")
    """Under ``head_trajectories``: whose falls end an episode (``ImaginationConfig.fall_rule``)."""
    feedback: str = setting("mean", choices="FEEDBACKS")
    """The head's mean or a draw from its Gaussian (``ImaginationConfig.feedback``)."""
    ensemble_with: tuple[Path, ...] = setting((), path=True)
    """Further world models whose heads join the dynamics model's (a departure, ``ImaginationConfig.ensemble_with``)."""


@dataclass(kw_only=True)
class ExitSettings(_Group):
    """What ends an imagined episode."""

    PATH: ClassVar[str] = "imagination.exits"
    rule: str = setting("termination_head", key="exits", choices="EXITS")
    """The termination head (the authors'), or also the task's rules (``ImaginationConfig.exits``)."""
    horizon: int | None = setting(low=1)
    """PPO: imagined episode length; None: the task's."""


@dataclass(kw_only=True)
class NoiseSettings(_Group):
    """Noise on the policy's observation in imagination (rewards use the clean state)."""

    PATH: ClassVar[str] = "imagination.noise"
    obs: float = setting(1.0, key="obs_noise", finite=True)
    """A multiple of ``form``'s widths; 0: clean."""
    form: str = setting("gaussian", key="obs_noise_form", choices="OBS_NOISE_FORMS")
    """``gaussian`` (the real robot's sensor stds) or ``uniform`` (the authors' widths)."""


@dataclass(kw_only=True)
class PushSettings(_Group):
    """Imagined pushes on the predicted base velocity, as the authors' imagination gives."""

    PATH: ClassVar[str] = "imagination.pushes"
    interval: tuple[int, int] = setting((0, 0), key="push_interval")
    """Every U[lo, hi] steps (``ImaginationConfig.push_interval``); (0, 0): none."""
    speed: float = setting(0.5, key="push_speed", finite=True)
    """Largest push per axis, m/s."""


@dataclass(kw_only=True)
class ImaginationSettings(_Group):
    """What an imagined episode is."""

    PATH: ClassVar[str] = "imagination"
    starts: StartSettings = group(StartSettings)
    heads: HeadSettings = group(HeadSettings)
    exits: ExitSettings = group(ExitSettings)
    noise: NoiseSettings = group(NoiseSettings)
    pushes: PushSettings = group(PushSettings)
    domain: str = setting("real", key="imagine_domain")
    """The world a domain-conditioned world model imagines (``ImaginationConfig.domain``)."""
    gravity: str = setting("predicted", choices="GRAVITIES")
    """The model's gravity, or ``integrated`` from its angular velocity (a departure, ``ImaginationConfig.gravity``)."""


@dataclass(kw_only=True)
class PenaltySettings(_Group):
    """The uncertainty penalty: r - lambda * u."""

    PATH: ClassVar[str] = "penalty"
    lambda_: float | None = setting(key="penalty_lambda", flag="--lambda", finite=True)
    """lambda; None: 1 for mopo-ppo / mopo, 0 for the others (:func:`default_lambda`)."""
    uncertainty: str = setting(PENALTY_UNCERTAINTY)
    """u's definition ``STAT-REDUCE[-SPACE]`` (``UncertaintyConfig.parse``)."""
    reference: str = setting(PENALTY_REFERENCE, key="penalty_reference")
    """``none`` (the paper's), ``data`` or a policy checkpoint: charge u above that level (a departure)."""
    form: str = setting("excess", key="penalty_form", choices="PENALTY_FORMS")
    """How u is priced against ``reference`` (``ImaginationConfig.penalty_form``)."""
    model: Path | None = setting(key="penalty_model", path=True)
    """A second world model whose heads price u (a departure, ``ImaginationConfig.penalty_model``)."""
    only_positive: bool = setting(False, key="only_positive_rewards")
    """Clip each step's total reward at 0, as legged_gym (a departure, ``ImaginationConfig.only_positive_rewards``)."""


@dataclass(kw_only=True)
class PPOSettings(_Group):
    """PPO in imagination (rsl_rl)."""

    PATH: ClassVar[str] = "ppo"
    init_std: float = setting(0.5, positive=True)
    """The actor's initial action std (Isaac Lab and the authors: 1.0)."""
    obs_normalization: bool = setting(True, flag="--no-obs-normalization")
    """rsl_rl's running observation normaliser (the authors' offline recipe: off)."""
    save_interval: int = setting(50, low=1)
    """A policy checkpoint (and ``runner_last.pt``, what ``--resume`` continues from) every this many iterations."""
    init_policy: Path | None = setting(path=True)
    """Start the actor from this policy instead of at random (a departure)."""
    task_penalty_start: float = setting(1.0, finite=True)
    """The task's negative-weight terms scaled by this at iteration 0, ramped to 1 (a departure)."""
    task_penalty_ramp: int = setting(0, low=0)
    """Iterations of that ramp; 0: no curriculum, as the paper."""


@dataclass(kw_only=True)
class BehaviourSettings(_Group):
    """Terms that keep the policy near a behaviour policy (all departures; off by default)."""

    PATH: ClassVar[str] = "behaviour"
    policy: Path | None = setting(key="behaviour_policy", path=True)
    """A policy checkpoint that imitates the data (``--algo bc``'s policy.pt)."""
    weight: float = setting(1.0, key="behaviour_weight", finite=True)
    """Weight of its reward term (``ImaginationConfig.behaviour_weight``)."""
    form: str = setting("penalty", key="behaviour_form", choices="BEHAVIOUR_FORMS")
    """``penalty`` or ``kernel`` (``ImaginationConfig.behaviour_form``)."""
    clone_epochs: int = setting(0, key="behaviour_clone_epochs", low=0)
    """PPO: passes of cloning ``policy``'s mean action after every update (ClonePPO); 0: off."""
    clone_lr: float = setting(1e-3, key="behaviour_clone_lr", positive=True)
    """The cloning phase's Adam learning rate."""


@dataclass(kw_only=True)
class SACSettings(_Group):
    """SAC on branched model rollouts (mopo, mbpo)."""

    PATH: ClassVar[str] = "sac"
    rollout_length: int = setting(5, low=1)
    """Steps of each branch before it restarts from the dataset."""
    real_ratio: float = setting(0.05, finite=True)
    """Share of each batch from the dataset's transitions."""
    updates_per_step: int | None = setting(low=1)
    """SAC updates per batched step; None: the preset's."""


@dataclass(kw_only=True)
class OfflineSettings(_Group):
    """The dataset learners (cql, bc, iql)."""

    PATH: ClassVar[str] = "offline"
    gradient_steps: int | None = setting(low=1)
    """None: the preset's."""
    cql_alpha: float = setting(5.0, finite=True)
    """CQL's conservative weight."""
    batch_size: int = setting(256, low=1)
    """cql / iql: transitions per step."""


@dataclass(kw_only=True)
class PolicyTrainConfig(_Group):
    """Everything ``rwmu-train policy`` takes: the run's identity at the top, its settings in groups."""

    dataset: str
    """Dataset version (NAME@vN): start histories, real transitions (SAC), or the training data (cql, bc, iql)."""
    recipe: str = "paper"
    """The named recipe these settings came from (:data:`~rwmu_rl.recipes.RECIPES`; :meth:`from_recipe` fills its
    settings): recorded in the run's config and the policy's metadata."""
    algo: str = setting("mopo-ppo", choices=tuple(ALGORITHMS))
    """One of :data:`~rwmu_rl.policy_presets.ALGORITHMS`."""
    world_model: Path | None = setting(path=True)
    """World-model checkpoint; every learner but cql, bc and iql needs one."""
    catalog: Path | None = setting(path=True)
    """Catalog folder; None: ``$RWMU_CATALOG``, else ``~/.cache/rwmu/catalog``."""
    seed: int = 0
    device: str = "cpu"
    out: Path | None = setting(path=True)
    """Run folder; None: ``runs/policy/NAME-vN-ALGO[-lambdaL]``."""
    resume: bool = False
    budget: BudgetSettings = group(BudgetSettings)
    imagination: ImaginationSettings = group(ImaginationSettings)
    penalty: PenaltySettings = group(PenaltySettings)
    ppo: PPOSettings = group(PPOSettings)
    behaviour: BehaviourSettings = group(BehaviourSettings)
    sac: SACSettings = group(SACSettings)
    offline: OfflineSettings = group(OfflineSettings)

    def __post_init__(self) -> None:
        from rwmu_rl.recipes import RECIPES

        if self.recipe not in RECIPES:
            raise ImaginationError(f"`recipe` must be one of {', '.join(RECIPES)}, got {self.recipe!r}")
        super().__post_init__()
        # Checks of settings that do not fit together: here, so that they fail before any model loads.
        kind, ppo, behaviour = learner(self.algo), self.ppo, self.behaviour
        if kind == "sac" and (ppo.task_penalty_start != 1.0 or ppo.task_penalty_ramp):
            raise ImaginationError(f"--task-penalty-start / --task-penalty-ramp are a PPO curriculum; --algo "
                                   f"{self.algo} trains SAC: drop them")
        if behaviour.clone_epochs and kind in ("ppo", "sac"):
            if not behaviour.policy:
                raise ImaginationError("--behaviour-clone-epochs clones --behaviour-policy after each PPO update: "
                                       "give --behaviour-policy CKPT")
            if kind != "ppo":
                raise ImaginationError("--behaviour-clone-epochs clones --behaviour-policy after each PPO update: it "
                                       f"needs a PPO --algo (mopo-ppo, mbpo-ppo), not {self.algo}")

    # ---------------------------------------------------------------------------------------------- building
    @classmethod
    def from_settings(cls, **settings) -> PolicyTrainConfig:
        """A config from settings by key (``penalty_lambda``) or dotted name (``penalty.lambda``), as the CLI,
        a flat ``run.json`` and ``--set`` give them; the rest at their defaults.

        Raises:
            ImaginationError: a name that is no setting, one given twice, or a value out of range.
        """
        return _build(cls, cls.field_values(settings, "settings"))

    @classmethod
    def from_recipe(cls, recipe: str = "paper", **given) -> PolicyTrainConfig:
        """A config of recipe ``recipe`` (:data:`~rwmu_rl.recipes.RECIPES`); ``given`` settings (keys) win over it.

        Raises:
            ImaginationError: an unknown recipe, or one that needs a setting not given.
        """
        from rwmu_rl.recipes import recipe_settings

        given = cls.field_values(given, "settings")
        return _build(cls, {**recipe_settings(recipe, given, cls.field_values), "recipe": recipe})

    def with_settings(self, **settings) -> PolicyTrainConfig:
        """This config with ``settings`` (keys or dotted names) replaced, checked again."""
        return type(self).from_settings(**self.settings() | self.field_values(settings, "settings"))

    # ---------------------------------------------------------------------------------------------- reading
    def get(self, name: str) -> Any:
        """One setting by its key (``exits``) or dotted name (``imagination.exits.rule``)."""
        node: Any = self
        for attr in SETTING_PATHS[self.field_name(name, "get")]:
            node = getattr(node, attr)
        return node

    def settings(self) -> dict[str, Any]:
        """Every setting by its key (the CLI's ``dest``), in the tree's order."""
        return {key: self.get(key) for key in SETTING_PATHS}

    def to_dict(self) -> dict:
        """The settings as the tree of dotted names, JSON values (paths as strings): what ``run.json`` holds, and
        what ``--config`` reads back (so does a flat ``run.json`` of earlier runs)."""
        tree: dict = {}
        for dotted, key in DOTTED.items():
            *parents, leaf = dotted.split(".")
            node = tree
            for part in parents:
                node = node.setdefault(part, {})
            node[leaf] = _plain(self.get(key))
        return tree

    @classmethod
    def field_name(cls, name: str, where: str) -> str:
        """The key a setting's name stands for: itself (``exits``) or its dotted name's (``imagination.exits.rule``).

        Raises:
            ImaginationError: a name that is neither, with the nearest one; a group's name, with its settings.
        """
        if name in SETTING_PATHS:
            return name
        if name in SETTING_KEYS:
            return SETTING_KEYS[name]
        near = difflib.get_close_matches(name, [*SETTING_PATHS, *SETTING_KEYS], n=1)
        if name in GROUP_NAMES:
            what = "a group, not a setting: name one of " + ", ".join(k for k in SETTING_KEYS if k.startswith(name + "."))
        else:
            what = "no setting of `rwmu-train policy`" + (f" (did you mean {near[0]!r}?)" if near else "")
        raise ImaginationError(f"{where}: {name!r} is {what}; the settings are a run.json's keys or their dotted "
                               "names (`rwmu-train policy --settings` lists both)")

    @classmethod
    def field_values(cls, data: dict, where: str) -> dict:
        """``data`` (a ``run.json``, flat or a tree, or ``--set`` values) as settings by key: dotted names and
        nested groups become keys. ``where`` names the source in errors.

        Raises:
            ImaginationError: a name that is no setting, or one setting given twice.
        """

        def flat(node: dict, prefix: str = "") -> list[tuple[str, object]]:
            items = []
            for name, value in node.items():
                dotted = prefix + str(name)
                if isinstance(value, dict) and dotted in GROUP_NAMES:
                    items += flat(value, dotted + ".")
                else:
                    items.append((dotted, value))
            return items

        out: dict = {}
        for name, value in flat(data):
            key = cls.field_name(name, where)
            if key in out:
                raise ImaginationError(f"{where}: {name!r} sets `{key}`, which is given twice; give it once")
            out[key] = _typed(key, value)
        return out

    # ---------------------------------------------------------------------------------------------- derived
    @property
    def penalised(self) -> bool:
        return self.algo.startswith("mopo")

    def resolved_lambda(self) -> float:
        lam = self.penalty.lambda_
        return lam if lam is not None else default_lambda(self.algo)

    @property
    def preset_budget(self) -> PolicyPreset:
        """The budget of this learner's preset (what a None in :attr:`budget` means)."""
        return PRESETS[(learner(self.algo), self.budget.preset)]

    def resolved_budget(self) -> tuple[int, int, int]:
        """(num_envs, steps_per_env, iterations): the ones given, else the preset's."""
        b, p = self.budget, self.preset_budget
        return (p.num_envs if b.num_envs is None else b.num_envs,
                p.steps_per_env if b.steps_per_env is None else b.steps_per_env,
                p.iterations if b.iterations is None else b.iterations)


def _walk(cls: type, attrs: tuple[str, ...] = (), dotted: str = ""):
    """(key, attribute path, dotted name or None for a top-level setting, field) of every leaf of ``cls``."""
    for f in fields(cls):
        if "group" in f.metadata:
            yield from _walk(f.metadata["group"], (*attrs, f.name), f"{dotted}{_leaf(f)}.")
        else:
            yield _key(f), (*attrs, f.name), (dotted + _leaf(f)) if dotted else None, f


def _build(cls: type, values: dict[str, Any]):
    """``cls`` (a group, or the whole config) from settings by key; absent ones at their defaults."""
    kwargs = {}
    for f in fields(cls):
        if "group" in f.metadata:
            kwargs[f.name] = _build(f.metadata["group"], values)
        elif _key(f) in values:
            kwargs[f.name] = values[_key(f)]
    return cls(**kwargs)


def _typed(key: str, value, meta: dict | None = None):
    """A value as the config holds it: a JSON list as a tuple, a string as a Path where the setting is a path."""
    meta = meta or {**_NO_CHECKS, **LEAVES[key].metadata}
    if isinstance(value, list):
        value = tuple(value)
    if meta["path"]:
        return (tuple(Path(v) if isinstance(v, str) else v for v in value) if isinstance(value, tuple)
                else Path(value) if isinstance(value, str) else value)
    return value


def _plain(value):
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


LEAVES: dict[str, dataclasses.Field] = {key: f for key, _, _, f in _walk(PolicyTrainConfig)}
"""Key -> its dataclass field (default, checks)."""
SETTING_PATHS: dict[str, tuple[str, ...]] = {key: attrs for key, attrs, _, _ in _walk(PolicyTrainConfig)}
"""Key -> attribute path, every setting (``"penalty_lambda": ("penalty", "lambda_")``)."""
DOTTED: dict[str, str] = {dotted or key: key for key, _, dotted, _ in _walk(PolicyTrainConfig)}
"""Name in the tree (dotted, or the key itself at the top) -> key, every setting in the tree's order."""
SETTING_KEYS: dict[str, str] = {dotted: key for key, _, dotted, _ in _walk(PolicyTrainConfig) if dotted}
"""Dotted name -> key, the grouped settings (``"penalty.lambda": "penalty_lambda"``)."""
GROUP_NAMES: frozenset[str] = frozenset(".".join(k.split(".")[:i]) for k in SETTING_KEYS for i in range(1, k.count(".") + 1))
"""Every group's dotted name (``imagination``, ``imagination.exits``, ...)."""


DEFAULTS: dict[str, Any] = {
    key: f.default_factory() if f.default_factory is not dataclasses.MISSING else
    None if f.default is dataclasses.MISSING else f.default for key, f in LEAVES.items()}
"""Key -> default value, every setting (``dataset``, which has none: None); the CLI's option defaults."""


__all__ = ["DEFAULTS", "DOTTED", "GROUP_NAMES", "SETTING_KEYS", "SETTING_PATHS", "BehaviourSettings",
           "BudgetSettings", "ExitSettings", "HeadSettings", "ImaginationSettings", "NoiseSettings", "OfflineSettings",
           "PPOSettings", "PenaltySettings", "PolicyTrainConfig", "PushSettings", "SACSettings", "StartSettings",
           "default_lambda", "option", "setting"]
