"""The terms an imagined step runs over, in the manner of mjlab's managers: chosen once from the config.

The paper's loop (:meth:`ImaginationEnv.step`) predicts, scores and ends episodes; every choice of how is a term
here, so that a departure from the paper is one more entry in a list instead of a branch in the loop:

- penalty terms: what u costs (``lambda * u``, or relative to a reference level);
- reward terms: what is added to the task's reward (the behaviour term), each logged as ``reward/<name>``;
- exit terms: what ends an episode as a failure (termination head, non-finite state, any head's fall, task rules);
- time-out terms: what truncates it (the horizon, Algorithm 1's restarts);
- observation-noise terms: what the policy sees on top of the clean observation;
- event terms: what happens to the imagined state after a step is scored (pushes);
- floor terms: what bounds the step's total reward (legged_gym's clipping at 0).

A term reads the env it belongs to (its settings live in ``env.cfg``) and the :class:`StepContext`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import torch

from rwmu_rl.errors import ImaginationError
from rwmu_rl.imagination.config import AUTHORS_OBS_NOISE, ImaginationConfig
from rwmu_rl.imagination.penalty import behaviour_term, relative_penalty
from rwmu_rl.imagination.predict import PenaltyModelPrice
from rwmu_rl.imagination.tasks import ImaginedTask, ImaginedVelocity

if TYPE_CHECKING:
    from rwmu_rl.imagination.env import ImaginationEnv


@dataclass
class StepContext:
    """One imagined step ``s -> s'`` as the terms see it; every tensor has num_envs rows."""

    obs: torch.Tensor
    """The observation the policy acted on (num_envs, num_obs)."""
    pred: dict[str, torch.Tensor]
    """The model's output for the step (:meth:`WorldModel.step`, with the followed head's picks)."""
    next_state: torch.Tensor
    """s', projected and with diverged envs held at s (num_envs, state_dim)."""
    contacts: torch.Tensor | None
    """Predicted contact probabilities (num_envs, P); None for a robot without any."""
    finite: torch.Tensor
    """(num_envs,) bool: the prediction is finite (a diverged env earns nothing and ends)."""
    epistemic: torch.Tensor
    """u priced this step (num_envs,), non-finite values as 0."""
    failed: torch.Tensor
    """(num_envs,) bool: the task's failure rules on s'."""


# ------------------------------------------------------------------------------------------- penalty
class RawPenalty:
    """``lambda * u`` (times dt where the task scales rewards by dt): the paper's MOPO penalty."""

    def __call__(self, env: ImaginationEnv, ctx: StepContext) -> torch.Tensor:
        return env.cfg.penalty_scale * ctx.epistemic


class RelativePenalty:
    """``lambda * r_max * f(u / u_data)``: u priced against the reference level ``env.u_data``
    (:func:`~rwmu_rl.imagination.penalty.relative_penalty`)."""

    def __call__(self, env: ImaginationEnv, ctx: StepContext) -> torch.Tensor:
        c = env.cfg
        return c.penalty_lambda * relative_penalty(ctx.epistemic, env.u_data, env.r_max, c.penalty_form)


# ------------------------------------------------------------------------------------------- reward
class BehaviourReward:
    """The ``behaviour_policy`` term on the observation the policy acted on
    (:func:`~rwmu_rl.imagination.penalty.behaviour_term`)."""

    name = "behaviour"

    def __init__(self, policy: torch.nn.Module):
        self.policy = policy

    def __call__(self, env: ImaginationEnv, ctx: StepContext) -> torch.Tensor:
        deviation = (env.action - self.policy(ctx.obs)).square().mean(dim=1)
        c = env.cfg
        return behaviour_term(deviation, c.behaviour_weight, env.r_max, c.behaviour_form)


class PositiveRewards:
    """The step's total reward clipped at 0 (``only_positive_rewards``, legged_gym's): ending never pays."""

    def __call__(self, env: ImaginationEnv, reward: torch.Tensor) -> torch.Tensor:
        return reward.clamp(min=0.0)


