"""What an imagination run is: the world model, the dataset of start histories, the task it scores, the
uncertainty penalty and its departures (``ImaginationConfig``; a policy's metadata stores it as plain data)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal, get_args

import torch

from rwmu_rl.errors import ImaginationError
from rwmu_rl.tasks.reach.config import ReachTaskConfig
from rwmu_rl.tasks.velocity.config import VelocityTaskConfig

HeadMode = Literal["random_per_env", "ensemble_mean", "head_trajectories"]
HEAD_MODES: tuple[str, ...] = get_args(HeadMode)
PenaltyForm = Literal["excess", "ratio"]
PENALTY_FORMS: tuple[str, ...] = get_args(PenaltyForm)
FallRule = Literal["followed_head", "any_head"]
FALL_RULES: tuple[str, ...] = get_args(FallRule)
Exits = Literal["termination_head", "head_and_rules"]
EXITS: tuple[str, ...] = get_args(Exits)
Starts = Literal["warm", "cold"]
"""How a reset encodes its start history (``ImaginationConfig.warmup``)."""
WARMUPS: tuple[str, ...] = get_args(Starts)
Feedback = Literal["mean", "sample"]
FEEDBACKS: tuple[str, ...] = get_args(Feedback)
Gravity = Literal["predicted", "integrated"]
GRAVITIES: tuple[str, ...] = get_args(Gravity)
ObsNoiseForm = Literal["gaussian", "uniform"]
OBS_NOISE_FORMS: tuple[str, ...] = get_args(ObsNoiseForm)
StartPlaces = Literal["anywhere", "episode_start"]
"""Where start histories lie in the dataset's episodes (``ImaginationConfig.starts``)."""
START_PLACES: tuple[str, ...] = get_args(StartPlaces)
BehaviourForm = Literal["penalty", "kernel"]
BEHAVIOUR_FORMS: tuple[str, ...] = get_args(BehaviourForm)
AUTHORS_OBS_NOISE = {"base_lin_vel": 0.1, "base_ang_vel": 0.2, "gravity": 0.05, "joint_pos": 0.01, "joint_vel": 1.5}
"""Half-widths of the authors' uniform policy observation noise (legged_gym / Isaac Lab's ANYmal-D velocity task:
m/s, rad/s, unit gravity, rad, rad/s), at ``obs_noise`` 1 with ``obs_noise_form`` 'uniform'."""
BEHAVIOUR_KERNEL_WIDTH_SQ = 0.25
"""The ``kernel`` behaviour term's squared width (action units^2): PPO's initial noise std (0.5), squared."""


