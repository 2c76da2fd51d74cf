"""What a task contributes to imagination: its observation, commands, reward and failure rules on predicted states.

The imagination env (:mod:`rwmu_rl.imagination.env`) is the dynamics backend: histories, the world model's step, the
uncertainty penalty, restarts. Everything that depends on which task the robot does lives in one of these classes,
built by :func:`imagined_task` from the task registry, so that a new task family adds a class here and nothing in
the env. Both families score predictions with the very functions their MuJoCo envs use (``rwmu_rl.tasks``).

Each class draws its commands from the env's generator at the same points as before this split (construction,
then :meth:`advance` after every step), so imagined rollouts are bit-identical to the velocity-only env's.
"""

from __future__ import annotations

import torch

from rwmu_data.profile import Profile
from rwmu_models.config import WorldModelConfig
from rwmu_rl.errors import ImaginationError
from rwmu_rl.quat import quat_canonical
from rwmu_rl.tasks.reach.config import ReachTaskConfig
from rwmu_rl.tasks.reach.rewards import TOOL_DOWN, ReachState
from rwmu_rl.tasks.reach.task import ReachTask
from rwmu_rl.tasks.state import RobotState, feet_kinematics, split_features
from rwmu_rl.tasks.velocity.config import VelocityTaskConfig
from rwmu_rl.tasks.velocity.observations import observation_dim, observation_noise_std, policy_observation
from rwmu_rl.tasks.velocity.rewards import update_air_time
from rwmu_rl.tasks.velocity.task import VelocityTask
from rwmu_rl.tasks.velocity.terminations import compute_terminations

STATE_KEY, PRIVILEGED_KEY = "observation.state", "observation.privileged"


def rotate_gravity(g: torch.Tensor, omega: torch.Tensor, dt: float) -> torch.Tensor:
    """Body-frame gravity ``g`` (..., 3) after ``dt`` s of constant body angular velocity ``omega`` (..., 3): the
    exact solution of dg/dt = g x omega, a rotation of g by -|omega| dt about omega (Rodrigues)."""
    speed = omega.norm(dim=-1, keepdim=True)
    axis = omega / speed.clamp_min(1e-9)
    angle = -speed * dt
    cos, sin = torch.cos(angle), torch.sin(angle)
    along = (axis * g).sum(dim=-1, keepdim=True)
    return g * cos + torch.cross(axis, g, dim=-1) * sin + axis * along * (1.0 - cos)