# ------------------------------------------------------------------------------------------- exits
class TerminationHead:
    """The followed prediction's termination probability above ``termination_threshold`` (the paper's exit)."""

    key = "predicted"

    def __call__(self, env: ImaginationEnv, ctx: StepContext) -> torch.Tensor:
        return ctx.pred["termination"] > env.cfg.termination_threshold


class NonFinite:
    """A diverged prediction: nothing can be scored from it."""

    key = "nonfinite"

    def __call__(self, env: ImaginationEnv, ctx: StepContext) -> torch.Tensor:
        return ~ctx.finite


class TaskRules:
    """The task's failure rules on the followed state and contacts (``exits`` 'head_and_rules'); their causes are
    logged by the task."""

    key = None

    def __call__(self, env: ImaginationEnv, ctx: StepContext) -> torch.Tensor:
        return ctx.failed


class AnyHeadTermination:
    """Any head's own termination head fires (``fall_rule`` 'any_head', MOReL-like pessimism)."""

    key = "predicted"

    def __call__(self, env: ImaginationEnv, ctx: StepContext) -> torch.Tensor:
        return (ctx.pred["head_termination"] > env.cfg.termination_threshold).any(dim=0)


class AnyHeadRules:
    """Any head's own trajectory meets the task's failure rules (``fall_rule`` 'any_head' with 'head_and_rules')."""

    key = "predicted"

    def __call__(self, env: ImaginationEnv, ctx: StepContext) -> torch.Tensor:
        contacts = ctx.pred["head_privileged"]
        return env.scorer.failures(env.head_state, contacts if contacts.shape[-1] else None).any(dim=0)


# ------------------------------------------------------------------------------------------- time-outs
class Horizon:
    """The imagination horizon (``max_episode_length``) is reached."""

    def __call__(self, env: ImaginationEnv) -> torch.Tensor:
        return env.episode_length_buf >= env.max_episode_length


class RestartEvery:
    """Every ``restart_every`` steps every env restarts from a fresh dataset history (rwm-u.tex Algorithm 1)."""

    def __call__(self, env: ImaginationEnv) -> torch.Tensor:
        due = env.steps_since_restart >= env.cfg.restart_every
        if due:
            env.steps_since_restart = 0
        return torch.full((env.num_envs,), due, dtype=torch.bool, device=env.device)


# ------------------------------------------------------------------------------------------- observation noise
class GaussianObsNoise:
    """Zero-mean Gaussian noise of per-entry ``std`` (num_obs,): the real robot's sensors."""

    def __init__(self, std: torch.Tensor):
        self.std = std

    def __call__(self, env: ImaginationEnv, obs: torch.Tensor) -> torch.Tensor:
        return obs + self.std * torch.randn(obs.shape, generator=env._gen, device=env.device)


class UniformObsNoise:
    """U(-n, n) noise of per-entry half-widths ``n`` (num_obs,): the authors' policy observation noise."""

    def __init__(self, half_width: torch.Tensor):
        self.half_width = half_width

    def __call__(self, env: ImaginationEnv, obs: torch.Tensor) -> torch.Tensor:
        return obs + self.half_width * (2 * torch.rand(obs.shape, generator=env._gen, device=env.device) - 1)


# ------------------------------------------------------------------------------------------- events
class Push:
    """Kick the base x, y velocity of running envs whose push timer ran out (the authors' imagined pushes), after
    the step is scored, so that the next observation and step see it, as Isaac Lab's interval events."""

    def __init__(self, cols: list[int], device: torch.device):
        self.cols = torch.tensor(cols, device=device)

    def __call__(self, env: ImaginationEnv, running: torch.Tensor) -> None:
        env.push_timer -= 1
        due = running & (env.push_timer <= 0)
        if not due.any():
            return
        ids = due.nonzero().squeeze(-1)
        kick = env.cfg.push_speed * (2 * torch.rand(len(ids), 2, generator=env._gen, device=env.device) - 1)
        env.state[ids[:, None], self.cols] += kick
        if env.trajectories:  # every head's trajectory is kicked alike
            env.head_state[:, ids[:, None], self.cols] += kick
        self.reset(env, ids)

    def reset(self, env: ImaginationEnv, ids: torch.Tensor) -> None:
        """Draw the steps until the next push of the envs ``ids``, U[lo, hi]."""
        lo, hi = env.cfg.push_interval
        env.push_timer[ids] = torch.randint(lo, hi + 1, (len(ids),), generator=env._gen, device=env.device)