@dataclass(kw_only=True)
class ImaginationConfig:
    """What the imagination environment runs: which world model, which start histories, which penalty."""

    world_model: str
    """Path of the world-model checkpoint (``rwmu-train world-model``'s best.pt or last.pt)."""
    dataset: str
    """Dataset version ``name@vN`` the start histories are drawn from (usually the model's training data)."""
    catalog: str | None = None
    """Catalog folder holding ``dataset``; None: $RWMU_CATALOG, else ~/.cache/rwmu/catalog."""
    num_envs: int = 4096
    """Imagined envs stepped in one batch (rwm-u.tex: 4096)."""
    history: int = 32
    """M: dataset frames each env's GRU state is encoded from at every reset (rwm-u.tex: 32)."""
    max_episode_length: int | None = None
    """Imagination horizon in steps; reaching it truncates (value bootstrapped). None: the task's episode
    length (1000 steps, 20 s at 50 Hz)."""
    restart_every: int = 0
    """Every this many steps every env restarts from a fresh dataset history, failed or not (the ones still
    running are truncated, their value bootstrapped): rwm-u.tex Algorithm 1 with the PPO rollout length (100),
    so that no imagined step lies further from the data than one iteration. 0: only failures and the horizon
    restart an env."""
    penalty_lambda: float = 1.0
    """lambda in r~ = r - lambda * u (rwm-u.tex: 1.0; 0 gives MBPO-PPO). Scaled by dt when the task scales its
    rewards by dt (``task.scale_rewards_by_dt``), as the authors' ``-1.0 * u * dt``."""
    penalty_reference: str = "none"
    """``none``: r - lambda * u (* dt), the paper's. Otherwise r - lambda * r_max * max(0, u / u_ref - 1), r_max the
    per-step reward of perfect tracking, u_ref the uncertainty of behaving like the data, measured before training
    over ``restart_every`` (else <= 100) steps: ``data``, the model predicting the logged frames from the logged
    frames before them; a policy checkpoint path (e.g. BC's, which imitates the data), that policy in this very
    imagination, closed loop. Behaving like the reference costs about nothing, so lambda = 1 never makes every
    imagined step worth less than a fall (:mod:`rwmu_rl.imagination.penalty`)."""
    penalty_form: PenaltyForm = "excess"
    """How u is priced against ``penalty_reference``'s level (unused when it is ``none``). ``excess``:
    lambda * r_max * max(0, u / u_ref - 1), nothing up to the level. ``ratio``: lambda * r_max * u / u_ref, the paper's
    penalty in the task's own units: lambda 1 at the reference's uncertainty costs what perfect tracking earns per
    step, whatever the task's state width or reward scale. At the collecting expert's u the raw lambda * u * dt is
    1.5x r_max on the arm (5x for an untrained policy) and 0.5x on the quadruped (docs/results/arm.md, the penalty in the task's units)."""
    penalty_model: str | None = None
    """A second world-model checkpoint whose heads price the uncertainty instead of the dynamics model's, e.g. one
    trained on the target domain's data alone (``rwmu-train world-model --dataset anymal-real@v1``). It follows the
    imagined trajectory teacher-forced (warmed up on the same histories, stepped on the same imagined states and
    actions), and u is its heads' one-step disagreement there: how far the step lies from *its* data. The mix's model
    is sure of dynamics off the real data because the sim data covers them (docs/results/quadruped.md, 2026-12-17); a real-only model
    is not. A departure from the paper, whose u comes from the model that imagines. None: the dynamics model's."""
    ensemble_with: tuple[str, ...] = ()
    """Further world-model checkpoints, trained apart on the same robot's data, whose heads join the dynamics
    model's (``rwmu_models.stack.ModelStack``, a deep ensemble of K models x B heads): the env follows one of all
    the heads, u is the spread of all their means (in ``world_model``'s normalized units), and ``any_head`` falls
    cover every member's trajectories. A departure from the paper, whose heads share one GRU. Measured (docs/results/quadruped.md,
    tenth session, three quadruped models): four from-scratch gaits are imagined to fall 83-92% of 100-step episodes,
    above the online standers' 68-76% (one model: the ninth session's exploit 15.6%, below them), at the price of
    24-25% for the walkers. Each step costs K models' steps. (): the one model alone, as the paper."""
    behaviour_policy: str | None = None
    """A policy checkpoint that imitates the data (``rwmu-train policy --algo bc``) to keep PPO near: every imagined
    step also costs ``behaviour_weight * r_max * mean_j (a_j - a_bc_j)^2``, a_bc the checkpoint's mean action on the
    same observation (raw action units; a behaviour-regularised reward as BRAC's value penalty, and BREMEN's BC
    start plus trust region in spirit). A departure from the paper, which has only the uncertainty penalty: kept
    for the case the ensemble does not see where the model is wrong (docs/results/quadruped.md, 2026-12-17). None: off."""
    behaviour_weight: float = 1.0
    """Weight of the ``behaviour_policy`` term: at 1, an RMS deviation of one action unit (``action_scale`` rad,
    0.5 on the quadruped) costs what perfect tracking earns per step (``r_max``)."""
    behaviour_form: BehaviourForm = "penalty"
    """``penalty``: the cost above. ``kernel``: a bonus ``behaviour_weight * r_max * exp(-mean_j (a_j - a_bc_j)^2
    / w^2)`` instead (DeepMimic's imitation reward; ``w^2 = BEHAVIOUR_KERNEL_WIDTH_SQ``, PPO's initial noise std
    squared, so acting as BC with that noise earns e^-1 of it). Bounded and never negative, so ending an episode
    never pays: from a random policy the penalty cost 5x the task's best reward per step and PPO learned to fall
    (docs/results/quadruped.md, ninth session)."""
    head_mode: HeadMode = "random_per_env"
    """``random_per_env``: each env follows one randomly drawn head's mean until reset (the authors'); the heads
    are read from that one trajectory's GRU state, and u is their one-step disagreement. ``ensemble_mean``: every
    env follows the ensemble mean. ``head_trajectories``: every head runs its own trajectory under the env's
    actions, fed back its own predictions as in training (``WorldModel.step_heads``; B times the GRU work); the
    env shows one randomly drawn head's, and u is the spread of the B trajectories, which grows as they part.
    Measured (docs/results/quadruped.md, 2026-12-17): it ranks two policies that fall on "real" 1.4-1.8x above BC, where the shared
    state ranked one below; yet PPO from BC still found actions whose imagined u is lower than BC's and fell."""
    fall_rule: FallRule = "followed_head"
    """Which heads' predictions can end an episode as a failure under ``head_trajectories``. ``followed_head``: the
    one the env shows (task rules on its state and contacts, its termination head). ``any_head``: the env fails as
    soon as any head's own trajectory meets the task's failure rules or its termination head fires, a pessimistic
    ensemble in the spirit of MOReL's halting where the models disagree (a departure from the paper). Measured
    (docs/results/quadruped.md, ninth session): it sees an old from-scratch exploit fall (38% vs 1.2% of 100-step episodes), yet PPO
    trained under it found a gait every head agrees on, which falls on real. Other head modes have one
    trajectory, so only ``followed_head`` applies there."""
    feedback: Feedback = "mean"
    """What the next imagined state is: the followed head's mean, or a draw from its predicted Gaussian
    (``mean + std * eps``, as the model is trained with ``--feedback sample``): imagined states then scatter as the
    model says the robot's do, and a policy must hold up under that."""
    history_pool: int = 0
    """0: every reset warms the GRU up on its freshly drawn history (M - 1 GRU steps per reset). P > 0: encode
    P histories drawn once at start (the same GRU states, exactly) and let resets draw from them: no GRU work
    per reset, at the price of P distinct start histories instead of every window of the dataset."""
    uncertainty: str | None = None
    """Epistemic definition ``STAT-REDUCE[-SPACE]`` (``UncertaintyConfig.parse``), e.g. ``std-sum`` for the
    authors' code; None: the checkpoint's (by default the paper's ``var-mean``). lambda's scale follows it."""
    obs_noise: float = 0.0
    """Gaussian noise on the policy observation, as a multiple of the ``real`` domain's sensor noise (1.0: lin vel
    0.05 m/s, ang vel 0.05 rad/s, gravity 0.02, joint vel 0.1 rad/s); 0: clean. Rewards use the clean state."""
    domain: str = "real"
    """The world a domain-conditioned world model (``rwmu-train world-model --domain-input``) imagines: its domain
    one-hot at every GRU input, the start histories' included, so start from that domain's data (e.g. the real
    part, ``anymal-real@v1``) to keep history and flag consistent. Ignored by a model without a domain input."""
    starts: StartPlaces = "anywhere"
    """Where start histories lie: ``anywhere`` in the dataset's episodes (rwm-u.tex: dataset states), or only at
    each episode's ``episode_start`` (its first M frames: the robot M steps after its reset), the like-for-like
    start for comparing with ``rwmu-eval policy``, whose episodes begin at reset."""
    gravity: Gravity = "predicted"
    """Imagined projected gravity: the model's ``predicted`` one (on the unit sphere), or ``integrated``, the last
    one rotated by the step's mean predicted angular velocity (legged robots; a departure from the paper, a
    kinematic identity the model's outputs need not keep). Open loop under gaits the data lacks, the model's
    gravity keeps the base level while its roll and pitch rates still turn it (docs/results/quadruped.md, eighteenth session)."""
    termination_threshold: float = 0.5
    """A predicted termination probability above this ends the episode as a failure."""
    exits: Exits = "termination_head"
    """What ends an imagined episode as a failure. ``termination_head`` (the authors' and DESIGN's default): only
    the world model's termination head (trained on the task's failure label) and a diverged prediction.
    ``head_and_rules``: also the task's failure rules on the predicted state and contacts (tilt, a terminating
    contact's probability), rwmu's exits before the twentieth session: they give PPO more ways to end an episode."""
    warmup: Starts = "warm"
    """How a reset encodes its start. ``warm``: the GRU runs over the first M - 1 frames of the drawn history
    (rwm-u.tex Algorithm 1's dataset histories). ``cold``: only the history's last frame, from a zero GRU state,
    as the authors' offline code does at every reset (REFERENCE "The authors' offline recipe"; measured on one
    model: cold starts call 66% of kick falls with 32% false alarms, warm ones 6% with 0%)."""
    push_interval: tuple[int, int] = (0, 0)
    """Imagined pushes: every U[lo, hi] steps (drawn per env) the predicted base x and y velocity get a
    U(-push_speed, push_speed) kick, as the authors' imagination does (48-96 steps, 0.5 m/s). (0, 0): none."""
    push_speed: float = 0.5
    """Largest push per axis, m/s."""
    only_positive_rewards: bool = False
    """Clip each step's total reward (the task's, the behaviour term, minus the penalty) at 0, as legged_gym's
    ``only_positive_rewards``: with no step worth less than nothing, ending an episode never pays. A departure from
    the paper and the authors' code (which clip nothing), for the case their lambda makes every imagined step of a
    walk net negative and PPO learns to fall (experiment 009)."""
    obs_noise_form: ObsNoiseForm = "gaussian"
    """``gaussian``: ``obs_noise`` times the ``real`` robot's sensor noise stds. ``uniform``: the authors' policy
    observation noise U(-n, n), n = ``obs_noise`` times (lin vel 0.1, ang vel 0.2, gravity 0.05, joint pos 0.01,
    joint vel 1.5; command and last action clean)."""
    task: VelocityTaskConfig | ReachTaskConfig | None = None
    """Reward, termination and command settings; contacts count above ``task.contact_threshold`` (0.5). None: the
    task of the dataset's robot in the task registry (``VelocityTaskConfig.anymal_d()`` for ``anymal_d``, the G1's
    for ``unitree_g1``, ``ReachTaskConfig()`` for ``franka_reach``), filled in when the env is built."""
    action_scale: float | None = None
    """Joint target offset (rad) per unit of policy action, as ``VelocityEnv``; None: the registry's for the task
    (0.5 quadruped, 0.25 humanoid), filled in when the env is built."""
    seed: int = 0
    """Seed of history draws, heads and commands."""
    device: str = "cpu"
    """Torch device of the model, the dataset columns and every env tensor."""

    def __post_init__(self):
        if isinstance(self.task, dict):
            self.task = _task_from_dict(self.task)
        for name, low in (("num_envs", 1), ("history", 2), ("history_pool", 0), ("restart_every", 0)):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < low:
                hint = " (a reset re-encodes a history of M frames, never a single frame)" if name == "history" else ""
                raise ImaginationError(f"`{name}` must be an integer >= {low}, got {value!r}{hint}")
        if self.max_episode_length is not None and (not isinstance(self.max_episode_length, int)
                                                    or self.max_episode_length < 1):
            raise ImaginationError(f"`max_episode_length` must be None or an integer >= 1, "
                                   f"got {self.max_episode_length!r}")
        if not (math.isfinite(self.penalty_lambda) and self.penalty_lambda >= 0):
            raise ImaginationError(f"`penalty_lambda` must be a finite number >= 0, got {self.penalty_lambda!r}")
        if self.gravity not in GRAVITIES:
            raise ImaginationError(f"`gravity` must be {_either(GRAVITIES)}, got {self.gravity!r}")
        if self.starts not in START_PLACES:
            raise ImaginationError(f"`starts` must be {_either(START_PLACES)}, got {self.starts!r}")
        if self.starts == "episode_start" and self.penalty_reference == "data":
            raise ImaginationError("`penalty_reference` 'data' measures u along logged windows from any start; "
                                   "with `starts` 'episode_start' use a policy checkpoint or 'none'")
        if self.penalty_reference not in ("none", "data") and not Path(self.penalty_reference).is_file():
            raise ImaginationError(f"`penalty_reference` must be 'none', 'data' or a policy checkpoint, got "
                                   f"{self.penalty_reference!r} (no such file)")
        if self.penalty_form not in PENALTY_FORMS:
            raise ImaginationError(f"`penalty_form` must be one of {', '.join(PENALTY_FORMS)}, got "
                                   f"{self.penalty_form!r}")
        if self.penalty_model is not None and not Path(self.penalty_model).is_file():
            raise ImaginationError(f"`penalty_model` {self.penalty_model!r}: no such file; give a world-model checkpoint "
                                   "such as `rwmu-train world-model`'s best.pt")
        self.ensemble_with = tuple(str(p) for p in self.ensemble_with)
        for path in self.ensemble_with:
            if not Path(path).is_file():
                raise ImaginationError(f"`ensemble_with` {path!r}: no such file; give world-model checkpoints such "
                                       "as `rwmu-train world-model`'s best.pt")
        if self.behaviour_policy is not None and not Path(self.behaviour_policy).is_file():
            raise ImaginationError(f"`behaviour_policy` {self.behaviour_policy!r}: no such file; give a policy "
                                   "checkpoint such as `rwmu-train policy --algo bc`'s policy.pt")
        if not (math.isfinite(self.behaviour_weight) and self.behaviour_weight >= 0):
            raise ImaginationError(f"`behaviour_weight` must be a finite number >= 0, got {self.behaviour_weight!r}")
        if self.behaviour_form not in BEHAVIOUR_FORMS:
            raise ImaginationError(f"`behaviour_form` must be one of {', '.join(BEHAVIOUR_FORMS)}, got "
                                   f"{self.behaviour_form!r}")
        if self.feedback not in FEEDBACKS:
            raise ImaginationError(f"`feedback` must be {_either(FEEDBACKS)}, got {self.feedback!r}")
        if self.head_mode not in HEAD_MODES:
            raise ImaginationError(f"`head_mode` must be one of {', '.join(HEAD_MODES)}, got {self.head_mode!r}")
        if self.fall_rule not in FALL_RULES:
            raise ImaginationError(f"`fall_rule` must be one of {', '.join(FALL_RULES)}, got {self.fall_rule!r}")
        if self.fall_rule == "any_head" and self.head_mode != "head_trajectories":
            raise ImaginationError("`fall_rule` 'any_head' needs `head_mode` 'head_trajectories' (every head on its "
                                   f"own trajectory), got {self.head_mode!r}")
        if not isinstance(self.domain, str) or not self.domain:
            raise ImaginationError(f"`domain` must be a domain name such as 'real' or 'sim', got {self.domain!r}")
        if self.exits not in EXITS:
            raise ImaginationError(f"`exits` must be one of {', '.join(EXITS)}, got {self.exits!r}")
        if self.warmup not in WARMUPS:
            raise ImaginationError(f"`warmup` must be {_either(WARMUPS)}, got {self.warmup!r}")
        if self.obs_noise_form not in OBS_NOISE_FORMS:
            raise ImaginationError(f"`obs_noise_form` must be {_either(OBS_NOISE_FORMS)}, got "
                                   f"{self.obs_noise_form!r}")
        self.push_interval = tuple(self.push_interval)
        lo_hi = self.push_interval
        if (len(lo_hi) != 2 or not all(isinstance(v, int) and not isinstance(v, bool) for v in lo_hi)
                or not (lo_hi == (0, 0) or 1 <= lo_hi[0] <= lo_hi[1])):
            raise ImaginationError(f"`push_interval` must be (0, 0) or integers 1 <= lo <= hi, got {self.push_interval!r}")
        if not (math.isfinite(self.push_speed) and self.push_speed >= 0):
            raise ImaginationError(f"`push_speed` must be a finite number >= 0, got {self.push_speed!r}")
        if not 0.0 < self.termination_threshold < 1.0:
            raise ImaginationError(f"`termination_threshold` must be in (0, 1), got {self.termination_threshold!r}")
        if self.action_scale is not None and not self.action_scale > 0:
            raise ImaginationError(f"`action_scale` must be > 0, got {self.action_scale!r}")
        if not (math.isfinite(self.obs_noise) and self.obs_noise >= 0):
            raise ImaginationError(f"`obs_noise` must be a finite number >= 0, got {self.obs_noise!r}")
        if self.uncertainty is not None:
            from rwmu_models.config import UncertaintyConfig
            from rwmu_models.errors import ModelError

            try:
                UncertaintyConfig.parse(self.uncertainty)
            except ModelError as err:
                raise ImaginationError(f"`uncertainty`: {err}") from None
        try:
            torch.device(self.device)
        except (RuntimeError, TypeError):
            raise ImaginationError(f"`device` must be a torch device such as 'cpu' or 'cuda', got {self.device!r}") \
                from None

    @property
    def horizon_steps(self) -> int:
        """Steps before an imagined episode times out."""
        return self.max_episode_length or self.resolved_task.episode_length_steps

    @property
    def resolved_task(self) -> VelocityTaskConfig | ReachTaskConfig:
        """``task``, or the quadruped's until an env has filled in the dataset's."""
        return self.task if self.task is not None else VelocityTaskConfig.anymal_d()

    @property
    def penalty_unit(self) -> float:
        """The raw penalty's factor on u per unit of lambda: dt when the task scales rewards by dt, else 1."""
        task = self.resolved_task
        return task.dt_s if task.scale_rewards_by_dt else 1.0

    @property
    def penalty_scale(self) -> float:
        """Factor on u in the reward under the raw penalty: lambda * :attr:`penalty_unit`."""
        return self.penalty_lambda * self.penalty_unit

    def to_dict(self) -> dict[str, Any]:
        """Plain data for JSON (policy metadata)."""
        return asdict(self)


