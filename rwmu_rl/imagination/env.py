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
"""

from __future__ import annotations

import logging
from dataclasses import replace
from pathlib import Path

import torch
from tensordict import TensorDict

from rwmu_data.dataset import Frames, read_frames
from rwmu_data.profile import Profile, load_profile
from rwmu_models.errors import ModelError
from rwmu_models.model import ACTION_KEY, PRIVILEGED_KEY, STATE_KEY, WorldModel
from rwmu_models.stack import ModelStack
from rwmu_rl.errors import ImaginationError
from rwmu_rl.imagination.config import AUTHORS_OBS_NOISE, HEAD_MODES, HeadMode, ImaginationConfig
from rwmu_rl.imagination.loading import load_fitting_policy, load_penalty_model, stack_models
from rwmu_rl.imagination.penalty import behaviour_term, data_uncertainty, relative_penalty
from rwmu_rl.imagination.starts import StartHistories
from rwmu_rl.imagination.stats import ImaginationStats
from rwmu_rl.imagination.tasks import ImaginedVelocity, imagined_task
from rwmu_rl.tasks.state import RobotState
from rwmu_rl.tasks.velocity.config import VelocityTaskConfig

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
        """Load the world model and the dataset's start histories, and reset every env.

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
        if model is None:
            from rwmu_models.checkpoint import load_world_model

            model, ckpt = load_world_model(c.world_model, map_location=self.device)
            self.model_lineage = ckpt.get("lineage") or {}
        else:
            self.model_lineage = {}
        if c.ensemble_with and not isinstance(model, ModelStack):
            model = stack_models(model, c.ensemble_with, self.device)
        self.dataset_ref = c.dataset
        self.model = model.to(self.device).eval()  # stepped under no_grad: the model is frozen here
        if c.uncertainty is not None:
            from rwmu_models.config import UncertaintyConfig

            self.model.config = replace(self.model.config, uncertainty=UncertaintyConfig.parse(c.uncertainty))
        self.penalty_model = load_penalty_model(c.penalty_model, self.model, c.uncertainty, self.device) \
            if c.penalty_model is not None else None
        self.uncertainty = self.model.config.uncertainty.name
        self.domain = self._domain_of(self.model)
        """Index of ``config.domain`` in a domain-conditioned model's domains; None for a model without them."""
        self.penalty_domain = self._domain_of(self.penalty_model) if self.penalty_model is not None else None
        if histories is None or isinstance(histories, Frames):
            frames = histories
            if frames is None:
                from rwmu_data.catalog import Catalog

                catalog = Catalog(c.catalog)
                self.dataset_ref = str(catalog.resolve(c.dataset))
                root = catalog.checked_path(c.dataset)
                profile = profile or catalog.profile(c.dataset)
                frames = read_frames(Path(root), keys=[STATE_KEY, ACTION_KEY, PRIVILEGED_KEY])
            histories = StartHistories.from_frames(frames, c.history, self.device,
                                                   episode_start=c.starts == "episode_start")
        self.histories = histories
        if c.task is None or c.action_scale is None:
            self._fill_task(profile.name if profile is not None else "anymal_d")
        self.task = task = c.task
        velocity = isinstance(task, VelocityTaskConfig)
        self.profile = profile or load_profile(task.robot if velocity else "franka_reach")
        self.num_envs = n = c.num_envs
        self._gen = torch.Generator(device=self.device).manual_seed(c.seed)
        self.scorer = imagined_task(task, self.profile, n, self._gen, self.device, c.gravity == "integrated")
        """The task's side of imagination: observation, commands, reward and failure rules (:mod:`.tasks`)."""
        self._check_layout()
        self.num_actions = self.scorer.num_actions
        self.num_obs = self.scorer.num_obs
        self.obs_noise_std = None
        self.obs_noise_uniform = None
        """Half-widths (num_obs,) of the ``uniform`` observation noise, the authors' kind; None: not that form."""
        if c.obs_noise > 0 and c.obs_noise_form == "uniform":
            if not velocity:
                raise ImaginationError("`obs_noise_form` 'uniform' is the legged robots' (the authors' ANYmal noise); "
                                       "use 'gaussian' for the arm")
            from rwmu_rl.tasks.velocity.observations import observation_noise_std

            self.obs_noise_uniform = c.obs_noise * observation_noise_std(
                self.num_actions, **AUTHORS_OBS_NOISE).to(self.device)
        elif c.obs_noise > 0:
            if velocity:
                from rwmu_rl.envs.domains import real_domain

                real = real_domain(task.robot)
            else:
                from rwmu_rl.envs.arm_domains import arm_real_domain

                real = arm_real_domain()
            self.obs_noise_std = c.obs_noise * self.scorer.noise_std(real).to(self.device)
        self.max_episode_length = c.horizon_steps
        self.ensemble_size = self.model.config.ensemble_size
        self.episode_length_buf = torch.zeros(n, dtype=torch.long, device=self.device)
        self.steps_since_restart = 0
        """Steps since every env last restarted together (``restart_every``)."""
        self.default_pose = self.scorer.default_pose
        mc = self.model.config
        self.state = torch.zeros(n, mc.state_dim, device=self.device)
        self.trajectories = c.head_mode == "head_trajectories"
        e = self.ensemble_size if self.trajectories else 1
        self.hidden = self.model.init_hidden(e * n)
        """GRU states (gru_layers, num_envs, gru_hidden); head-major (gru_layers, B * num_envs, gru_hidden) for
        ``head_trajectories``."""
        self.penalty_hidden = self.penalty_model.init_hidden(n) if self.penalty_model is not None else None
        """The ``penalty_model``'s GRU states along the imagined trajectory (gru_layers, num_envs, its gru_hidden)."""
        self.head_state = torch.zeros(e, n, mc.state_dim, device=self.device)
        """Each head's current raw state (B, num_envs, state_dim) for ``head_trajectories``."""
        self.head = torch.zeros(n, dtype=torch.long, device=self.device)
        self.history_start = torch.zeros(n, dtype=torch.long, device=self.device)
        self.action = torch.zeros(n, self.num_actions, device=self.device)
        self.prev_action = torch.zeros(n, self.num_actions, device=self.device)
        self.episode_return = torch.zeros(n, device=self.device)
        self.push_timer = torch.zeros(n, dtype=torch.long, device=self.device)
        """Steps until each env's next imagined push (``push_interval``)."""
        if c.push_interval != (0, 0) and not velocity:
            raise ImaginationError("`push_interval`: imagined pushes kick a legged robot's base; the arm has none")
        self.stats = ImaginationStats(self.device)
        self._pool_start, self._pool_hidden = self._encode_pool(c.history_pool)
        self.r_max = self.scorer.r_max
        """Per-step reward of perfect tracking: the unit of the relative and behaviour penalties."""
        self.behaviour = None if c.behaviour_policy is None else load_fitting_policy(
            Path(c.behaviour_policy), "behaviour_policy", self.num_obs, self.num_actions, self.device)
        self.u_data = None
        """The reference level of the epistemic uncertainty (``penalty_reference``), None for the raw penalty."""
        if c.penalty_reference != "none":
            if self.ensemble_size < 2 and self.penalty_model is None:
                raise ImaginationError(f"{c.world_model} is an RWM (B = 1): it has no epistemic uncertainty to "
                                       "penalise; train RWM-U (--ensemble 5) or set lambda 0")
            steps = c.restart_every or min(100, c.horizon_steps)
            if c.penalty_reference == "data":
                try:
                    self.u_data = data_uncertainty(self.model, self.histories, history=c.history, steps=steps,
                                                   samples=1024, generator=self._gen, domain=self.domain)["mean"]
                except ValueError as err:
                    raise ImaginationError(f"`penalty_reference` 'data': {err} (`restart_every`)") from None
            else:
                self._reset(torch.ones(n, dtype=torch.bool, device=self.device))
                self._obs = self._observe()
                self.u_data = self._policy_uncertainty(Path(c.penalty_reference), steps)
            if not self.u_data > 1e-5:  # below it: float rounding of identical heads
                raise ImaginationError(f"the world model's heads agree exactly on the data (epistemic uncertainty "
                                       f"{self.u_data:.2g}): "
                                       "`penalty_reference` has nothing to measure against; use 'none'")
        self._reset(torch.ones(n, dtype=torch.bool, device=self.device))
        self._obs = self._observe()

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

    def _domain_of(self, model) -> int | None:
        if not model.config.domains:
            return None
        try:
            return model.domain_index(self.cfg.domain)
        except ModelError as err:
            raise ImaginationError(f"`domain` {self.cfg.domain!r}: {err}") from None

    def _fill_task(self, robot: str) -> None:
        """The registry's task and action scale for ``robot``, where the config leaves them to the dataset."""
        from rwmu_rl.tasks.registry import TASKS, task_of_profile

        info = TASKS[task_of_profile(robot)]
        if self.cfg.task is None:
            self.cfg.task = info.resolve("task_config")()
        if self.cfg.action_scale is None:
            self.cfg.action_scale = info.action_scale

    # ------------------------------------------------------------------------------------------- layout
    def _check_layout(self) -> None:
        mc, h = self.model.config, self.histories
        self.scorer.check(mc, mc.state_dim)
        widths = {"state": (mc.state_dim, h.state.shape[1]), "action": (mc.action_dim, h.action.shape[1]),
                  "privileged": (mc.privileged_dim, 0 if h.privileged is None else h.privileged.shape[1])}
        for name, (model_dim, data_dim) in widths.items():
            if model_dim != data_dim:
                raise ImaginationError(f"the world model's {name} width is {model_dim} but the dataset's is "
                                       f"{data_dim}; use a world model trained on this robot's data")
        if mc.action_dim != self.scorer.num_actions:
            raise ImaginationError(f"the world model acts on {mc.action_dim} joints, the task on "
                                   f"{self.scorer.num_actions}")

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
        if self.obs_noise_std is not None:
            obs = obs + self.obs_noise_std * torch.randn(obs.shape, generator=self._gen, device=self.device)
        if self.obs_noise_uniform is not None:
            obs = obs + self.obs_noise_uniform * (2 * torch.rand(obs.shape, generator=self._gen, device=self.device) - 1)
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
        self.prev_action = self.action
        self.action = actions.detach().to(self.device).clamp(-10.0, 10.0)
        deviation = None
        if self.behaviour is not None:  # the data-like action on the observation the policy acted on
            deviation = (self.action - self.behaviour(self._obs["policy"])).square().mean(dim=1)
        if self.trajectories:
            pred, next_state, contacts = self._step_heads()
        else:
            head = self.head if self.cfg.head_mode == "random_per_env" else None
            pred, self.hidden = self.model.step(self.state, self.joint_targets(self.action), self.hidden, head,
                                                self.domain)
            next_state, contacts = pred["state"], pred["privileged"]
            if self.cfg.feedback == "sample":
                next_state = next_state + pred["aleatoric_std"] * torch.randn(
                    next_state.shape, generator=self._gen, device=self.device)
        if self.penalty_model is not None:  # its heads' disagreement on this very (state, action)
            priced, self.penalty_hidden = self.penalty_model.step(self.state, self.joint_targets(self.action),
                                                                  self.penalty_hidden, domain=self.penalty_domain)
            pred = pred | {"epistemic": priced["epistemic"], "dynamics_epistemic": pred["epistemic"]}
        if contacts.shape[-1] == 0:
            contacts = None
        finite = torch.isfinite(next_state).all(dim=1)
        if contacts is not None:
            finite &= torch.isfinite(contacts).all(dim=1)
        epistemic = torch.nan_to_num(pred["epistemic"], nan=0.0, posinf=0.0)
        next_state = torch.where(finite[:, None], next_state, self.state)  # a diverged env ends below
        if contacts is not None:
            contacts = torch.where(finite[:, None], contacts, 0.0)
        next_state = self.scorer.project(next_state, self.state)
        self.episode_length_buf += 1
        task_reward, terms, failed, why = self.scorer.score(self.state, next_state, contacts, self.action,
                                                            self.prev_action, self.episode_length_buf)
        if self.u_data is None:
            penalty = self.cfg.penalty_scale * epistemic
        else:
            penalty = self.cfg.penalty_lambda * relative_penalty(epistemic, self.u_data, self.r_max, self.cfg.penalty_form)
        if deviation is not None:
            behaviour = behaviour_term(deviation, self.cfg.behaviour_weight, self.r_max, self.cfg.behaviour_form)
            terms = terms | {"behaviour": behaviour}
            task_reward = task_reward + behaviour
        reward = torch.where(finite, task_reward - penalty, 0.0)
        predicted = pred["termination"] > self.cfg.termination_threshold
        rules = self.cfg.exits == "head_and_rules"
        if self.cfg.fall_rule == "any_head":  # a fall of any head's own trajectory ends the env (pessimistic)
            heads_fell = pred["head_termination"] > self.cfg.termination_threshold
            if rules:
                heads_fell = heads_fell | self.scorer.failures(
                    self.head_state, pred["head_privileged"] if pred["head_privileged"].shape[-1] else None)
            predicted = predicted | heads_fell.any(dim=0)
        terminated = predicted | ~finite
        if rules:
            terminated = terminated | failed
        truncated = (self.episode_length_buf >= self.max_episode_length) & ~terminated
        self.steps_since_restart += 1
        if self.cfg.restart_every and self.steps_since_restart >= self.cfg.restart_every:
            truncated = ~terminated  # Algorithm 1: fresh dataset starts for every env
            self.steps_since_restart = 0
        dones = terminated | truncated
        self.episode_return += reward
        self.stats.add(reward, penalty, epistemic, dones, self.episode_return, self.episode_length_buf)
        extras = {"time_outs": truncated,
                  "log": {f"reward/{k}": v.mean() for k, v in terms.items()}
                  | {"reward/uncertainty_penalty": -penalty.mean(), "uncertainty/epistemic": epistemic.mean()}
                  | {f"termination/{k}": v.float().mean() for k, v in why.items()}
                  | {"termination/predicted": predicted.float().mean(),
                     "termination/nonfinite": (~finite).float().mean(),
                     "termination/time_out": truncated.float().mean()}}
        if "dynamics_epistemic" in pred:
            extras["log"]["uncertainty/dynamics_epistemic"] = pred["dynamics_epistemic"].mean()
        self.state = next_state
        if self.cfg.push_interval != (0, 0):
            self._push(~dones)
        self.last_prediction, self.last_reward, self.last_penalty = pred, reward, penalty
        self.last_terminated, self.last_truncated, self.last_terms = terminated, truncated, terms
        if dones.any():
            extras["final_observations"] = self._observe()  # before resets: what off-policy learners bootstrap
            self._reset(dones)
        self.scorer.advance(dones)
        self._obs = self._observe()
        return self._obs, reward, dones, extras

    def _step_heads(self) -> tuple[dict[str, torch.Tensor], torch.Tensor, torch.Tensor]:
        """``head_trajectories``: step every head's trajectory; the prediction of the head each env follows."""
        pred, self.hidden = self.model.step_heads(self.head_state, self.joint_targets(self.action), self.hidden,
                                                  self.domain)
        heads = pred["head_states"]
        if self.cfg.feedback == "sample":
            heads = heads + pred["aleatoric_std"] * torch.randn(heads.shape, generator=self._gen, device=self.device)
        ok = torch.isfinite(heads).all(dim=-1, keepdim=True)
        self.head_state = torch.where(ok, self.scorer.project(heads, self.head_state), self.head_state)
        rows = torch.arange(self.num_envs, device=self.device)
        pick = {k: pred[k][self.head, rows] for k in ("head_states", "aleatoric_std", "privileged", "termination")}
        pred = {"state": pick.pop("head_states"), "head_states": pred["head_states"], "epistemic": pred["epistemic"],
                "head_privileged": pred["privileged"], "head_termination": pred["termination"], **pick}
        return pred, heads[self.head, rows], pred["privileged"]

    def _push(self, running: torch.Tensor) -> None:
        """Kick the base x, y velocity of the running envs whose push timer ran out (the authors' imagined pushes,
        after the step is scored, so the next observation and step see it, as Isaac Lab's interval events)."""
        self.push_timer -= 1
        due = running & (self.push_timer <= 0)
        if not due.any():
            return
        ids = due.nonzero().squeeze(-1)
        kick = self.cfg.push_speed * (2 * torch.rand(len(ids), 2, generator=self._gen, device=self.device) - 1)
        cols = self.scorer.lin_vel_cols[:2]
        self.state[ids[:, None], torch.tensor(cols, device=self.device)] += kick
        if self.trajectories:
            for i, col in enumerate(cols):
                self.head_state[:, ids, col] += kick[:, i]
        self._draw_push_timer(ids)

    def _draw_push_timer(self, ids: torch.Tensor) -> None:
        lo, hi = self.cfg.push_interval
        if hi:
            self.push_timer[ids] = torch.randint(lo, hi + 1, (len(ids),), generator=self._gen, device=self.device)

    # ------------------------------------------------------------------------------------------- resets
    def _history_rows(self, start: torch.Tensor) -> torch.Tensor:
        """Dataset rows of the histories starting at ``start`` (k,). Shape: (k, M)."""
        return start[:, None] + torch.arange(self.cfg.history, device=self.device)

    @torch.no_grad()
    def _encode_pool(self, size: int, chunk: int = 4096) -> tuple[torch.Tensor | None, torch.Tensor | None]:
        """Draw ``size`` start histories and their GRU states (gru_layers, size, gru_hidden); (None, None) for 0."""
        if size == 0:
            return None, None
        h = self.histories
        start = h.starts[torch.randint(len(h.starts), (size,), generator=self._gen, device=self.device)]
        hidden = []
        for lo in range(0, size, chunk):
            rows = self._history_rows(start[lo:lo + chunk])[:, :-1]
            hidden.append(self.model.warmup(h.state[rows], h.action[rows], domain=self.domain))
        return start, torch.cat(hidden, dim=1)

    @torch.no_grad()
    def _reset(self, mask: torch.Tensor) -> None:
        """Start the envs in ``mask`` (num_envs,) bool from fresh dataset histories, each re-encoded in full."""
        ids = mask.nonzero().squeeze(-1)
        h = self.histories
        if self._pool_start is None:
            start = h.starts[torch.randint(len(h.starts), (len(ids),), generator=self._gen, device=self.device)]
        else:
            pick = torch.randint(len(self._pool_start), (len(ids),), generator=self._gen, device=self.device)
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
        if self.trajectories:  # every head's trajectory starts from the same encoded history
            layers, _, width = self.hidden.shape
            self.hidden.view(layers, self.ensemble_size, self.num_envs, width)[:, :, ids] = warm[:, None]
            self.head_state[:, ids] = states[:, -1]
        else:
            self.hidden[:, ids] = warm
        if self.penalty_model is not None:
            self.penalty_hidden[:, ids] = self.penalty_model.init_hidden(len(ids)) if cold else \
                self.penalty_model.warmup(states[:, :-1], targets[:, :-1], domain=self.penalty_domain)
        self.state[ids] = states[:, -1]
        self.history_start[ids] = start
        # The action that led into frame M-1, in policy units: what the observation's last action shows.
        last = (targets[:, -2] - self.default_pose) / self.cfg.action_scale
        self.action[ids] = last.clamp(-10.0, 10.0)
        self.prev_action[ids] = self.action[ids]
        if self.cfg.head_mode != "ensemble_mean":
            self.head[ids] = torch.randint(self.ensemble_size, (len(ids),), generator=self._gen, device=self.device)
        self.scorer.reset(mask, ids, None if h.privileged is None else h.privileged[rows])
        self.episode_length_buf[ids] = 0
        self.episode_return[ids] = 0.0
        self._draw_push_timer(ids)


__all__ = ["HEAD_MODES", "HeadMode", "ImaginationConfig", "ImaginationEnv", "ImaginationError", "ImaginationStats",
           "StartHistories"]