class ImaginedVelocity:
    """Base-velocity tracking (quadruped, humanoid) on predicted states and contact probabilities."""

    def __init__(self, task: VelocityTaskConfig, profile: Profile, num_envs: int, generator: torch.Generator,
                 device: torch.device, integrate_gravity: bool = False):
        self.task, self.profile, self.device = task, profile, device
        self.num_actions = task.num_joints
        self.num_obs = observation_dim(task.num_joints)
        self.default_pose = torch.tensor(task.default_joint_pos, dtype=torch.float32, device=device)
        self.r_max = (task.weights.track_lin_vel_xy + task.weights.track_ang_vel_z) * (
            task.dt_s if task.scale_rewards_by_dt else 1.0)
        """Per-step reward of perfect tracking: the unit of the relative and behaviour penalties, and the normaliser."""
        self.tracking = VelocityTask(task, num_envs, generator, device)
        """Commands, reward timers and the step's reward and failures, as the MuJoCo env runs them."""
        self.gravity_cols: list[int] = []
        self.ang_vel_cols: list[int] = []
        self.lin_vel_cols: list[int] = []
        self.integrate_gravity = integrate_gravity
        """``ImaginationConfig.gravity`` 'integrated': carry gravity by the predicted angular velocity."""

    @property
    def command(self) -> torch.Tensor:
        """(num_envs, 3) the commanded base velocity."""
        return self.tracking.command

    def check(self, model: WorldModelConfig, state_dim: int) -> None:
        """Refuse a world model or dataset that cannot be scored on this task."""
        if self.profile.name != self.task.robot:
            raise ImaginationError(f"the dataset's profile is {self.profile.name!r} but the task is for "
                                   f"{self.task.robot!r}; use the task preset of the dataset's robot")
        task = self.task
        needs_contacts = bool(task.termination_contact_ids) or task.weights.undesired_contacts or \
            task.weights.feet_air_time
        if needs_contacts and model.privileged_dim == 0:
            raise ImaginationError("the task scores contacts but the world model predicts no privileged features; "
                                   "train it on a dataset with `observation.privileged`")
        probe = torch.arange(state_dim, dtype=torch.float32)[None]  # column numbers as values
        cut = self.robot_state(probe, None)
        self.gravity_cols = cut.projected_gravity_b[0].long().tolist()
        self.ang_vel_cols = cut.base_ang_vel_b[0].long().tolist()
        self.lin_vel_cols = cut.base_lin_vel_b[0].long().tolist()

    def robot_state(self, state: torch.Tensor, privileged: torch.Tensor | None) -> RobotState:
        """Cut raw state (num_envs, state_dim) and privileged (num_envs, P) features into a RobotState."""
        feats = {STATE_KEY: state}
        if privileged is not None:
            feats[PRIVILEGED_KEY] = privileged
        return split_features(self.profile, feats)

    def project(self, state: torch.Tensor, prev: torch.Tensor | None = None) -> torch.Tensor:
        """The state with its predicted projected gravity put back on the unit sphere.

        A model free to predict any 3-vector drifts off it (norm 1.4 seen in a rollout), and then a tilt rule on
        g_z never fires; the direction is what the model knows, the norm is physics. With ``integrate_gravity``
        and the state ``prev`` it follows, gravity is instead ``prev``'s rotated by the step's mean predicted
        angular velocity (the body-frame kinematics dg/dt = g x omega): the tilt then is what the model's own
        roll and pitch rates add up to, where its gravity output alone keeps the base level open loop."""
        g = self.gravity_cols
        out = state.clone()
        if self.integrate_gravity and prev is not None:
            w = self.ang_vel_cols
            out[..., g] = rotate_gravity(prev[..., g], 0.5 * (prev[..., w] + state[..., w]), self.task.dt_s)
        out[..., g] = out[..., g] / out[..., g].norm(dim=-1, keepdim=True).clamp_min(1e-6)
        return out

    def noise_std(self, real) -> torch.Tensor:
        """Per-entry observation noise std of the ``real`` domain's sensors. Shape: (num_obs,)."""
        return observation_noise_std(
            self.num_actions, base_lin_vel=real.noise_std.get("base_lin_vel_b", 0.0),
            base_ang_vel=real.noise_std.get("base_ang_vel_b", 0.0), gravity=real.noise_std.get("projected_gravity_b", 0.0),
            joint_pos=real.noise_std.get("joint_pos", 0.0), joint_vel=real.noise_std.get("joint_vel", 0.0))

    def observe(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """The clean policy observation of raw states (num_envs, state_dim). Shape: (num_envs, num_obs)."""
        return policy_observation(self.task, self.robot_state(state, None), self.command, action)

    def score(self, prev: torch.Tensor, state: torch.Tensor, contacts: torch.Tensor | None, action: torch.Tensor,
              prev_action: torch.Tensor, episode_step: torch.Tensor
              ) -> tuple[torch.Tensor, dict[str, torch.Tensor], torch.Tensor, dict[str, torch.Tensor]]:
        """Task reward, its weighted terms, failures and their causes for the step ``prev`` -> ``state``."""
        reward, terms, failed, _, why = self.tracking.step(
            self.robot_state(state, contacts), self.robot_state(prev, None), action, prev_action, episode_step,
            **feet_kinematics(self.profile, contacts))
        return reward, terms, failed, {"bad_contact": why["bad_contact"], "bad_orientation": why["bad_orientation"]}

    def failures(self, states: torch.Tensor, contacts: torch.Tensor | None) -> torch.Tensor:
        """The task's failure rules (tilt, body contact) on any batch of raw states (..., state_dim) and contact
        probabilities (..., P), without touching commands or timers. Shape: (...) bool."""
        lead = states.shape[:-1]
        flat = contacts.reshape(-1, contacts.shape[-1]) if contacts is not None else None
        now = self.robot_state(states.reshape(-1, states.shape[-1]), flat)
        failed, _, _ = compute_terminations(self.task, now, torch.zeros(len(now.projected_gravity_b),
                                                                        dtype=torch.long, device=self.device))
        return failed.reshape(lead)

    def reset(self, mask: torch.Tensor, ids: torch.Tensor, privileged: torch.Tensor | None) -> None:
        """Timers of the envs in ``mask``; feet air time replayed from the history's logged contacts (k, M, P)."""
        task = self.task
        self.tracking.reset(mask)
        if task.weights.feet_air_time and privileged is not None and task.foot_ids:
            air = torch.zeros(len(ids), len(task.foot_ids), device=self.device)
            feet = privileged[:, :, task.foot_ids] > task.contact_threshold  # (k, M, F)
            for t in range(feet.shape[1]):
                air, _ = update_air_time(air, feet[:, t], task.dt_s)
            self.tracking.timers.feet_air_time_s[ids] = air

    def advance(self, dones: torch.Tensor) -> None:
        """Count the command timers down; new commands where they ran out or the env was reset."""
        self.tracking.advance(dones)


class ImaginedReach:
    """End-effector pose reaching (the arm) on predicted states. No failures: episodes end by time-out only."""

    def __init__(self, task: ReachTaskConfig, profile: Profile, num_envs: int, generator: torch.Generator,
                 device: torch.device):
        self.task, self.profile, self.device = task, profile, device
        self.num_actions = len(task.default_joint_pos)
        self.num_obs = 21 + 7 + self.num_actions  # state, target pose, last action, as ReachEnv
        self.default_pose = torch.tensor(task.default_joint_pos, dtype=torch.float32, device=device)
        self.r_max = task.weights.position_tracking * (task.dt_s if task.scale_rewards_by_dt else 1.0)
        """Per-step reward of the exp position kernel on target, ``rwmu-eval policy``'s normaliser for reach."""
        self.tracking = ReachTask(task, num_envs, generator, device)
        """Targets, their timers and each step's reward, as the MuJoCo env runs them."""
        self.tracking.advance(torch.ones(num_envs, dtype=torch.bool, device=device))

    @property
    def command(self) -> torch.Tensor:
        """(num_envs, 7) the target TCP poses."""
        return self.tracking.command

    def check(self, model: WorldModelConfig, state_dim: int) -> None:
        if self.profile.name != "franka_reach":
            raise ImaginationError(f"the dataset's profile is {self.profile.name!r}; the reach task scores the "
                                   "franka_reach layout")
        if state_dim != 21:
            raise ImaginationError(f"the reach task needs the 21-wide franka_reach state, the model's is {state_dim}")

    def project(self, state: torch.Tensor, prev: torch.Tensor | None = None) -> torch.Tensor:
        """The state with its predicted end-effector quaternion made a unit, sign-canonical quaternion again."""
        quat = state[..., 17:21]
        quat = quat_canonical(quat / quat.norm(dim=-1, keepdim=True).clamp_min(1e-6), TOOL_DOWN)
        return torch.cat([state[..., :17], quat], dim=-1)

    def noise_std(self, real) -> torch.Tensor:
        """The ``real`` arm's sensor noise on the observed state; the target and the last action stay exact."""
        std = torch.zeros(self.num_obs)
        for cols, name in ((slice(0, 7), "joint_pos"), (slice(7, 14), "joint_vel"), (slice(14, 17), "ee_pos_w"),
                           (slice(17, 21), "ee_quat_w")):  # the ReachState layout
            std[cols] = real.noise_std.get(name, 0.0)
        return std

    def observe(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return torch.cat([state, self.command, action], dim=-1)

    def score(self, prev: torch.Tensor, state: torch.Tensor, contacts: torch.Tensor | None, action: torch.Tensor,
              prev_action: torch.Tensor, episode_step: torch.Tensor
              ) -> tuple[torch.Tensor, dict[str, torch.Tensor], torch.Tensor, dict[str, torch.Tensor]]:
        reward, terms = self.tracking.step(ReachState.split(state), action, prev_action)
        return reward, terms, torch.zeros(state.shape[0], dtype=torch.bool, device=state.device), {}

    def failures(self, states: torch.Tensor, contacts: torch.Tensor | None) -> torch.Tensor:
        """The reach task has no failures. Shape: (...) bool, all False."""
        return torch.zeros(states.shape[:-1], dtype=torch.bool, device=states.device)

    def reset(self, mask: torch.Tensor, ids: torch.Tensor, privileged: torch.Tensor | None) -> None:
        """Nothing to reset: a reset env gets a fresh target in :meth:`advance`."""

    def advance(self, dones: torch.Tensor) -> None:
        """As ``ReachEnv``: count down, redraw every target whose time is up or whose env was reset."""
        self.tracking.advance(dones)


ImaginedTask = ImaginedVelocity | ImaginedReach


def imagined_task(task: VelocityTaskConfig | ReachTaskConfig, profile: Profile, num_envs: int,
                  generator: torch.Generator, device: torch.device, integrate_gravity: bool = False) -> ImaginedTask:
    """The imagination side of ``task`` for envs on ``device``, drawing commands from ``generator``;
    ``integrate_gravity``: gravity carried by the predicted angular velocity (legged robots only).

    Raises:
        ImaginationError: ``integrate_gravity`` for a task without a floating base (the arm).
    """
    if isinstance(task, ReachTaskConfig):
        if integrate_gravity:
            raise ImaginationError("`gravity` 'integrated' turns a legged robot's base gravity by its angular "
                                   f"velocity; the {profile.name} task has neither: use 'predicted'")
        return ImaginedReach(task, profile, num_envs, generator, device)
    return ImaginedVelocity(task, profile, num_envs, generator, device, integrate_gravity)


__all__ = ["ImaginedReach", "ImaginedTask", "ImaginedVelocity", "imagined_task"]