# ------------------------------------------------------------------------------------------- selection
@dataclass
class Terms:
    """The term lists of one imagination, in the order they run."""

    penalty: list = field(default_factory=list)
    reward: list = field(default_factory=list)
    exits: list = field(default_factory=list)
    time_outs: list = field(default_factory=list)
    obs_noise: list = field(default_factory=list)
    events: list = field(default_factory=list)
    pricing: list = field(default_factory=list)
    """Models that price u instead of the dynamics model's heads (``penalty_model``)."""
    floors: list = field(default_factory=list)
    """What bounds the total reward, in order (``only_positive_rewards``)."""


def make_terms(c: ImaginationConfig, scorer: ImaginedTask, *, behaviour: torch.nn.Module | None,
               penalty_model: bool, device: torch.device) -> Terms:
    """The terms ``c`` asks for; the penalty starts raw (:func:`relative_to_reference` swaps it once measured).

    Raises:
        ImaginationError: a legged robot's departure (uniform noise, pushes) asked of the arm.
    """
    legged = isinstance(scorer, ImaginedVelocity)
    terms = Terms(penalty=[RawPenalty()], exits=[TerminationHead()], time_outs=[Horizon()])
    if behaviour is not None:
        terms.reward.append(BehaviourReward(behaviour))
    if c.fall_rule == "any_head":
        terms.exits.append(AnyHeadTermination())
        if c.exits == "head_and_rules":
            terms.exits.append(AnyHeadRules())
    terms.exits.append(NonFinite())
    if c.exits == "head_and_rules":
        terms.exits.append(TaskRules())
    if c.restart_every:
        terms.time_outs.append(RestartEvery())
    if c.obs_noise > 0:
        terms.obs_noise.append(_obs_noise(c, scorer, legged, device))
    if c.push_interval != (0, 0):
        if not legged:
            raise ImaginationError("`push_interval`: imagined pushes kick a legged robot's base; the arm has none")
        terms.events.append(Push(scorer.lin_vel_cols[:2], device))
    if penalty_model:
        terms.pricing.append(PenaltyModelPrice())
    if c.only_positive_rewards:
        terms.floors.append(PositiveRewards())
    return terms


def relative_to_reference(terms: Terms) -> None:
    """Price u against the reference level ``env.u_data`` from now on, instead of raw."""
    terms.penalty = [RelativePenalty() if isinstance(t, RawPenalty) else t for t in terms.penalty]


def _obs_noise(c: ImaginationConfig, scorer: ImaginedTask, legged: bool, device: torch.device):
    if c.obs_noise_form == "uniform":
        if not legged:
            raise ImaginationError("`obs_noise_form` 'uniform' is the legged robots' (the authors' ANYmal noise); "
                                   "use 'gaussian' for the arm")
        from rwmu_rl.tasks.velocity.observations import observation_noise_std

        return UniformObsNoise(c.obs_noise * observation_noise_std(scorer.num_actions, **AUTHORS_OBS_NOISE).to(device))
    if legged:
        from rwmu_rl.envs.domains import real_domain

        real = real_domain(scorer.task.robot)
    else:
        from rwmu_rl.envs.arm_domains import arm_real_domain

        real = arm_real_domain()
    return GaussianObsNoise(c.obs_noise * scorer.noise_std(real).to(device))


__all__ = ["AnyHeadRules", "AnyHeadTermination", "BehaviourReward", "GaussianObsNoise", "Horizon", "NonFinite", "Push",
           "RawPenalty", "RelativePenalty", "RestartEvery", "StepContext", "TaskRules", "TerminationHead", "Terms",
           "UniformObsNoise", "make_terms", "relative_to_reference"]