def _either(choices: tuple[str, ...]) -> str:
    """``'a' or 'b'``: two choices as an error message names them."""
    return " or ".join(repr(c) for c in choices)


def _task_from_dict(d: dict) -> VelocityTaskConfig | ReachTaskConfig:
    from rwmu_rl.tasks.reach.config import ReachRewardWeights, TargetConfig
    from rwmu_rl.tasks.velocity.config import CommandConfig, RewardWeights, SafeCommandConfig

    d = dict(d)
    if "targets" in d:  # the reach task's (JSON turns its range tuples into lists; TargetConfig takes them back)
        return ReachTaskConfig(**d | {"weights": ReachRewardWeights(**d.get("weights", {})),
                                      "targets": TargetConfig(**d["targets"])})
    d["weights"] = RewardWeights(**d.get("weights", {}))
    d["commands"] = CommandConfig(**d.get("commands", {}))
    d["safe_commands"] = SafeCommandConfig(**d.get("safe_commands", {}))
    return VelocityTaskConfig(**d)


__all__ = ["AUTHORS_OBS_NOISE", "BEHAVIOUR_FORMS", "BEHAVIOUR_KERNEL_WIDTH_SQ", "EXITS", "FALL_RULES", "FEEDBACKS",
           "GRAVITIES", "HEAD_MODES", "OBS_NOISE_FORMS", "PENALTY_FORMS", "START_PLACES", "WARMUPS", "BehaviourForm",
           "Exits", "FallRule", "Feedback", "Gravity", "HeadMode", "ImaginationConfig", "ObsNoiseForm", "PenaltyForm",
           "StartPlaces", "Starts"]
