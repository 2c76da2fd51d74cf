"""The imagination environment: a world model stepped as a batched rsl_rl ``VecEnv`` (MOPO-PPO, rwm-u.tex).

Each env starts from an M-frame history drawn from the dataset (a window inside one episode with no
failure in it), re-encoded into the GRU state on every reset: the model warms up on the first M - 1
(state, action) pairs and the M-th state is stepped with the policy's action, which equals a
teacher-forced pass over the M frames (``WorldModel.warmup``). The authors' code restarts from one frame;
we do not. Every step predicts the next state for all envs in one batched ``model.step`` (one head per
env until reset, as the authors, the ensemble mean, or every head on its own trajectory: ``head_mode``), scores
it with the task's own reward and termination functions on the predicted state and contact probabilities, and
subtracts the uncertainty penalty ``lambda * u`` (times dt when the task scales its rewards by dt, as the authors' ``-1.0 * u * dt``):

    r~ = sum_i w_i f_i(s') * dt - lambda * u * dt        (rwm-u.tex, MOPO-PPO; dt per ``scale_rewards_by_dt``)

Failures (predicted termination probability above the threshold, or a task termination of the
predicted state) terminate; the horizon truncates and is reported in ``extras["time_outs"]`` so that
PPO bootstraps it. The policy acts in joint-offset space as on the robot: ``targets = q_0 + 0.5 a``.

The loop below is the paper's; which heads an env follows is a predictor (:mod:`.predict`), and every other choice
(the penalty's form, the behaviour term, the exits, the time-outs, observation noise, pushes) is a term chosen once
from the config (:mod:`.terms`). Loading and checking the models, the dataset and the policies is
:func:`~rwmu_rl.imagination.build.build_imagination`'s.
"""

from __future__ import annotations

import logging
import operator
from functools import reduce
from pathlib import Path

import torch
from tensordict import TensorDict

from rwmu_data.dataset import Frames
from rwmu_data.profile import Profile
from rwmu_models.model import WorldModel
from rwmu_rl.errors import ImaginationError
from rwmu_rl.imagination.build import build_imagination, history_rows
from rwmu_rl.imagination.config import HEAD_MODES, HeadMode, ImaginationConfig
from rwmu_rl.imagination.loading import load_fitting_policy
from rwmu_rl.imagination.penalty import data_uncertainty
from rwmu_rl.imagination.predict import make_predictor
from rwmu_rl.imagination.starts import StartHistories
from rwmu_rl.imagination.stats import ImaginationStats
from rwmu_rl.imagination.tasks import ImaginedVelocity
from rwmu_rl.imagination.terms import GaussianObsNoise, StepContext, UniformObsNoise, make_terms, relative_to_reference
from rwmu_rl.tasks.state import RobotState

log = logging.getLogger(__name__)


class ImaginationEnv:
    """Batched imagined velocity tracking on a world model, with rsl_rl's VecEnv interface.

    Attributes follow rsl_rl: ``num_envs``, ``num_actions``, ``max_episode_length``, ``episode_length_buf``
    (num_envs,), ``device``, ``cfg``. Per-env model state lives in plain tensors: ``state``
    (num_envs, state_dim) the current raw state, ``hidden`` (gru_layers, num_envs, gru_hidden) the GRU
    state before it, ``head`` (num_envs,) the head each env follows, ``history_start`` (num_envs,) the
    dataset row its last reset's history began at. ``last_prediction`` is the model's last :meth:`WorldModel.step`
    output; its ``epistemic`` is the u that was priced (the ``penalty_model``'s when there is one, the dynamics
    model's then in ``dynamics_epistemic``).
    """

    def __init__(self, config: ImaginationConfig, *, model: WorldModel | None = None,
                 histories: StartHistories | Frames | None = None, profile: Profile | None = None):
        """Build the imagination's parts (:func:`build_imagination`), choose its terms, and reset every env.

        Args:
            config: the imagination settings.
            model: a world model to use instead of loading ``config.world_model`` (tests, notebooks).
            histories: start histories (or a dataset's frames) instead of reading ``config.dataset``.
            profile: the robot profile of the layouts; None: the dataset's (or the task's robot).

        Raises:
            ImaginationError: the model, the dataset and the task disagree on widths or robot.
        """
        self.cfg = c = config
        self.device = torch.device(c.device)
        parts = build_imagination(c, model=model, histories=histories, profile=profile)
        self.model, self.penalty_model, self.histories = parts.model, parts.penalty_model, parts.histories
        self.domain, self.penalty_domain = parts.domain, parts.penalty_domain
        """Index of ``config.domain`` in a domain-conditioned model's domains; None for a model without them."""
        self.task, self.profile, self.scorer, self._gen = parts.task, parts.profile, parts.scorer, parts.generator
        self.behaviour, self._pool_start, self._pool_hidden = parts.behaviour, parts.pool_start, parts.pool_hidden
        self.dataset_ref, self.model_lineage = parts.dataset_ref, parts.model_lineage
        self.uncertainty = self.model.config.uncertainty.name
        self.num_envs = n = c.num_envs
        self.num_actions, self.num_obs = self.scorer.num_actions, self.scorer.num_obs
        self.max_episode_length = c.horizon_steps
        self.ensemble_size = self.model.config.ensemble_size
        self.default_pose = self.scorer.default_pose
        self.r_max = self.scorer.r_max
        """Per-step reward of perfect tracking: the unit of the relative and behaviour penalties."""
        self.terms = make_terms(c, self.scorer, behaviour=self.behaviour, penalty_model=self.penalty_model is not None,
                                device=self.device)
        self.predictor = make_predictor(c.head_mode, c.feedback)
        self.trajectories = c.head_mode == "head_trajectories"
        self._allocate(n)
        self.stats = ImaginationStats(self.device)
        self.steps_since_restart = 0
        """Steps since every env last restarted together (``restart_every``)."""
        self.u_data = None
        """The reference level of the epistemic uncertainty (``penalty_reference``), None for the raw penalty."""
        if c.penalty_reference != "none":
            self.u_data = self._reference_level()
            relative_to_reference(self.terms)
        self._reset(torch.ones(n, dtype=torch.bool, device=self.device))
        self._obs = self._observe()

    def _allocate(self, n: int) -> None:
        """The per-env tensors, zero until the first reset fills them."""
        state_dim, dev = self.model.config.state_dim, self.device
        self.episode_length_buf = torch.zeros(n, dtype=torch.long, device=dev)
        self.state = torch.zeros(n, state_dim, device=dev)
        self.hidden = self.predictor.init_hidden(self)
        """GRU states (gru_layers, num_envs, gru_hidden); head-major (gru_layers, B * num_envs, gru_hidden) for
        ``head_trajectories``."""
        self.penalty_hidden = self.penalty_model.init_hidden(n) if self.penalty_model is not None else None
        """The ``penalty_model``'s GRU states along the imagined trajectory (gru_layers, num_envs, its gru_hidden)."""
        self.head_state = torch.zeros(self.ensemble_size if self.trajectories else 1, n, state_dim, device=dev)
        """Each head's current raw state (B, num_envs, state_dim) for ``head_trajectories``."""
        self.head = torch.zeros(n, dtype=torch.long, device=dev)
        self.history_start = torch.zeros(n, dtype=torch.long, device=dev)
        self.action = torch.zeros(n, self.num_actions, device=dev)
        self.prev_action = torch.zeros(n, self.num_actions, device=dev)
        self.episode_return = torch.zeros(n, device=dev)
        self.push_timer = torch.zeros(n, dtype=torch.long, device=dev)
        """Steps until each env's next imagined push (``push_interval``)."""

    def _reference_level(self) -> float:
        """u_ref of ``penalty_reference``: the data's own level, or a policy's in this very imagination.

        Raises:
            ImaginationError: the model has no epistemic uncertainty, or its heads agree exactly on the data.
        """
        c = self.cfg
        if self.ensemble_size < 2 and self.penalty_model is None:
            raise ImaginationError(f"{c.world_model} is an RWM (B = 1): it has no epistemic uncertainty to "
                                   "penalise; train RWM-U (--ensemble 5) or set lambda 0")
        steps = c.restart_every or min(100, c.horizon_steps)
        if c.penalty_reference == "data":
            try:
                u_data = data_uncertainty(self.model, self.histories, history=c.history, steps=steps, samples=1024,
                                          generator=self._gen, domain=self.domain)["mean"]
            except ValueError as err:
                raise ImaginationError(f"`penalty_reference` 'data': {err} (`restart_every`)") from None
        else:
            self._reset(torch.ones(self.num_envs, dtype=torch.bool, device=self.device))
            self._obs = self._observe()
            u_data = self._policy_uncertainty(Path(c.penalty_reference), steps)
        if not u_data > 1e-5:  # below it: float rounding of identical heads
            raise ImaginationError(f"the world model's heads agree exactly on the data (epistemic uncertainty "
                                   f"{u_data:.2g}): `penalty_reference` has nothing to measure against; use 'none'")
        return u_data

    @torch.no_grad()
    def _policy_uncertainty(self, path: Path, steps: int) -> float:
        """Mean epistemic uncertainty of ``path``'s mean action in this imagination for ``steps`` steps (the
        penalty's reference level); the envs and statistics are left fresh for training."""
        policy = load_fitting_policy(path, "penalty_reference", self.num_obs, self.num_actions, self.device)
        obs, total = self._observe()["policy"], 0.0
        for _ in range(steps):
            obs = self.step(policy(obs))[0]["policy"]
            total += float(self.last_prediction["epistemic"].mean())
        self.stats = ImaginationStats(self.device)
        self.steps_since_restart = 0
        return total / steps

    @property
    def obs_noise_std(self) -> torch.Tensor | None:
        """Stds (num_obs,) of the ``gaussian`` observation noise; None: not that form."""
        return next((t.std for t in self.terms.obs_noise if isinstance(t, GaussianObsNoise)), None)

    @property
    def obs_noise_uniform(self) -> torch.Tensor | None:
        """Half-widths (num_obs,) of the ``uniform`` observation noise, the authors' kind; None: not that form."""
        return next((t.half_width for t in self.terms.obs_noise if isinstance(t, UniformObsNoise)), None)

    @property
    def command(self) -> torch.Tensor:
        """The task's current commands (num_envs, command_dim): velocity (3) or target pose (7)."""
        return self.scorer.command

    def robot_state(self, state: torch.Tensor, privileged: torch.Tensor | None) -> RobotState:
        """Cut raw state (num_envs, state_dim) and privileged (num_envs, P) features into a RobotState (legged)."""
        if not isinstance(self.scorer, ImaginedVelocity):
            raise ImaginationError("robot_state is the legged robots' layout; this imagination runs the reach task")
        return self.scorer.robot_state(state, privileged)

    # ------------------------------------------------------------------------------------------- VecEnv
    def joint_targets(self, action: torch.Tensor) -> torch.Tensor:
        """Joint position targets (rad) for policy actions. Shape: (num_envs, num_actions)."""
        return self.default_pose + self.cfg.action_scale * action

    def get_observations(self) -> TensorDict:
        """The policy observation {"policy": (num_envs, num_obs)} of the current state (12 + 3 * num_joints for the
        legged robots; state, target and last action for the arm)."""
        return self._obs

    def _observe(self) -> TensorDict:
        obs = self.scorer.observe(self.state, self.action)
        for noise in self.terms.obs_noise:
            obs = noise(self, obs)
        return TensorDict({"policy": obs}, batch_size=[self.num_envs], device=self.device)

    @torch.no_grad()
    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        """Imagine one step for every env, score it, reset finished envs.

        Args:
            actions: policy actions. Shape: (num_envs, num_actions).

        Returns:
            (observations, rewards (num_envs,), dones (num_envs,) bool, extras) with extras ``time_outs``
            (num_envs,) bool (horizon reached, not failed) and ``log`` (scalar tensors: each weighted reward
            term, the penalty, the mean epistemic uncertainty, each termination cause).
        """
        t = self.terms
        self.prev_action = self.action
        self.action = actions.detach().to(self.device).clamp(-10.0, 10.0)
        targets = self.joint_targets(self.action)
        pred, next_state, contacts = self.predictor(self, targets)  # s' ~ p(s' | h, s, a)
        for price in t.pricing:
            pred = price(self, pred, targets)
        next_state, contacts, finite = self._guard(next_state, contacts)
        epistemic = torch.nan_to_num(pred["epistemic"], nan=0.0, posinf=0.0)
        self.episode_length_buf += 1
        task_reward, terms, failed, why = self.scorer.score(self.state, next_state, contacts, self.action,
                                                            self.prev_action, self.episode_length_buf)
        ctx = StepContext(obs=self._obs["policy"], pred=pred, next_state=next_state, contacts=contacts, finite=finite,
                          epistemic=epistemic, failed=failed)
        penalty = reduce(operator.add, (term(self, ctx) for term in t.penalty))  # lambda * u
        for term in t.reward:
            value = term(self, ctx)
            terms, task_reward = terms | {term.name: value}, task_reward + value
        reward = torch.where(finite, task_reward - penalty, 0.0)  # r~ = sum_i w_i f_i(s') - lambda * u
        for term in t.floors:
            reward = term(self, reward)
        exits: dict[str | None, torch.Tensor] = {}
        for term in t.exits:  # terms sharing a log key (the termination head, any head's fall) log as one
            fired = term(self, ctx)
            exits[term.key] = exits[term.key] | fired if term.key in exits else fired
        terminated = reduce(operator.or_, exits.values())
        self.steps_since_restart += 1
        truncated = reduce(operator.or_, (term(self) for term in t.time_outs)) & ~terminated
        dones = terminated | truncated
        self.episode_return += reward
        self.stats.add(reward, penalty, epistemic, dones, self.episode_return, self.episode_length_buf)
        extras = {"time_outs": truncated,
                  "log": {f"reward/{k}": v.mean() for k, v in terms.items()}
                  | {"reward/uncertainty_penalty": -penalty.mean(), "uncertainty/epistemic": epistemic.mean()}
                  | {f"termination/{k}": v.float().mean() for k, v in why.items()}
                  | {f"termination/{k}": v.float().mean() for k, v in exits.items() if k is not None}
                  | {"termination/time_out": truncated.float().mean()}}
        if "dynamics_epistemic" in pred:
            extras["log"]["uncertainty/dynamics_epistemic"] = pred["dynamics_epistemic"].mean()
        self.state = next_state
        for event in t.events:
            event(self, ~dones)
        self.last_prediction, self.last_reward, self.last_penalty = pred, reward, penalty
        self.last_terminated, self.last_truncated, self.last_terms = terminated, truncated, terms
        if dones.any():
            extras["final_observations"] = self._observe()  # before resets: what off-policy learners bootstrap
            self._reset(dones)
        self.scorer.advance(dones)
        self._obs = self._observe()
        return self._obs, reward, dones, extras

    def _guard(self, next_state: torch.Tensor, contacts: torch.Tensor
               ) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor]:
        """Hold diverged envs at their state (they end as ``nonfinite``) and project the rest onto the task's
        manifold. Returns (next states, contacts or None for a robot without them, finite (num_envs,) bool)."""
        contacts = contacts if contacts.shape[-1] else None
        finite = torch.isfinite(next_state).all(dim=1)
        if contacts is not None:
            finite &= torch.isfinite(contacts).all(dim=1)
            contacts = torch.where(finite[:, None], contacts, 0.0)
        next_state = torch.where(finite[:, None], next_state, self.state)
        return self.scorer.project(next_state, self.state), contacts, finite

    # ------------------------------------------------------------------------------------------- resets
    def _history_rows(self, start: torch.Tensor) -> torch.Tensor:
        """Dataset rows of the histories starting at ``start`` (k,). Shape: (k, M)."""
        return history_rows(start, self.cfg.history)

    @torch.no_grad()
    def _reset(self, mask: torch.Tensor) -> None:
        """Start the envs in ``mask`` (num_envs,) bool from fresh dataset histories, each re-encoded in full."""
        ids = mask.nonzero().squeeze(-1)
        h, gen = self.histories, self._gen
        if self._pool_start is None:
            start = h.starts[torch.randint(len(h.starts), (len(ids),), generator=gen, device=self.device)]
        else:
            pick = torch.randint(len(self._pool_start), (len(ids),), generator=gen, device=self.device)
            start = self._pool_start[pick]
        rows = self._history_rows(start)  # (k, M)
        states, targets = h.state[rows], h.action[rows]  # (k, M, S), (k, M, A)
        cold = self.cfg.warmup == "cold"
        # GRU state after frames 0..M-2; frame M-1 is stepped with the policy's action (WorldModel.warmup). Cold:
        # frame M-1 alone, from a zero GRU state (the authors').
        if cold:
            warm = self.model.init_hidden(len(ids))
        elif self._pool_start is None:
            warm = self.model.warmup(states[:, :-1], targets[:, :-1], domain=self.domain)
        else:
            warm = self._pool_hidden[:, pick]
        self.predictor.reset(self, ids, warm, states[:, -1])
        for price in self.terms.pricing:
            price.reset(self, ids, states, targets, cold)
        self.state[ids] = states[:, -1]
        self.history_start[ids] = start
        # The action that led into frame M-1, in policy units: what the observation's last action shows.
        last = (targets[:, -2] - self.default_pose) / self.cfg.action_scale
        self.action[ids] = last.clamp(-10.0, 10.0)
        self.prev_action[ids] = self.action[ids]
        self.predictor.draw_heads(self, ids)
        self.scorer.reset(mask, ids, None if h.privileged is None else h.privileged[rows])
        self.episode_length_buf[ids] = 0
        self.episode_return[ids] = 0.0
        for event in self.terms.events:
            event.reset(self, ids)


__all__ = ["HEAD_MODES", "HeadMode", "ImaginationConfig", "ImaginationEnv", "ImaginationError", "ImaginationStats",
           "StartHistories"]
